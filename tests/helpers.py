"""What several test folders share: paths, the CLI run as a user runs it, policy files, assertions.

Imported as ``helpers`` (pytest puts ``tests/`` on the path, see pyproject); fixtures stay
in each folder's ``conftest.py``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil
import pytest
from pymavlink.dialects.v20 import ardupilotmega as apm

from acr_flight import model
from acr_flight.learn.networks import build_nets
from acr_flight.learn.policy import save_policy
from acr_flight.resources import paper_config

ROOT = Path(__file__).resolve().parents[1]
PAPER = str(paper_config())
#: A MAVLink 2 signing key for tests.
KEY = bytes(range(1, 33))
#: The simulator's warm-up shortened (vehicle s) for tests that are not about it; the real-like
#: defaults are ArduPilot 10 / 20 / 40 s and PX4 2 / 3 / 5 s to fix, home and ready.
QUICK_WARMUP = {"gps_fix_after_s": 1.0, "home_after_s": 1.5, "ekf_ready_after_s": 2.0}


def group_spread_m(p: model.MdpParams, users: np.ndarray) -> np.ndarray:
    """Per world (B,), the mean distance of its users (B, N, 2) to their group's centre, over the
    groups of ``users.clusters`` (user n in group n mod G): ~125 m when a world's users were drawn
    in groups, ~900 m when drawn uniformly. A world counts as grouped below 4 sigma."""
    group = np.arange(p.num_users) % p.user_clusters
    return np.mean(
        [
            np.linalg.norm(users[:, group == g] - users[:, group == g].mean(1, keepdims=True), axis=-1).mean(1)
            for g in range(p.user_clusters)
        ],
        axis=0,
    )


def interrupt_session(proc: subprocess.Popen, timeout_s: float) -> int | None:
    """Ctrl-C to ``proc`` (started with ``start_new_session=True``): its exit status, or None when it
    was still running after ``timeout_s`` and its whole session (its children too) had to be killed."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return None


def acr(*args, timeout=120):
    """Run the ``acr`` CLI in a fresh interpreter, as a user would."""
    return subprocess.run(
        [sys.executable, "-m", "acr_flight.cli", *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


class AcrRun:
    """``acr ARGS`` in a fresh interpreter and a session of its own, as a user runs it, with every
    process it starts noted (psutil) while it runs: once it has exited, ``survivors`` are those
    still running. A parent's children are only listed while it lives, so the noting is done in
    ``wait`` / ``wait_until``; the session catches any started between two looks."""

    def __init__(self, *args, env: dict | None = None):
        self._out, self._err = tempfile.TemporaryFile(), tempfile.TemporaryFile()
        self.started = time.monotonic()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "acr_flight.cli", *map(str, args)],
            cwd=ROOT,
            stdin=subprocess.DEVNULL,
            stdout=self._out,
            stderr=self._err,
            env={**os.environ, **(env or {})},
            start_new_session=True,
        )
        self.seen: dict[int, psutil.Process] = {}

    def note(self) -> None:
        """Add the processes now under it (children, grandchildren, ...) to ``seen``."""
        try:
            for p in psutil.Process(self.proc.pid).children(recursive=True):
                self.seen.setdefault(p.pid, p)
        except psutil.NoSuchProcess:
            pass

    def wait_until(self, predicate, timeout_s: float, what: str) -> None:
        """Note its processes until ``predicate(self)`` holds; fails if it exits first or time runs out."""
        deadline = time.monotonic() + timeout_s
        while not predicate(self):
            self.note()
            if self.proc.poll() is not None:
                raise AssertionError(f"exited ({self.proc.returncode}) before {what}: {self.stderr[-2000:]}")
            if time.monotonic() > deadline:
                raise AssertionError(f"waited {timeout_s:g} s for {what}: {self.stderr[-2000:]}")
            time.sleep(0.05)

    def wait(self, timeout_s: float) -> int:
        """Its exit status, noting its processes until it exits; past ``timeout_s`` its session is
        killed and the test fails."""
        deadline = time.monotonic() + timeout_s
        while self.proc.poll() is None:
            self.note()
            if time.monotonic() > deadline:
                self.kill()
                raise AssertionError(f"still running after {timeout_s:g} s: {self.stderr[-2000:]}")
            time.sleep(0.05)
        self.wall_s = time.monotonic() - self.started
        return self.proc.returncode

    def signal(self, sig: int) -> None:
        """``sig`` to the command itself (not its session): what it started is its own to stop."""
        self.proc.send_signal(sig)

    @property
    def stdout(self) -> str:
        return _read(self._out)

    @property
    def stderr(self) -> str:
        return _read(self._err)

    def survivors(self, grace_s: float = 2.0) -> list[psutil.Process]:
        """The processes it started that still run ``grace_s`` after its exit (zombies do not count:
        they have exited), and any still in its session."""
        deadline = time.monotonic() + grace_s
        while True:
            left = [p for p in self._candidates() if _running(p)]
            if not left or time.monotonic() > deadline:
                return left
            time.sleep(0.1)

    def _candidates(self) -> list[psutil.Process]:
        found = dict(self.seen)
        for p in psutil.process_iter():
            try:
                if p.pid != self.proc.pid and os.getsid(p.pid) == self.proc.pid:
                    found.setdefault(p.pid, p)
            except (ProcessLookupError, PermissionError):
                continue
        return list(found.values())

    def kill(self) -> None:
        """SIGKILL to it and everything it started, by process id (a failed test leaves nothing)."""
        for p in [self.proc, *self._candidates()]:
            try:
                p.kill()
            except (psutil.NoSuchProcess, ProcessLookupError):
                pass
        self.proc.wait()


