"""Start N ArduCopter SITL or N PX4 SITL (SIH) vehicles for tests, each in its own temporary folder,
with collision-free ports and instance ids, wait until each is ready to arm, hand out one pymavlink URL
per vehicle, and stop them by PID (context manager; cleanup on exceptions, atexit and SIGTERM).

    from sitl import ArduPilotFleet, Px4Fleet
    with ArduPilotFleet(4, speedup=10, homes=[...], params=[{"RTL_ALT": 5000}, ...]) as fleet:
        fleet.wait_ready()            # GPS 3D fix, home, EKF (ArduPilot) / pre-arm bit (PX4), test-arm
        urls = fleet.urls             # e.g. ["udpin:127.0.0.1:24562", ...]

The stacks are found through ACR_ARDUPILOT_SITL (path of the arducopter binary; copter.parm is taken
from the same folder) and ACR_PX4_SITL (folder holding bin/px4 and etc/). ``available()`` says
whether a stack is there (tests marked ``autopilot`` skip otherwise).

Port rules used here (measured, see FINDINGS.md):
- ArduCopter instance I binds TCP 5760+10I (SERIAL0, unless --serial0 moves it), 5762+10I, 5763+10I
  (SERIAL1/2) and UDP 5501+10I (RC input). SERIAL0 is put on UDP: ``--serial0 udpclient:127.0.0.1:P``,
  so the vehicle boots without waiting for a TCP client and sends to P; the bridge uses
  ``udpin:127.0.0.1:P`` (replies go to the vehicle's source port).
- PX4 instance I: the stock px4-rc.mavlink sends the API link to 14540+I (14549 for every I >= 10)
  and a GCS link to 14550, and binds 14580+I, 18570+I, 14280+I, 13030+I, 19450+I. This module puts
  its own ``px4-rc.mavlink`` first on PATH (rcS sources it by name through PATH), which starts
  only the API link: ``mavlink start -x -u L -r 4000000 -f -m onboard -o P`` with L and P chosen
  free here. Nothing is sent to the shared 14549/14550. URL: ``udpin:127.0.0.1:P``.
- PX4 takes /tmp/px4_lock-I and /tmp/px4-sock-I; instance ids are drawn from 20..39 by default
  and skipped while another process holds them.
- The px4-* helper links of bin/ may be plain 3-byte files (a copy that lost its symlinks):
  rcS then fails ("px4-param: Permission denied"). A private folder of symlinks is made and run.
"""

from __future__ import annotations

import atexit
import contextlib
import fcntl
import math
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

ENV_ARDUPILOT = "ACR_ARDUPILOT_SITL"
ENV_PX4 = "ACR_PX4_SITL"
LOCK_DIR = Path(tempfile.gettempdir()) / "acr_sitl_locks"
DEFAULT_INSTANCES = range(20, 40)
#: UDP ports for the vehicles' links are taken from here (not the 14540-14560 that PX4, MAVSDK,
#: QGroundControl and `acr sim` use by default).
LINK_PORT_BASE = 24500

_LIVE: set[SitlFleet] = set()


class SitlError(RuntimeError):
    """A SITL instance could not be started, or did not become ready in time."""


def available(stack: str) -> bool:
    """Whether the environment points at a usable stack ('ardupilot' or 'px4')."""
    try:
        if stack == "ardupilot":
            return os.access(_ardupilot_binary(), os.X_OK)
        return os.access(Path(_px4_root()) / "bin" / "px4", os.X_OK)
    except SitlError:
        return False


def _ardupilot_binary() -> str:
    path = os.environ.get(ENV_ARDUPILOT)
    if not path:
        raise SitlError(f"{ENV_ARDUPILOT} is not set (path of the arducopter SITL binary)")
    return path


