"""Real autopilots for tests: N ArduCopter SITL or N PX4 SITL (SIH) vehicles, each in its own
temporary folder, on collision-free ports and instance ids, stopped by PID on every exit path.

    from sitl import ArduPilotFleet, Px4Fleet
    with ArduPilotFleet(4, speedup=10, homes=[...], params=[{"RTL_ALT": 5000}, ...]) as fleet:
        fleet.wait_ready()            # GPS 3D fix, home, EKF (ArduPilot) / pre-arm bit (PX4), test-arm
        urls = fleet.urls             # e.g. ["udpin:127.0.0.1:24562", ...]

The stacks are found through ACR_ARDUPILOT_SITL (the arducopter binary; copter.parm is taken from
the same folder) and ACR_PX4_SITL (the folder holding bin/px4 and etc/). ``missing(stack)`` gives
the one-line reason a stack is not configured (tests marked ``autopilot`` skip with it); a stack
that is configured but does not start, or is not where the variable says, raises ``SitlError``
(the test fails).

Ports (measured, see docs/autopilots.md):
- ArduCopter instance I binds TCP 5760+10I, 5762+10I, 5763+10I and UDP 5501+10I. SERIAL0 is put on
  UDP (``--serial0 udpclient:127.0.0.1:P``): the vehicle boots without waiting for a client and
  sends to P; a client uses ``udpin:127.0.0.1:P`` (replies go to the vehicle's source port).
- PX4 instance I takes /tmp/px4_lock-I and /tmp/px4-sock-I and, with the stock rc, sends to the
  shared 14549/14550. A private ``px4-rc.mavlink`` first on PATH (rcS sources it by name) starts
  only the API link, ``mavlink start -x -u L -r 4000000 -f -m onboard -o P``, with L and P chosen
  free here. URL: ``udpin:127.0.0.1:P``. With ``stock_api_link`` the stock px4-rc.mavlink runs
  instead (sourced by the private one, which then adds the thin streams and the observer link):
  instance I's API link listens on 14580+I and sends to 14540+I, or for I of 10 and above to the
  shared 14549, where the vehicles are told apart by system id: ``udpin:127.0.0.1:14549#SYSID``.
- Instance ids come from 20..39, held with flock'ed files between our own fleets, and skipped
  while their ports are busy or another PX4 holds the id. PX4's bin/px4-* helpers may be plain
  3-byte files (a copy that lost its symlinks), so a private folder of real symlinks is run.
"""

from __future__ import annotations

import atexit
import contextlib
import fcntl
import logging
import math
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402  (after MAVLINK20: pymavlink reads it at import)

log = logging.getLogger(__name__)

ENV_ARDUPILOT = "ACR_ARDUPILOT_SITL"
ENV_PX4 = "ACR_PX4_SITL"
LOCK_DIR = Path(tempfile.gettempdir()) / "acr_sitl_locks"
DEFAULT_INSTANCES = range(20, 40)
#: The vehicles' link ports come from here (not 14540-14560, which PX4, MAVSDK, QGroundControl
#: and ``acr sim`` use by default).
LINK_PORT_BASE = 24500
#: The map centre of the paper's mission (WGS-84), 30 m above the sea so that AMSL / relative
#: altitude mistakes show.
DEFAULT_HOME = (37.510811, 127.013573, 30.0, 0.0)

GCS_HEARTBEAT_S = 0.05  # PX4 sends STATUSTEXT only to links that heard a GCS heartbeat lately (sim time)

_LIVE: set[SitlFleet] = set()


class SitlError(RuntimeError):
    """A SITL instance could not be started, or did not become ready in time."""


def missing(stack: str) -> str | None:
    """Why ``stack`` ('ardupilot' or 'px4') is not configured here, in one line; None if it is. A
    configured path that does not hold the stack is not 'missing': starting it fails (SitlError)."""
    env, what = (
        (ENV_ARDUPILOT, "path of the arducopter SITL binary")
        if stack == "ardupilot"
        else (ENV_PX4, "folder with bin/px4 and etc/")
    )
    return None if os.environ.get(env) else f"{env} is not set ({what})"


def available(stack: str) -> bool:
    return missing(stack) is None


def require(stack: str) -> None:
    """In a test: skip it when ``stack`` is not configured, or fail it where
    ACR_REQUIRE_AUTOPILOTS=1 (CI, where a skipped real-stack test would hide a missing stack)."""
    import pytest

    reason = missing(stack)
    if reason is None:
        return
    if os.environ.get("ACR_REQUIRE_AUTOPILOTS") == "1":
        pytest.fail(f"ACR_REQUIRE_AUTOPILOTS=1 but {reason}")
    pytest.skip(reason)


def _configured(env: str, exe: str = "") -> str:
    """The path in ``env`` (with ``exe`` below it an executable), or SitlError."""
    path = os.environ.get(env)
    if not path:
        raise SitlError(f"{env} is not set")
    if not os.access(Path(path) / exe if exe else path, os.X_OK):
        raise SitlError(f"{env}={path}: no executable {exe or 'file'} there")
    return path