def _read(f) -> str:
    f.seek(0)
    return f.read().decode(errors="replace")


def _running(p: psutil.Process) -> bool:
    try:
        return p.is_running() and p.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def assert_left_nothing(run: AcrRun) -> None:
    """Nothing ``run`` started outlives it (any that does is killed, then named)."""
    left = run.survivors()
    if left:
        names = [f"{p.pid} {' '.join(p.cmdline()[:6])}" for p in left if _running(p)]
        run.kill()
        raise AssertionError(f"left running: {names}")


def tlog_messages(path: Path) -> list:
    """Every frame of a .tlog (an 8-byte timestamp, then the frame), parsed with the project's dialect."""
    from acr_flight import dialect

    conn = dialect.connect(str(path))
    out = []
    while (msg := conn.recv_msg()) is not None:
        out.append(msg)
    conn.close()
    return out


def tlog_systems(path: Path) -> set[int]:
    """The system ids of a .tlog's frames (the bridge is 245)."""
    return {m.get_srcSystem() for m in tlog_messages(path)}


def write_policy(path: Path, scheme: str, cfg, **shape) -> Path:
    """A policy file that fits the config (untrained weights: the wiring is what is tested);
    ``shape`` passes hidden / comm_layers / dense_layers to ``build_nets``."""
    p = model.MdpParams.from_config(cfg)
    save_policy(path, scheme, build_nets(scheme, model.obs_dim(p), **shape), p)
    return path


def assert_fenced(setpoints: list[dict], cfg, summary: dict) -> None:
    """Every setpoint the bridge sent lies in the map, at its own UAV's survey altitude (and there
    are some, unless the untrained policy chose only camera actions, which GPS noise can tip it to)."""
    moves = sum(a < 8 for step in summary.get("actions", []) for a in step)
    assert setpoints or not moves, f"the bridge sent no setpoints for {moves} moves"
    for s in setpoints:
        assert 0 <= s["x_m"] <= cfg.map.width_m and 0 <= s["y_m"] <= cfg.map.height_m, s
        assert s["alt_m"] == pytest.approx(cfg.survey_altitude_of(s["uav"]), abs=0.5), s


_APM = apm.MAVLink(None)


def decoded(msg):
    """ArduPilot's own messages (EKF_STATUS_REPORT) decoded even where the project's dialect lacks them
    (pymavlink gives them as UNKNOWN_<id>); a no-op once acr.xml includes ardupilotmega."""
    if not msg.get_type().startswith("UNKNOWN_"):
        return msg
    try:
        return _APM.decode(bytearray(msg.get_msgbuf()))
    except apm.MAVError:
        return msg


def kinds(summary: dict, kind: str, uav: str | None = None) -> list[dict]:
    """summary.json's events of one kind (and UAV)."""
    return [e for e in summary.get("events", []) if e["kind"] == kind and (uav is None or e["uav"] == uav)]


def assert_no_battery_emptied_in_air(fleet) -> None:
    """The simulator's own record (a deploy test's ``SimFleet``): no vehicle failed for an empty battery."""
    for i, events in enumerate(fleet.vehicle_events()):
        assert "failed: battery" not in events, (i, events)


# ---------------------------------------------------------------- the pilot in command

#: The commands that fly a vehicle (as bridge/authority.py has them): none may reach a vehicle
#: once the pilot in command has it.
FLIGHT_COMMAND_IDS = frozenset(
    {
        apm.MAV_CMD_COMPONENT_ARM_DISARM,
        apm.MAV_CMD_DO_SET_MODE,
        apm.MAV_CMD_NAV_TAKEOFF,
        apm.MAV_CMD_NAV_LAND,
        apm.MAV_CMD_NAV_RETURN_TO_LAUNCH,
        apm.MAV_CMD_DO_REPOSITION,
        apm.MAV_CMD_DO_CHANGE_SPEED,
    }
)
#: The ground station's own system id: neither the bridge's (245) nor the observers' (240).
PILOT_SYSID = 200