def _px4_root() -> str:
    path = os.environ.get(ENV_PX4)
    if not path:
        raise SitlError(f"{ENV_PX4} is not set (folder with bin/px4 and etc/)")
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

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc else None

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
        default_home = (37.5108, 127.0136, 0.0, 0.0)
        if homes is None:  # one launch pad per vehicle, spacing_m apart towards the east
            lat, lon, alt, yaw = default_home
            homes = [_offset(lat, lon, 0.0, k * spacing_m) + (alt, yaw) for k in range(n)]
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

    # -- context manager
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
        _install_handlers()
        _LIVE.add(self)
        try:
            for k in range(self.n):
                v = self._allocate(k)
                self.vehicles.append(v)
                self._spawn(v)
        except BaseException:
            self.stop()
            raise
        return self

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
        log = open(v.workdir / "sitl.log", "wb")
        cmd = (["nice", "-n", str(self.nice)] if self.nice else []) + argv
        try:
            v.proc = subprocess.Popen(
                cmd,
                cwd=v.workdir,
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        finally:
            log.close()
        (v.workdir / "cmdline").write_text(" ".join(cmd) + "\n")

    # -- stopping
    def stop(self, timeout_s: float = 5.0) -> None:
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

    # -- readiness
    def wait_ready(self, timeout_s: float = 120.0, test_arm: bool = True) -> list[dict]:
        """Wait (wall clock, all vehicles in parallel) until each vehicle is ready to arm; with
        ``test_arm`` prove it by arming and disarming once. Returns what was measured per vehicle."""
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=self.n) as pool:
            results = list(pool.map(lambda v: self._wait_one(v, timeout_s, test_arm), self.vehicles))
        return results

    def _wait_one(self, v: Vehicle, timeout_s: float, test_arm: bool) -> dict:
        raise NotImplementedError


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
        super().__init__(n, speedup, **kw)
        self.binary = binary or _ardupilot_binary()
        self.defaults = defaults or str(Path(self.binary).with_name("copter.parm"))
        self.model = model

    def _allocate(self, k: int) -> Vehicle:
        def ports_free(i: int) -> bool:
            return all(_tcp_free(5760 + 10 * i + d) for d in (0, 2, 3)) and _udp_free(5501 + 10 * i)

        i, ilock = self._take_instance(ports_free)
        port, plock = self._take_udp_port(LINK_PORT_BASE + 2 * i)
        wd = self.root / f"vehicle{k}-I{i}"
        wd.mkdir(parents=True)
        return Vehicle(
            k,
            i,
            i + 1,
            f"udpin:127.0.0.1:{port}",
            wd,
            self.homes[k],
            {"link": port, "serial1_tcp": 5762 + 10 * i, "serial2_tcp": 5763 + 10 * i},
            locks=[ilock, plock],
            observer_url=f"tcp:127.0.0.1:{5762 + 10 * i}",
        )

    def _spawn(self, v: Vehicle) -> None:
        defaults = [self.defaults]
        if self.params[v.index]:
            extra = v.workdir / "extra.parm"
            extra.write_text("".join(f"{k} {val}\n" for k, val in self.params[v.index].items()))
            defaults.append(str(extra))
        lat, lon, alt, yaw = v.home
        self._popen(
            v,
            [
                self.binary,
                "--model",
                self.model,
                "--speedup",
                f"{self.speedup:g}",
                "--defaults",
                ",".join(defaults),
                "-I",
                str(v.instance),
                "--sysid",
                str(v.sysid),
                "--home",
                f"{lat:.8f},{lon:.8f},{alt:.2f},{yaw:.1f}",
                "-w",
                "--serial0",
                f"udpclient:127.0.0.1:{v.ports['link']}",
            ],
        )

    def _wait_one(self, v: Vehicle, timeout_s: float, test_arm: bool) -> dict:
        m = _Mav(v.url, v.sysid)
        try:
            t0 = time.monotonic()
            m.wait(lambda: m.heartbeat is not None, 30, v, "first HEARTBEAT")
            for msg_id, hz in ((33, 4), (24, 2), (1, 2), (193, 2), (242, 1), (2, 2)):
                m.command(511, msg_id, 1e6 / hz)  # MAV_CMD_SET_MESSAGE_INTERVAL
            out = {"first_heartbeat_wall_s": time.monotonic() - t0}

            def ekf_ok():
                e = m.last.get("EKF_STATUS_REPORT")
                # ATTITUDE|VEL_HORIZ|POS_HORIZ_ABS|PRED_POS_HORIZ_ABS set, CONST_POS_MODE (0x80) clear
                return e is not None and (e.flags & 0x213) == 0x213 and not e.flags & 0x80

            m.wait(
                lambda: m.fix_type >= 3 and m.home is not None and ekf_ok(),
                timeout_s,
                v,
                "GPS 3D fix, home and EKF position",
            )
            out.update(ekf_ready_wall_s=time.monotonic() - t0, ekf_ready_sim_s=m.sim_s)
            if test_arm:
                m.command(176, 1, 4)  # MAV_CMD_DO_SET_MODE GUIDED
                out.update(m.arm_until_accepted(timeout_s - (time.monotonic() - t0), v))
                out["armed_wall_s"] = time.monotonic() - t0
                m.command(400, 0)  # disarm again
                m.wait(lambda: not m.armed, 10, v, "disarm")
            v.ready = out
            return out
        finally:
            m.close()