# ------------------------------------------------------------------ ports and locks


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("0.0.0.0", port))
            return True
        except OSError:
            return False


def _tcp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("0.0.0.0", port))
            return True
        except OSError:
            return False


class _Lock:
    """An exclusive advisory lock on a file, held while the vehicle lives (between our own fleets)."""

    def __init__(self, path: Path):
        self.path = path
        self.fd: int | None = None

    def acquire(self) -> bool:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            return False
        self.fd = fd
        return True

    def release(self) -> None:
        if self.fd is not None:
            with contextlib.suppress(OSError):
                fcntl.flock(self.fd, fcntl.LOCK_UN)
                os.close(self.fd)
            self.fd = None


def _wait_for_udp_port(port: int, timeout_s: float) -> _Lock:
    """The lock of a fixed UDP port (PX4's shared 14549), once no fleet of ours holds it and nothing
    binds it, waiting up to ``timeout_s`` (wall); SitlError naming the port after that."""
    lock = _Lock(LOCK_DIR / f"udp-{port}.lock")
    deadline = time.monotonic() + timeout_s
    while True:
        if lock.acquire():
            if _udp_free(port):
                return lock
            lock.release()
        if time.monotonic() > deadline:
            raise SitlError(f"UDP {port} stayed busy for {timeout_s:.0f} s (another fleet or process binds it)")
        time.sleep(1.0)


def _px4_instance_free(i: int) -> bool:
    """No running PX4 holds /tmp/px4_lock-i (PX4 takes an flock on it)."""
    path = Path(f"/tmp/px4_lock-{i}")
    if not path.exists():
        return True
    try:
        fd = os.open(path, os.O_RDWR)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return True
    except OSError:
        return False
    finally:
        os.close(fd)


# ------------------------------------------------------------------ one vehicle