class Pilot:
    """A second ground station on one vehicle's own link, independent of the bridge: it sends what
    a safety pilot sends (RTL, a mode) and keeps every HEARTBEAT it hears as (wall s, mode, armed).
    ``Pilot.connect(url, sysid)`` opens its own link and listens in a thread until ``close``; an
    observer that already holds the vehicle's link makes one on it and ``feed``s it heartbeats."""

    def __init__(self, conn, sysid: int):
        self.conn, self.sysid = conn, sysid
        self.beats: list[tuple[float, str, bool]] = []
        self.autopilot: int | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @classmethod
    def connect(cls, url: str, sysid: int) -> Pilot:
        from pymavlink import mavutil  # after the project's import has set MAVLINK20

        conn = mavutil.mavlink_connection(
            url, dialect="ardupilotmega", source_system=PILOT_SYSID, source_component=190, autoreconnect=True
        )
        pilot = cls(conn, sysid)
        pilot._thread = threading.Thread(target=pilot._listen, daemon=True)
        pilot._thread.start()
        return pilot

    def _listen(self) -> None:
        next_hello = 0.0
        while not self._stop.is_set():
            if time.monotonic() >= next_hello:  # a GCS heartbeat: the vehicle learns this address
                next_hello = time.monotonic() + 1.0
                self.conn.mav.heartbeat_send(apm.MAV_TYPE_GCS, apm.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            msg = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1)
            if msg is not None:
                self.feed(msg)

    def feed(self, msg) -> None:
        """One HEARTBEAT heard on the link: kept if it is the vehicle's autopilot's."""
        from pymavlink import mavutil

        if msg.get_srcSystem() != self.sysid or msg.get_srcComponent() != 1:
            return
        if msg.autopilot == apm.MAV_AUTOPILOT_INVALID:
            return
        self.autopilot = msg.autopilot
        armed = bool(msg.base_mode & apm.MAV_MODE_FLAG_SAFETY_ARMED)
        self.beats.append((time.monotonic(), mavutil.mode_string_v10(msg), armed))

    def rtl(self) -> None:
        self.conn.mav.command_long_send(self.sysid, 1, apm.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0, 0)

    def set_mode(self, name: str) -> None:
        """DO_SET_MODE in the vehicle's own flavour (as an RC mode switch would set it)."""
        from pymavlink import mavutil

        if self.autopilot == apm.MAV_AUTOPILOT_PX4:
            base, main, sub = mavutil.px4_map[name]
            params = (float(base), float(main), float(sub))
        else:
            number = mavutil.mode_mapping_byname(apm.MAV_TYPE_QUADROTOR)[name]
            params = (float(apm.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(number), 0.0)
        self.conn.mav.command_long_send(self.sysid, 1, apm.MAV_CMD_DO_SET_MODE, 0, *params, 0, 0, 0, 0)

    def wait_mode(self, name: str, timeout_s: float, since: float = 0.0) -> float:
        """Wall time of the first heartbeat in mode ``name`` from ``since`` on."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            hits = [t for t, mode, _ in self.beats if mode == name and t >= since]
            if hits:
                return hits[0]
            time.sleep(0.05)
        raise AssertionError(f"sysid {self.sysid} never showed {name}; modes {sorted({m for _, m, _ in self.beats})}")

    def take(self, mode: str, timeout_s: float = 60.0) -> float:
        """Send the vehicle into ``mode`` (RTL by its command, any other by DO_SET_MODE) until it
        shows it, again every 2 s (a datagram can be lost); returns the wall time it first did."""
        start = time.monotonic()
        while True:
            if mode == "RTL":
                self.rtl()
            else:
                self.set_mode(mode)
            try:
                return self.wait_mode(mode, 2.0, since=start)
            except AssertionError:
                if time.monotonic() > start + timeout_s:
                    raise

    def modes_after(self, t0: float) -> list[tuple[str, bool]]:
        """(mode, armed) of every heartbeat from ``t0`` on, repeats folded."""
        out: list[tuple[str, bool]] = []
        for t, mode, armed in self.beats:
            if t >= t0 and (not out or out[-1] != (mode, armed)):
                out.append((mode, armed))
        return out

    def close(self) -> None:
        """Stop listening and close the link (only a link of its own)."""
        if self._thread is not None:
            self._stop.set()
            self._thread.join(5)
            self.conn.close()


def assert_kept_in(pilot: Pilot, mode: str, since: float) -> list[tuple[str, bool]]:
    """From ``since`` the vehicle stayed in the pilot's ``mode`` until it disarmed (whatever it
    shows once disarmed on the ground is the ground crew's); returns the mode timeline."""
    timeline = pilot.modes_after(since)
    for seen, armed in timeline:
        if not armed:
            break
        assert seen == mode, f"sysid {pilot.sysid} left the pilot's {mode}: {timeline}"
    return timeline


def bridge_flight_commands_after(tlog: Path, t_unix: float) -> list[str]:
    """The flight commands and setpoints the bridge sent on a link after ``t_unix`` (its .tlog)."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    out = []
    while (m := log.recv_match()) is not None:
        if m.get_srcSystem() != 245 or getattr(m, "_timestamp", 0.0) < t_unix:
            continue
        kind = m.get_type()
        if kind.startswith("SET_POSITION_TARGET") or (
            kind in ("COMMAND_LONG", "COMMAND_INT") and m.command in FLIGHT_COMMAND_IDS
        ):
            out.append(f"{kind} {getattr(m, 'command', '')}")
    log.close()
    return out