class Px4Fleet(SitlFleet):
    """PX4 SITL with the SIH quadrotor (airframe 10040). ``params``: one dict per vehicle, passed as
    PX4_PARAM_<name> (SI units, e.g. RTL_RETURN_ALT in m). ``rc_lines``: extra lines for the
    instance's px4-rc.mavlink (e.g. ``mavlink stream -u {local} -s ATTITUDE -r 0``)."""

    kind = "px4"

    def __init__(
        self,
        n: int,
        speedup: float = 4,
        root: str | None = None,
        rc_lines: tuple[str, ...] = (),
        thin_streams: bool = True,
        observer: bool = False,
        **kw,
    ):
        super().__init__(n, speedup, **kw)
        self.px4_root = Path(root or _px4_root())
        self.rc_lines = tuple(rc_lines)
        self.observer = observer  # a second (normal-mode) MAVLink link per vehicle: ``Vehicle.observer_url``
        if thin_streams:  # onboard mode's 100 Hz ATTITUDE etc. cost a Python client ~1500 msgs/s at 4x
            self.rc_lines = (
                tuple(f"mavlink stream -u {{local}} -s {name} -r {rate}" for name, rate in PX4_THIN_RATES)
                + self.rc_lines
            )
        self.bindir = self.root / "bin"
        self._make_bindir()

    def _make_bindir(self) -> None:
        """px4 plus its px4-<module> client links, as real symlinks (whatever bin/ holds)."""
        self.bindir.mkdir()
        src = self.px4_root / "bin"
        (self.bindir / "px4").symlink_to(src / "px4")
        for entry in src.iterdir():
            if entry.name.startswith("px4-"):
                target = entry if entry.name.endswith(".sh") else Path("px4")
                (self.bindir / entry.name).symlink_to(target)

    def _allocate(self, k: int) -> Vehicle:
        i, ilock = self._take_instance(_px4_instance_free)
        remote, rlock = self._take_udp_port(LINK_PORT_BASE + 2 * i)
        local, llock = self._take_udp_port(remote + 1)
        wd = self.root / f"vehicle{k}-i{i}"
        (wd / "rc").mkdir(parents=True)
        v = Vehicle(
            k,
            i,
            i + 1,
            f"udpin:127.0.0.1:{remote}",
            wd,
            self.homes[k],
            {"link": remote, "px4_local": local},
            locks=[ilock, rlock, llock],
        )
        if self.observer:
            o_remote, orlock = self._take_udp_port(local + 1)
            o_local, ollock = self._take_udp_port(o_remote + 1)
            v.ports.update(observer=o_remote, observer_local=o_local)
            v.locks += [orlock, ollock]
            v.observer_url = f"udpin:127.0.0.1:{o_remote}"
        return v

    def _spawn(self, v: Vehicle) -> None:
        local, remote = v.ports["px4_local"], v.ports["link"]
        lines = [
            "#!/bin/sh",
            "# written by sitl.py: the API link only, to a port chosen for this vehicle",
            f"mavlink start -x -u {local} -r 4000000 -f -m onboard -o {remote}",
        ]
        if self.observer:
            lines.append(
                f"mavlink start -x -u {v.ports['observer_local']} -r 200000 -m normal -o {v.ports['observer']}"
            )
        lines += [ln.format(local=local, remote=remote) for ln in self.rc_lines]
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

    def _wait_one(self, v: Vehicle, timeout_s: float, test_arm: bool) -> dict:
        m = _Mav(v.url, v.sysid, gcs_heartbeat=True)
        try:
            t0 = time.monotonic()
            m.wait(lambda: m.heartbeat is not None, 30, v, "first HEARTBEAT")
            # the onboard link streams ~1500 messages/s of wall time at 4x; keep what is needed
            for msg_id in PX4_NOISY_STREAMS:
                m.command(511, msg_id, -1, wait=False)
            m.command(511, 33, 250000)
            out = {"first_heartbeat_wall_s": time.monotonic() - t0}

            def prearm_ok():
                s = m.last.get("SYS_STATUS")
                return s is not None and bool(s.onboard_control_sensors_health & 0x10000000)

            m.wait(
                lambda: m.fix_type >= 3 and m.home is not None and prearm_ok(),
                timeout_s,
                v,
                "GPS 3D fix, home and the pre-arm bit",
            )
            out.update(prearm_ok_wall_s=time.monotonic() - t0, prearm_ok_sim_s=m.sim_s)
            if test_arm:
                out.update(m.arm_until_accepted(timeout_s - (time.monotonic() - t0), v))
                out["armed_wall_s"] = time.monotonic() - t0
                m.command(400, 0)
                m.wait(lambda: not m.armed, 10, v, "disarm")
            v.ready = out
            return out
        finally:
            m.close()