@dataclass
class Vehicle:
    index: int  # position in the fleet
    instance: int  # SITL instance id (-I / -i)
    sysid: int
    url: str  # pymavlink URL of its one link
    workdir: Path
    home: tuple[float, float, float, float]  # lat, lon, alt AMSL (m), yaw (deg)
    ports: dict[str, int]
    proc: subprocess.Popen | None = None
    locks: list[_Lock] = field(default_factory=list)
    ready: dict = field(default_factory=dict)  # what wait_ready measured
    observer_url: str | None = None  # a second link, for a test's independent view of the vehicle
    check_url: str | None = None  # the link sitl.py's own checks use where ``url`` is shared (default: url)

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc else None

    def exited(self) -> bool:
        return self.proc is not None and self.proc.poll() is not None

    def log_tail(self, n: int = 30) -> str:
        try:
            return "\n".join((self.workdir / "sitl.log").read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""

    def cpu_seconds(self) -> float:
        """utime + stime of the SITL process so far (Linux /proc)."""
        if not self.proc:
            return 0.0
        try:
            fields = Path(f"/proc/{self.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
            return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
        except (OSError, IndexError, ValueError):
            return 0.0


# ------------------------------------------------------------------ fleets


class SitlFleet:
    """N vehicles of one stack. Use as a context manager; ``stop()`` is idempotent."""

    kind = "sitl"

    def __init__(
        self,
        n: int,
        speedup: float,
        homes=None,
        params=None,
        instances=DEFAULT_INSTANCES,
        keep_dirs: bool = False,
        nice: int = 5,
        spacing_m: float = 10.0,
    ):
        if n < 1:
            raise ValueError("n must be at least 1")
        self.n, self.speedup, self.nice, self.keep_dirs = n, float(speedup), nice, keep_dirs
        self.instance_pool = list(instances)
        if homes is None:  # one launch pad per vehicle, spacing_m apart towards the east
            lat, lon, alt, yaw = DEFAULT_HOME
            homes = [offset(lat, lon, 0.0, k * spacing_m) + (alt, yaw) for k in range(n)]
        homes = [tuple(h) + (0.0,) * (4 - len(h)) for h in homes]
        if len(homes) != n:
            raise ValueError(f"{len(homes)} homes for {n} vehicles")
        self.homes = homes
        self.params = list(params) if params is not None else [{} for _ in range(n)]
        if len(self.params) != n:
            raise ValueError(f"{len(self.params)} parameter sets for {n} vehicles")
        self.vehicles: list[Vehicle] = []
        self.root = Path(tempfile.mkdtemp(prefix=f"acr_{self.kind}_"))
        self._stopped = False
        self._lock = threading.Lock()

    def __enter__(self):
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc):
        self.stop()
        return False

    @property
    def urls(self) -> list[str]:
        return [v.url for v in self.vehicles]

    def start(self) -> SitlFleet:
        """``allocate()`` then ``spawn()``."""
        return self.allocate().spawn()

    def allocate(self) -> SitlFleet:
        """Take instance ids, ports and folders (the URLs are known from here on): a client may bind
        its link before ``spawn()``, so that it hears the vehicle from its first message."""
        _install_handlers()
        _LIVE.add(self)
        try:
            for k in range(self.n):
                self.vehicles.append(self._allocate(k))
        except BaseException:
            self.stop()
            raise
        return self

    def spawn(self) -> SitlFleet:
        try:
            for v in self.vehicles:
                self._spawn(v)
        except BaseException:
            self.stop()
            raise
        log.info("%s fleet started: %s", self.kind, [(v.instance, v.pid, v.url) for v in self.vehicles])
        return self

    def _allocate(self, k: int) -> Vehicle:
        raise NotImplementedError

    def _spawn(self, v: Vehicle) -> None:
        raise NotImplementedError

    def _take_instance(self, extra_check) -> tuple[int, _Lock]:
        for i in self.instance_pool:
            if any(v.instance == i for v in self.vehicles):
                continue
            lock = _Lock(LOCK_DIR / f"instance-{i}.lock")
            if not lock.acquire():
                continue
            if extra_check(i):
                return i, lock
            lock.release()
        raise SitlError(f"no free SITL instance id in {self.instance_pool[0]}..{self.instance_pool[-1]}")

    def _take_udp_port(self, start: int) -> tuple[int, _Lock]:
        for port in range(start, start + 400):
            lock = _Lock(LOCK_DIR / f"udp-{port}.lock")
            if not lock.acquire():
                continue
            if _udp_free(port):
                return port, lock
            lock.release()
        raise SitlError(f"no free UDP port from {start}")

    def _popen(self, v: Vehicle, argv: list[str], env: dict | None = None) -> None:
        cmd = (["nice", "-n", str(self.nice)] if self.nice else []) + argv
        with open(v.workdir / "sitl.log", "wb") as out:
            v.proc = subprocess.Popen(
                cmd,
                cwd=v.workdir,
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        (v.workdir / "cmdline").write_text(" ".join(cmd) + "\n")

    def stop(self, timeout_s: float = 5.0) -> None:
        """SIGTERM to each vehicle's own process group (by PID), SIGKILL after ``timeout_s``."""
        with self._lock:
            if self._stopped:
                return
            self._stopped = True
        for v in self.vehicles:
            _signal(v, signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        for v in self.vehicles:
            if v.proc is None:
                continue
            try:
                v.proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _signal(v, signal.SIGKILL)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    v.proc.wait(2.0)
        for v in self.vehicles:
            for lock in v.locks:
                lock.release()
        if not self.keep_dirs:
            shutil.rmtree(self.root, ignore_errors=True)
        _LIVE.discard(self)

    def alive(self) -> list[bool]:
        return [v.proc is not None and v.proc.poll() is None for v in self.vehicles]

    def wait_ready(self, timeout_s: float = 120.0, test_arm: bool = True) -> list[dict]:
        """Wait (wall clock, all vehicles in parallel) until each vehicle is ready to arm; with
        ``test_arm`` prove it by arming and disarming once. Returns what was measured per vehicle."""
        with ThreadPoolExecutor(max_workers=self.n) as pool:
            return list(pool.map(lambda v: self._wait_one(v, timeout_s, test_arm), self.vehicles))

    @contextlib.contextmanager
    def _client(self, v: Vehicle):
        """A MAVLink ``Client`` of vehicle ``v`` for the block, closed after it."""
        c = Client(
            v.check_url or v.url,
            v.sysid,
            exited=v.exited,
            describe=lambda: f"vehicle {v.index} (instance {v.instance})",
        )
        try:
            yield c
        finally:
            c.close()

    def _wait_one(self, v: Vehicle, timeout_s: float, test_arm: bool) -> dict:
        with self._client(v) as c:
            t0 = time.monotonic()
            c.wait(lambda: c.heartbeat is not None, 30, "first HEARTBEAT")
            out = {"first_heartbeat_wall_s": time.monotonic() - t0}
            self._streams(c)
            c.wait(lambda: c.ready(self.kind), timeout_s, "GPS 3D fix, home and a usable position estimate")
            out.update(ready_wall_s=time.monotonic() - t0, ready_vehicle_s=c.vehicle_s)
            if test_arm:
                if self.kind == "ardupilot":
                    c.command(COMMAND["DO_SET_MODE"], 1, 4)  # GUIDED
                out.update(c.arm_until_accepted(timeout_s - (time.monotonic() - t0)))
                out["armed_wall_s"] = time.monotonic() - t0
                c.command(COMMAND["COMPONENT_ARM_DISARM"], 0)
                c.wait(lambda: not c.armed, 10, "disarm")
            v.ready = out
            return out

    def _streams(self, c: Client) -> None:
        raise NotImplementedError

    def check_sensors(self, timeout_s: float = 60.0) -> None:
        """Every vehicle reports a 3D GPS fix within ``timeout_s`` of wall time, or SitlError. On this
        loaded host PX4 SIH has started an instance whose simulated sensors never ran ("MAG #0
        failed: TIMEOUT!", no fix, "Battery unhealthy"): such a fleet is restarted, not flown."""

        def one(v: Vehicle) -> None:
            with self._client(v) as c:
                if v.check_url:  # a minimal-mode link sends GPS_RAW_INT only when asked
                    c.wait(lambda: c.heartbeat is not None, timeout_s, "first HEARTBEAT")
                    c.command(COMMAND["SET_MESSAGE_INTERVAL"], 24, 5e5, timeout_s=2.0, tries=5)
                c.wait(lambda: c.fix_type >= 3, timeout_s, "3D GPS fix")

        with ThreadPoolExecutor(max_workers=self.n) as pool:
            list(pool.map(one, self.vehicles))


@contextlib.contextmanager
def started(make, attempts: int = 2, sensors_timeout_s: float = 60.0):
    """A fleet from ``make()``, started, whose every vehicle has its simulated sensors up
    (``check_sensors`` within ``sensors_timeout_s``); one that does not is stopped and a fresh one
    started, ``attempts`` in all."""
    for attempt in range(1, attempts + 1):
        fleet = make().__enter__()
        try:
            fleet.check_sensors(sensors_timeout_s)
        except SitlError as e:
            fleet.stop()
            if attempt == attempts:
                raise
            log.warning("%s fleet restarted: %s", fleet.kind, e)
            continue
        try:
            yield fleet
        finally:
            fleet.stop()
        return


#: The MAV_CMD numbers used here (pymavlink's names without the prefix).
COMMAND = {
    "NAV_RETURN_TO_LAUNCH": 20,
    "NAV_LAND": 21,
    "NAV_TAKEOFF": 22,
    "DO_SET_MODE": 176,
    "DO_CHANGE_SPEED": 178,
    "DO_REPOSITION": 192,
    "COMPONENT_ARM_DISARM": 400,
    "GET_MESSAGE_INTERVAL": 510,
    "SET_MESSAGE_INTERVAL": 511,
    "REQUEST_MESSAGE": 512,
    "SET_CAMERA_ZOOM": 531,
}
#: What a bridge reads, with the rates (Hz) asked of ArduPilot by SET_MESSAGE_INTERVAL.
ARDUPILOT_STREAMS_HZ = {33: 4, 24: 2, 1: 2, 147: 1, 193: 2, 242: 1, 2: 2, 245: 1}


class ArduPilotFleet(SitlFleet):
    """ArduCopter SITL (``--model +``), SERIAL0 on UDP. ``params``: one dict per vehicle, written to a
    defaults file loaded after copter.parm (values in ArduPilot's units, e.g. RTL_ALT in cm)."""

    kind = "ardupilot"

    def __init__(
        self,
        n: int,
        speedup: float = 10,
        binary: str | None = None,
        defaults: str | None = None,
        model: str = "+",
        **kw,
    ):
        self.binary = binary or _configured(ENV_ARDUPILOT)
        self.defaults = defaults or str(Path(self.binary).with_name("copter.parm"))
        self.model = model
        super().__init__(n, speedup, **kw)

    def _allocate(self, k: int) -> Vehicle:
        def ports_free(i: int) -> bool:
            return all(_tcp_free(5760 + 10 * i + d) for d in (0, 2, 3)) and _udp_free(5501 + 10 * i)

        i, ilock = self._take_instance(ports_free)
        port, plock = self._take_udp_port(LINK_PORT_BASE + 2 * i)
        wd = self.root / f"vehicle{k}-I{i}"
        wd.mkdir(parents=True)
        ports = {"link": port, "serial1_tcp": 5762 + 10 * i, "serial2_tcp": 5763 + 10 * i}
        observer = f"tcp:127.0.0.1:{ports['serial1_tcp']}"
        return Vehicle(
            k,
            i,
            i + 1,
            f"udpin:127.0.0.1:{port}",
            wd,
            self.homes[k],
            ports,
            locks=[ilock, plock],
            observer_url=observer,
        )

    def _spawn(self, v: Vehicle) -> None:
        defaults = [self.defaults]
        if self.params[v.index]:
            extra = v.workdir / "extra.parm"
            extra.write_text("".join(f"{k} {val}\n" for k, val in self.params[v.index].items()))
            defaults.append(str(extra))
        lat, lon, alt, yaw = v.home
        # fmt: off
        self._popen(v, [
            self.binary, "--model", self.model, "--speedup", f"{self.speedup:g}",
            "--defaults", ",".join(defaults), "-I", str(v.instance), "--sysid", str(v.sysid),
            "--home", f"{lat:.8f},{lon:.8f},{alt:.2f},{yaw:.1f}", "-w",
            "--serial0", f"udpclient:127.0.0.1:{v.ports['link']}",
        ])
        # fmt: on

    def _streams(self, c: Client) -> None:
        for msg_id, hz in ARDUPILOT_STREAMS_HZ.items():
            c.command(COMMAND["SET_MESSAGE_INTERVAL"], msg_id, 1e6 / hz)


#: PX4 streams turned off in px4-rc.mavlink when thin_streams (onboard mode sends them at 10-100 Hz).
PX4_STREAMS_OFF = (
    "ATTITUDE ATTITUDE_QUATERNION HIGHRES_IMU ODOMETRY LOCAL_POSITION_NED ALTITUDE ATTITUDE_TARGET DISTANCE_SENSOR "
    "POSITION_TARGET_LOCAL_NED POSITION_TARGET_GLOBAL_INT SERVO_OUTPUT_RAW_0 VFR_HUD NAV_CONTROLLER_OUTPUT RC_CHANNELS "
    "WIND_COV ESC_INFO ESC_STATUS TIMESYNC OPTICAL_FLOW_RAD DEBUG DEBUG_VECT DEBUG_FLOAT_ARRAY NAMED_VALUE_FLOAT"
).split()
#: Stream rates (Hz) written into px4-rc.mavlink when thin_streams: what a bridge needs, the rest off.
PX4_THIN_RATES = (
    *((name, 0) for name in PX4_STREAMS_OFF),
    ("GLOBAL_POSITION_INT", 5),
    ("GPS_RAW_INT", 2),
    ("SYS_STATUS", 2),
    ("EXTENDED_SYS_STATE", 2),
    ("BATTERY_STATUS", 1),
    ("HOME_POSITION", 0.5),
    ("SYSTEM_TIME", 1),
)
#: PX4 onboard-mode streams a bridge does not need (ATTITUDE 100 Hz, HIGHRES_IMU 50 Hz, ...).
PX4_NOISY_STREAMS = (30, 31, 105, 331, 32, 141, 83, 132, 85, 36, 74, 111, 230, 12901, 12904, 8, 380, 62, 87)


#: The UDP ports PX4's stock px4-rc.mavlink binds for instance I (API, GCS, payload, gimbal, SIH display).
PX4_STOCK_LOCAL_PORTS = (14580, 18570, 14280, 13030, 19450)
#: Where the stock API link of instances 10 and above sends (etc/init.d-posix/px4-rc.mavlink).
PX4_SHARED_API_PORT = 14549
#: How long (wall) a fleet waits for the shared port, held by another of our fleets or a stray process.
SHARED_PORT_WAIT_S = 300.0


def px4_stock_api_ports(i: int) -> tuple[int, int]:
    """(local, remote) of instance i's API link in PX4's stock px4-rc.mavlink."""
    return 14580 + i, PX4_SHARED_API_PORT if i > 9 else 14540 + i


def link_px4_bin(px4_root: Path, bindir: Path) -> None:
    """``bindir``: px4 plus its px4-<module> client links, as real symlinks (whatever bin/ holds)."""
    bindir.mkdir()
    src = px4_root / "bin"
    (bindir / "px4").symlink_to(src / "px4")
    for entry in src.iterdir():
        if entry.name.startswith("px4-"):
            target = entry if entry.name.endswith(".sh") else Path("px4")
            (bindir / entry.name).symlink_to(target)


class Px4Fleet(SitlFleet):
    """PX4 SITL with the SIH quadrotor (airframe 10040). ``params``: one dict per vehicle, passed as
    PX4_PARAM_<name> (SI units, e.g. RTL_RETURN_ALT in m). ``rc_lines``: extra lines for the
    instance's px4-rc.mavlink (e.g. ``mavlink stream -u {local} -s ATTITUDE -r 0``). ``stock_api_link``:
    PX4's own MAVLink start-up (its ports; instances >= 10 share 14549), with an observer link."""

    kind = "px4"

    def __init__(
        self,
        n: int,
        speedup: float = 4,
        root: str | None = None,
        rc_lines: tuple[str, ...] = (),
        thin_streams: bool = True,
        observer: bool = False,
        stock_api_link: bool = False,
        **kw,
    ):
        self.px4_root = Path(root or _configured(ENV_PX4, "bin/px4"))
        self.stock_api_link = stock_api_link
        observer = observer or stock_api_link  # sitl.py's own checks need a link of their own there
        self.rc_lines = tuple(rc_lines)
        #: a second MAVLink link per vehicle (minimal mode: the observer asks for its streams)
        self.observer = observer  # ``Vehicle.observer_url``
        if thin_streams:  # onboard mode's 100 Hz ATTITUDE etc. cost a Python client ~1500 msgs/s at 4x
            thin = tuple(f"mavlink stream -u {{local}} -s {name} -r {rate}" for name, rate in PX4_THIN_RATES)
            self.rc_lines = thin + self.rc_lines
        super().__init__(n, speedup, **kw)
        self.bindir = self.root / "bin"
        self._make_bindir()

    def _make_bindir(self) -> None:
        link_px4_bin(self.px4_root, self.bindir)

    def _allocate(self, k: int) -> Vehicle:
        if self.stock_api_link:
            v = self._allocate_stock(k)
        else:
            i, ilock = self._take_instance(_px4_instance_free)
            remote, rlock = self._take_udp_port(LINK_PORT_BASE + 2 * i)
            local, llock = self._take_udp_port(remote + 1)
            wd = self.root / f"vehicle{k}-i{i}"
            (wd / "rc").mkdir(parents=True)
            ports = {"link": remote, "px4_local": local}
            v = Vehicle(k, i, i + 1, f"udpin:127.0.0.1:{remote}", wd, self.homes[k], ports, locks=[ilock, rlock, llock])
        if self.observer:  # from our own port range, past the API link's ports where sitl.py chose them
            start = LINK_PORT_BASE + 2 * v.instance if self.stock_api_link else v.ports["px4_local"] + 1
            o_remote, orlock = self._take_udp_port(start)
            o_local, ollock = self._take_udp_port(o_remote + 1)
            v.ports.update(observer=o_remote, observer_local=o_local)
            v.locks += [orlock, ollock]
            v.observer_url = f"udpin:127.0.0.1:{o_remote}"
            if self.stock_api_link:
                v.check_url = v.observer_url
        return v

    def _allocate_stock(self, k: int) -> Vehicle:
        """An instance whose stock ports are free; the API port it sends to is ``url`` with its system id."""

        def stock_ports_free(i: int) -> bool:
            return _px4_instance_free(i) and all(_udp_free(base + i) for base in PX4_STOCK_LOCAL_PORTS)

        i, ilock = self._take_instance(stock_ports_free)
        local, remote = px4_stock_api_ports(i)
        locks = [ilock]
        if not any(remote == v.ports["link"] for v in self.vehicles):  # a shared port is held once a fleet
            locks.append(_wait_for_udp_port(remote, SHARED_PORT_WAIT_S))
        wd = self.root / f"vehicle{k}-i{i}"
        (wd / "rc").mkdir(parents=True)
        sysid = i + 1
        url = f"udpin:127.0.0.1:{remote}" + (f"#{sysid}" if remote == PX4_SHARED_API_PORT else "")
        return Vehicle(k, i, sysid, url, wd, self.homes[k], {"link": remote, "px4_local": local}, locks=locks)

    def _spawn(self, v: Vehicle) -> None:
        local, remote = v.ports["px4_local"], v.ports["link"]
        if self.stock_api_link:
            stock = self.px4_root / "etc" / "init.d-posix" / "px4-rc.mavlink"
            start = ["# written by sitl.py: PX4's own MAVLink start-up, then what follows", f". {stock}"]
        else:
            start = [
                "# written by sitl.py: the API link only, to a port chosen for this vehicle",
                f"mavlink start -x -u {local} -r 4000000 -f -m onboard -o {remote}",
            ]
        lines = ["#!/bin/sh", *start, *(ln.format(local=local, remote=remote) for ln in self.rc_lines)]
        if self.observer:
            lines.append(
                f"mavlink start -x -u {v.ports['observer_local']} -r 200000 -m minimal -o {v.ports['observer']}"
            )
        (v.workdir / "rc" / "px4-rc.mavlink").write_text("\n".join(lines) + "\n")
        lat, lon, alt, _ = v.home
        env = dict(os.environ)
        env.update(
            PX4_SYS_AUTOSTART="10040",
            PX4_SIM_MODEL="sihsim_quadx",
            PX4_HOME_LAT=f"{lat:.8f}",
            PX4_HOME_LON=f"{lon:.8f}",
            PX4_HOME_ALT=f"{alt:.2f}",
            PX4_SIM_SPEED_FACTOR=f"{self.speedup:g}",
            PATH=f"{v.workdir / 'rc'}:{self.bindir}:{os.environ.get('PATH', '/usr/bin:/bin')}",
        )
        for name, value in self.params[v.index].items():
            env[f"PX4_PARAM_{name}"] = str(value)
        self._popen(v, [str(self.bindir / "px4"), "-i", str(v.instance), "-d", str(self.px4_root / "etc")], env)

    def _streams(self, c: Client) -> None:
        for msg_id in PX4_NOISY_STREAMS:
            c.command(COMMAND["SET_MESSAGE_INTERVAL"], msg_id, -1, wait=False)
        c.command(COMMAND["SET_MESSAGE_INTERVAL"], 33, 250000)


# ------------------------------------------------------------------ a small MAVLink client


class Client:
    """Just enough pymavlink for tests against a vehicle: the latest message of each type from the
    autopilot (component 1), reassembled STATUSTEXTs, COMMAND_ACKs by command, the vehicle's own
    clock (its ``time_boot_ms``), and a GCS HEARTBEAT every ``GCS_HEARTBEAT_S`` of wall time from
    a thread of its own (so that a busy test never lets PX4's sim-time GCS time-out lapse)."""

    def __init__(self, url: str, sysid: int, exited=lambda: False, describe=lambda: "vehicle", dialect="ardupilotmega"):
        self.sysid = sysid
        self.conn = mavutil.mavlink_connection(
            url, dialect=dialect, source_system=250, source_component=190, autoreconnect=False
        )
        self.mav = self.conn.mav
        self.exited, self.describe = exited, describe
        self.last: dict = {}
        self.by_component: dict[tuple[int, str], object] = {}  # (component, type) -> latest
        self.seen: set[str] = set()  # message types from the autopilot since the last ``forget_seen``
        self.texts: list[tuple[float, int, str]] = []  # (vehicle s, severity, text)
        self.acks: dict[tuple[int, int], int] = {}  # (component, command) -> result
        self.modes: list[int] = []  # the autopilot's custom_mode, each change in turn
        self.heartbeats = 0
        #: frames from the autopilot (component 1), and how many did not follow the last one's sequence number
        self.autopilot_frames = self.autopilot_seq_gaps = self._last_seq = 0
        #: (lat, lon) of each GLOBAL_POSITION_INT heard before any HOME_POSITION
        self.positions_before_home: set[tuple[int, int]] = set()
        self.vehicle_s = 0.0
        self._chunks: dict[int, list[str]] = {}
        self._heard = threading.Event()  # the vehicle has spoken: a udpin link knows where to send
        self._closed = threading.Event()
        self._beat_enc = mavutil.mavlink.MAVLink(None, srcSystem=250, srcComponent=190)  # its own sequence
        self._beat = threading.Thread(target=self._beat_loop, name="gcs-heartbeat", daemon=True)
        self._beat.start()

    heartbeat = property(lambda self: self.last.get("HEARTBEAT"))
    home = property(lambda self: self.last.get("HOME_POSITION"))
    armed = property(lambda self: bool(self.heartbeat and self.heartbeat.base_mode & 128))

    @property
    def fix_type(self) -> int:
        g = self.last.get("GPS_RAW_INT")
        return g.fix_type if g else 0

    def ready(self, stack: str) -> bool:
        """A usable position: 3D fix, home, and the EKF flags (ArduPilot) or the pre-arm bit (PX4)."""
        if self.fix_type < 3 or self.home is None:
            return False
        if stack == "ardupilot":
            e = self.last.get("EKF_STATUS_REPORT")
            # ATTITUDE|VEL_HORIZ|POS_HORIZ_ABS|PRED_POS_HORIZ_ABS set, CONST_POS_MODE (0x80) clear
            return e is not None and (e.flags & 0x213) == 0x213 and not e.flags & 0x80
        s = self.last.get("SYS_STATUS")
        return s is not None and bool(s.onboard_control_sensors_health & 0x10000000)

    def forget_seen(self) -> None:
        self.seen = set()

    def hello(self) -> None:
        """A GCS heartbeat now."""
        frame = self._beat_enc.heartbeat_encode(6, 8, 0, 0, 0).pack(self._beat_enc)  # MAV_TYPE_GCS, INVALID
        with contextlib.suppress(OSError):
            self.conn.write(frame)

    def _beat_loop(self) -> None:
        self._heard.wait()
        while not self._closed.wait(GCS_HEARTBEAT_S):
            self.hello()

    def pump(self, seconds: float = 0.0) -> None:
        end = time.monotonic() + seconds
        n = 0
        while True:
            msg = self.conn.recv_match(blocking=False)
            if msg is None:
                if time.monotonic() >= end:
                    return
                time.sleep(0.003)
                continue
            n += 1
            self._handle(msg)
            if n % 200 == 0 and time.monotonic() > end + 0.05:
                return  # a link that never drains must not hold us here

    def _handle(self, msg) -> None:
        self._heard.set()
        kind = msg.get_type()
        if msg.get_srcSystem() != self.sysid or kind == "BAD_DATA":
            return
        comp = msg.get_srcComponent()
        self.by_component[(comp, kind)] = msg
        if kind == "COMMAND_ACK":
            self.acks[(comp, msg.command)] = msg.result
        if comp != 1:
            return
        if self.autopilot_frames and msg.get_seq() != (self._last_seq + 1) % 256:
            self.autopilot_seq_gaps += 1
        self.autopilot_frames += 1
        self._last_seq = msg.get_seq()
        self.seen.add(kind)
        self.last[kind] = msg
        if kind == "GLOBAL_POSITION_INT" and "HOME_POSITION" not in self.last:
            self.positions_before_home.add((msg.lat, msg.lon))
        tb = getattr(msg, "time_boot_ms", None)
        if tb is not None:
            self.vehicle_s = max(self.vehicle_s, tb / 1e3)
        if kind == "TIMESYNC" and msg.tc1 == 0:  # the vehicle's own request carries its clock (ns)
            self.vehicle_s = max(self.vehicle_s, msg.ts1 / 1e9)
        elif kind == "HEARTBEAT":
            self.heartbeats += 1
            if not self.modes or self.modes[-1] != msg.custom_mode:
                self.modes.append(msg.custom_mode)
        elif kind == "STATUSTEXT":
            self._text(msg)

    def _text(self, msg) -> None:
        """Texts over 50 characters come in chunks (same id, chunk_seq 0, 1, ...); PX4 ends its
        texts with a tab (also sent as an event)."""
        text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
        if getattr(msg, "id", 0):
            parts = self._chunks.setdefault(msg.id, [])
            parts.append(text)
            if len(text) == 50:
                return
            text = "".join(self._chunks.pop(msg.id))
        self.texts.append((self.vehicle_s, msg.severity, text.rstrip("\t")))

    def wait(self, cond, timeout_s: float, what: str) -> None:
        """Pump until ``cond()`` (wall-clock bound); fail naming the vehicle and its last texts."""
        deadline = time.monotonic() + timeout_s
        while not cond():
            if self.exited():
                raise SitlError(f"{self.describe()} exited while waiting for {what}")
            if time.monotonic() > deadline:
                raise SitlError(
                    f"{self.describe()}: no {what} within {timeout_s:.0f} s wall "
                    f"(last STATUSTEXT: {[t for _, _, t in self.texts[-3:]]})"
                )
            self.pump(0.03)

    def wait_vehicle_s(self, seconds: float, timeout_s: float = 60.0) -> None:
        """Let ``seconds`` of the vehicle's own time pass (by its time_boot_ms and TIMESYNC)."""
        end = self.vehicle_s + seconds
        self.wait(lambda: self.vehicle_s >= end, timeout_s, f"{seconds:g} s of vehicle time")

    def wait_heartbeats(self, n: int, timeout_s: float = 60.0) -> None:
        """Let n heartbeats pass (1 Hz of vehicle time on both stacks), where no message carries a clock."""
        end = self.heartbeats + n
        self.wait(lambda: self.heartbeats >= end, timeout_s, f"{n} heartbeats")

    def command(
        self, cmd: int, *params: float, component: int = 1, wait: bool = True, timeout_s: float = 5.0, tries: int = 1
    ) -> int | None:
        """COMMAND_LONG; returns the ACK's result from ``component``, or None if none came."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(tries):
            self.acks.pop((component, cmd), None)
            self.mav.command_long_send(self.sysid, component, cmd, attempt, *p)
            if not wait:
                return None
            end = time.monotonic() + timeout_s
            while time.monotonic() < end:
                self.pump(0.01)
                if (component, cmd) in self.acks:
                    return self.acks.pop((component, cmd))
        return None

    def command_int(
        self, cmd: int, frame: int, p1_4, lat_e7: int, lon_e7: int, z: float, timeout_s: float = 5.0
    ) -> int | None:
        self.acks.pop((1, cmd), None)
        self.mav.command_int_send(self.sysid, 1, frame, cmd, 0, 0, *p1_4, lat_e7, lon_e7, z)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.pump(0.01)
            if (1, cmd) in self.acks:
                return self.acks.pop((1, cmd))
        return None

    def arm_until_accepted(self, timeout_s: float) -> dict:
        deadline = time.monotonic() + max(timeout_s, 5.0)
        refusals = 0
        first_text = len(self.texts)
        while True:
            result = self.command(COMMAND["COMPONENT_ARM_DISARM"], 1, timeout_s=2.0)
            if result == 0:
                self.wait(lambda: self.armed, 10, "armed HEARTBEAT")
                texts = sorted({t for _, _, t in self.texts[first_text:]})[:5]
                return {"arm_refusals": refusals, "armed_vehicle_s": self.vehicle_s, "texts_while_arming": texts}
            refusals += 1
            if time.monotonic() > deadline:
                raise SitlError(
                    f"{self.describe()}: arming refused {refusals} times (MAV_RESULT {result}); "
                    f"last STATUSTEXT: {[t for _, _, t in self.texts[-3:]]}"
                )
            self.pump(0.5)

    def close(self) -> None:
        self._closed.set()
        self._heard.set()
        self._beat.join(timeout=2)
        with contextlib.suppress(OSError):
            self.conn.close()


# ------------------------------------------------------------------ cleanup on every exit path


def _signal(v: Vehicle, sig: int) -> None:
    """Signal the vehicle's own process group (nice and the autopilot), by its PID."""
    if v.proc is None or v.proc.poll() is not None:
        return
    try:
        os.killpg(v.proc.pid, sig)
    except ProcessLookupError:
        pass
    except PermissionError:
        with contextlib.suppress(ProcessLookupError):
            os.kill(v.proc.pid, sig)


def _stop_all() -> None:
    for fleet in list(_LIVE):
        fleet.stop()


_installed = False


def _install_handlers() -> None:
    """atexit, plus SIGTERM/SIGHUP -> stop every fleet, then the previous handler (main thread only)."""
    global _installed
    if _installed:
        return
    _installed = True
    atexit.register(_stop_all)
    if threading.current_thread() is not threading.main_thread():
        return
    for sig in (signal.SIGTERM, signal.SIGHUP):
        previous = signal.getsignal(sig)

        def handler(signum, frame, previous=previous):
            _stop_all()
            if callable(previous):
                previous(signum, frame)
            else:
                raise SystemExit(128 + signum)

        signal.signal(sig, handler)


def offset(lat: float, lon: float, north_m: float, east_m: float) -> tuple[float, float]:
    """A point north_m / east_m from (lat, lon), on the WGS-84 ellipsoid's local radii."""
    a, f = 6378137.0, 1 / 298.257223563
    e2 = f * (2 - f)
    s = math.sin(math.radians(lat))
    rn = a / math.sqrt(1 - e2 * s * s)
    rm = a * (1 - e2) / (1 - e2 * s * s) ** 1.5
    return lat + math.degrees(north_m / rm), lon + math.degrees(east_m / (rn * math.cos(math.radians(lat))))