#: Stream rates (Hz) written into px4-rc.mavlink when thin_streams: what a bridge needs, the rest off.
PX4_THIN_RATES = (
    ("ATTITUDE", 0),
    ("ATTITUDE_QUATERNION", 0),
    ("HIGHRES_IMU", 0),
    ("ODOMETRY", 0),
    ("LOCAL_POSITION_NED", 0),
    ("ALTITUDE", 0),
    ("ATTITUDE_TARGET", 0),
    ("DISTANCE_SENSOR", 0),
    ("POSITION_TARGET_LOCAL_NED", 0),
    ("POSITION_TARGET_GLOBAL_INT", 0),
    ("SERVO_OUTPUT_RAW_0", 0),
    ("VFR_HUD", 0),
    ("NAV_CONTROLLER_OUTPUT", 0),
    ("RC_CHANNELS", 0),
    ("WIND_COV", 0),
    ("ESC_INFO", 0),
    ("ESC_STATUS", 0),
    ("TIMESYNC", 0),
    ("OPTICAL_FLOW_RAD", 0),
    ("DEBUG", 0),
    ("DEBUG_VECT", 0),
    ("DEBUG_FLOAT_ARRAY", 0),
    ("NAMED_VALUE_FLOAT", 0),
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


# ------------------------------------------------------------------ a minimal MAVLink client


class _Mav:
    """Just enough pymavlink for readiness: latest messages, sim time, COMMAND_LONG with ACK."""

    def __init__(self, url: str, sysid: int, gcs_heartbeat: bool = False):
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink import mavutil

        self.sysid = sysid
        self.conn = mavutil.mavlink_connection(
            url, dialect="ardupilotmega", source_system=250, source_component=190, autoreconnect=False
        )
        self.mav = self.conn.mav
        self.last: dict = {}
        self.texts: list[str] = []
        self.acks: dict[int, int] = {}
        self.sim_s = 0.0
        self.gcs_heartbeat = gcs_heartbeat  # PX4 sends STATUSTEXT only to links that hear a GCS heartbeat
        self._hb_wall = 0.0

    heartbeat = property(lambda self: self.last.get("HEARTBEAT"))
    home = property(lambda self: self.last.get("HOME_POSITION"))
    armed = property(lambda self: bool(self.heartbeat and self.heartbeat.base_mode & 128))

    @property
    def fix_type(self) -> int:
        g = self.last.get("GPS_RAW_INT")
        return g.fix_type if g else 0

    def pump(self, seconds: float = 0.0) -> None:
        end = time.monotonic() + seconds
        n = 0
        while True:
            if self.gcs_heartbeat and time.monotonic() - self._hb_wall > 0.5:
                self._hb_wall = time.monotonic()
                self.mav.heartbeat_send(6, 8, 0, 0, 0)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID
            msg = self.conn.recv_match(blocking=False)
            if msg is None:
                if time.monotonic() >= end:
                    return
                time.sleep(0.005)
                continue
            n += 1
            if msg.get_srcSystem() == self.sysid and msg.get_type() != "BAD_DATA":
                kind = msg.get_type()
                if kind == "HEARTBEAT" and msg.get_srcComponent() != 1:
                    continue
                self.last[kind] = msg
                tb = getattr(msg, "time_boot_ms", None)
                if tb is not None:
                    self.sim_s = max(self.sim_s, tb / 1e3)
                if kind == "COMMAND_ACK":
                    self.acks[msg.command] = msg.result
                elif kind == "STATUSTEXT":
                    self.texts.append(msg.text)
            if n % 200 == 0 and time.monotonic() > end + 0.05:
                return

    def wait(self, cond, timeout_s: float, v: Vehicle, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not cond():
            if v.proc is not None and v.proc.poll() is not None:
                raise SitlError(
                    f"vehicle {v.index} (instance {v.instance}) exited with {v.proc.returncode} "
                    f"while waiting for {what}:\n{v.log_tail()}"
                )
            if time.monotonic() > deadline:
                raise SitlError(
                    f"vehicle {v.index} (instance {v.instance}): no {what} within {timeout_s:.0f} s "
                    f"(last STATUSTEXT: {self.texts[-3:]})"
                )
            self.pump(0.05)

    def command(self, cmd: int, *params: float, wait: bool = True, timeout_s: float = 1.5, tries: int = 3):
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(tries):
            self.acks.pop(cmd, None)
            self.mav.command_long_send(self.sysid, 1, cmd, attempt, *p)
            if not wait:
                return None
            end = time.monotonic() + timeout_s
            while time.monotonic() < end:
                self.pump(0.02)
                if cmd in self.acks:
                    return self.acks.pop(cmd)
        return None

    def arm_until_accepted(self, timeout_s: float, v: Vehicle) -> dict:
        deadline = time.monotonic() + max(timeout_s, 5.0)
        refusals = 0
        first_text = len(self.texts)
        while True:
            result = self.command(400, 1, timeout_s=1.0, tries=1)
            if result == 0:
                self.wait(lambda: self.armed, 10, v, "armed HEARTBEAT")
                return {
                    "arm_refusals": refusals,
                    "armed_sim_s": self.sim_s,
                    "texts_while_arming": sorted(set(self.texts[first_text:]))[:5],
                }
            refusals += 1
            if time.monotonic() > deadline:
                raise SitlError(
                    f"vehicle {v.index}: arming refused {refusals} times (MAV_RESULT {result}); "
                    f"last STATUSTEXT: {self.texts[-3:]}"
                )
            self.pump(0.5)

    def close(self) -> None:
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


def _offset(lat: float, lon: float, north_m: float, east_m: float) -> tuple[float, float]:
    """A point north_m / east_m from (lat, lon), on the WGS-84 ellipsoid's local radii."""
    a, f = 6378137.0, 1 / 298.257223563
    e2 = f * (2 - f)
    s = math.sin(math.radians(lat))
    rn = a / math.sqrt(1 - e2 * s * s)
    rm = a * (1 - e2) / (1 - e2 * s * s) ** 1.5
    return lat + math.degrees(north_m / rm), lon + math.degrees(east_m / (rn * math.cos(math.radians(lat))))


if __name__ == "__main__":  # smoke test: python sitl.py ardupilot|px4 [N]
    import json
    import sys

    stack = sys.argv[1] if len(sys.argv) > 1 else "ardupilot"
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 1
    cls = ArduPilotFleet if stack == "ardupilot" else Px4Fleet
    t = time.monotonic()
    with cls(n) as fleet:
        print("urls:", fleet.urls, "pids:", [v.pid for v in fleet.vehicles])
        print(json.dumps(fleet.wait_ready(), indent=1, default=str))
        cpu = [round(v.cpu_seconds(), 1) for v in fleet.vehicles]
        print(f"ready after {time.monotonic() - t:.1f} s wall; cpu s: {cpu}")
    print("stopped; alive:", fleet.alive())
