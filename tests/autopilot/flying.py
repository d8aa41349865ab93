"""What the real-stack tests share: the short mission they fly (a 600 m map, 3 steps of 20 s,
20-35 m altitudes, homes 30 m AMSL so that an AMSL/relative mix-up shows as a wrong height),
the independent observer of every vehicle, and the check of a flight against what it saw."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from acr_flight import geo
from acr_flight.config import load_config
from helpers import ROOT, Pilot, assert_kept_in, bridge_flight_commands_after

HOME_AMSL_M = 30.0
PAD_SPACING_M = 10.0
WATCHED_XY = (450.0, 300.0)
OVERRIDES = {
    "map__width_m": 600.0,
    "map__height_m": 600.0,
    "map__origin__alt_m": HOME_AMSL_M,
    "camera__base_radius_m": 200.0,
    "actions__alpha_m": 80.0,
    "actions__beta_m": 57.0,
    "episode__step_s": 20.0,
    "episode__num_steps": 3,
    "users__num_users": 10,
    "fleet__num_non_agents": 1,
    "fleet__non_agent_distance_m": 150.0,
    "fleet__survey_altitude_m": 20.0,
}
CFG = load_config(**OVERRIDES)
AGENTS = CFG.fleet.num_agents
#: Launch pads in the middle of the map, PAD_SPACING_M apart (landing columns of their own).
PADS = [(300.0 + PAD_SPACING_M * k, 300.0) for k in range(AGENTS)]
#: Wall seconds a whole run may take on a loaded 2-core host.
RUN_TIMEOUT_S = 600


def homes() -> list[tuple[float, float, float, float]]:
    out = []
    for x, y in [*PADS, WATCHED_XY]:
        lat, lon = geo.map_to_geodetic(CFG.map.origin, x, y)
        out.append((float(lat), float(lon), HOME_AMSL_M, 0.0))
    return out


# ---------------------------------------------------------------- the independent view


class Observer:
    """Samples every vehicle's position and arming on its own second link, in a thread; on the same
    links it is each vehicle's second ground station (``pilots[k]``, ``helpers.Pilot``), which
    keeps the mode timeline and sends what a safety pilot sends."""

    def __init__(self, fleet):
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink import mavutil

        self.vehicles = fleet.vehicles
        self.conns = []
        for v in self.vehicles:
            conn = mavutil.mavlink_connection(
                v.observer_url, dialect="ardupilotmega", source_system=240, source_component=190, autoreconnect=True
            )
            self.conns.append(conn)
        self.pilots = [Pilot(conn, v.sysid) for conn, v in zip(self.conns, self.vehicles)]
        self.samples: list[list[tuple]] = [[] for _ in self.vehicles]  # (wall, x, y, rel_alt, armed)
        self.armed = [False] * len(self.vehicles)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        asked = [0.0] * len(self.conns)
        while not self._stop.is_set():
            for k, (v, conn) in enumerate(zip(self.vehicles, self.conns)):
                if time.monotonic() - asked[k] > 5.0:  # ArduPilot's SERIAL1 streams only on request
                    asked[k] = time.monotonic()
                    conn.mav.heartbeat_send(6, 8, 0, 0, 0)
                    conn.mav.command_long_send(v.sysid, 1, 511, 0, 33, 2e5, 0, 0, 0, 0, 0)
                while (msg := conn.recv_match(blocking=False)) is not None:
                    if msg.get_srcSystem() != v.sysid or msg.get_srcComponent() != 1:
                        continue
                    if msg.get_type() == "HEARTBEAT" and msg.autopilot != 8:
                        self.armed[k] = bool(msg.base_mode & 128)
                        self.pilots[k].feed(msg)
                    elif msg.get_type() == "GLOBAL_POSITION_INT" and (msg.lat or msg.lon):
                        x, y = geo.geodetic_to_map(CFG.map.origin, msg.lat / 1e7, msg.lon / 1e7)
                        self.samples[k].append((time.monotonic(), x, y, msg.relative_alt / 1e3, self.armed[k]))
            self._stop.wait(0.02)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        for conn in self.conns:
            conn.close()

    def since(self, k: int, wall: float) -> np.ndarray:
        return np.array([s[1:] for s in self.samples[k] if s[0] >= wall], dtype=float).reshape(-1, 4)


def check_flight(obs: Observer, since: float, out: Path, flown: list[int]) -> dict:
    """The independent view of a run: each agent in ``flown`` climbed, reached the setpoints the
    bridge sent, stayed in the area, came home, landed and disarmed. Returns figures for the report."""
    setpoints = json.loads((out / "setpoints.json").read_text())
    report = {}
    for i in flown:
        s = obs.since(i, since)
        assert len(s), f"uav_{i}: nothing observed"
        x, y, alt, armed = s.T
        survey = CFG.survey_altitude_of(i)
        assert alt.max() > survey - 1.5, f"uav_{i} climbed to {alt.max():.1f} m, not {survey} m"
        airborne = alt > 2.0
        inside = (x >= -5) & (x <= CFG.map.width_m + 5) & (y >= -5) & (y <= CFG.map.height_m + 5)
        assert inside[airborne].all(), f"uav_{i} left the area"
        misses = []
        for sp in (sp for sp in setpoints if sp["uav"] == i and "goto" in sp["via"]):
            d = np.hypot(x - sp["x_m"], y - sp["y_m"])
            near = (d < 5.0) & (np.abs(alt - sp["alt_m"]) < 2.5)
            if not near.any():
                misses.append((sp["x_m"], sp["y_m"], round(float(d.min()), 1)))
        assert not misses, f"uav_{i} never reached setpoints {misses}"
        # on its own pad: nearer it than half the spacing, so never on a neighbour's (PX4 SIH lands
        # up to ~4 m off home with its simulated GPS)
        pad = PADS[i]
        off_m = math.hypot(x[-1] - pad[0], y[-1] - pad[1])
        assert off_m < PAD_SPACING_M / 2, f"uav_{i} ended at ({x[-1]:.1f}, {y[-1]:.1f}), {off_m:.1f} m off its pad"
        assert alt[-1] < 1.5 and not armed[-1], f"uav_{i} not landed and disarmed (alt {alt[-1]:.1f})"
        report[f"uav_{i}"] = {"max_alt_m": round(float(alt.max()), 1), "samples": len(s)}
    return report


def run_cli(*args: str, timeout: float = RUN_TIMEOUT_S) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "acr_flight.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


class Fleets:
    """Several SITL fleets (of one stack or both) seen as one: their vehicles and URLs in order."""

    def __init__(self, *fleets):
        self.vehicles = [v for f in fleets for v in f.vehicles]
        self.urls = [v.url for v in self.vehicles]


def deploy_args(fleet, files, out: Path, stack: str | None, watch: bool) -> list[str]:
    """``acr deploy``'s arguments for ``fleet``'s agents (and its next vehicle, watched); ``stack``:
    the ``--autopilot`` given (None: none, each vehicle flown as its HEARTBEAT says)."""
    urls = fleet.urls
    return [
        "deploy",
        "--config",
        str(files["config"]),
        "--endpoints",
        ",".join(urls[:AGENTS]),
        *(["--watch", urls[AGENTS]] if watch else []),
        *(["--autopilot", stack] if stack else []),
        "--policy",
        str(files["policy"]),
        "--briefing",
        str(files["briefing"]),
        "--out",
        str(out),
        "--connect-timeout",
        "60",
    ]


class DeployRun:
    """``acr deploy`` as its own process, its stderr read in a thread: ``airborne`` is set once it
    says the fleet is up. Stop it with ``stop`` (killed if still running), on every path."""

    def __init__(self, argv: list[str]):
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "acr_flight.cli", *argv],
            cwd=ROOT,
            stderr=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        self.lines: list[str] = []
        self.airborne = threading.Event()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.lines.append(line)
            if "airborne" in line:
                self.airborne.set()

    def wait_airborne(self) -> None:
        assert self.airborne.wait(RUN_TIMEOUT_S / 2), self.tail()
        time.sleep(CFG.episode.step_s / 4)  # into the first decision step, in the air

    def wait(self) -> int:
        return self.proc.wait(RUN_TIMEOUT_S)

    def tail(self) -> str:
        return "".join(self.lines[-30:])

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def fly_with_pilot(fleet, obs: Observer, argv: list[str], takes: dict[int, str]) -> tuple[int, dict[int, float], str]:
    """Deploy, and once the fleet is in its first decision step let each agent's second ground
    station (the observer's link) take it into a mode; returns the exit code, the wall time each
    vehicle first showed the pilot's mode, and the deploy's stderr."""
    run = DeployRun(argv)
    taken: dict[int, float] = {}
    try:
        run.wait_airborne()
        for i, mode in takes.items():
            taken[i] = obs.pilots[i].take(mode)
        rc = run.wait()
    finally:
        run.stop()
    return rc, taken, "".join(run.lines)


def check_takeover(obs: Observer, summary: dict, out: Path, taken: dict[int, float], landing: bool) -> dict:
    """The pilot's view and the bridge's log of each vehicle taken: handed over in the pilot's mode,
    kept in it until disarmed (``landing``: waits up to 2 minutes for that), not in the policy's
    alive mask from then on, no flight command sent it after; returns each mode timeline."""
    handed = {k["uav"]: k for k in summary["taken_over"]}
    report = {}
    for i, t in taken.items():
        name, pilot = f"uav_{i}", obs.pilots[i]
        mode = next(m for tt, m, _ in pilot.beats if tt >= t)
        assert name in handed and handed[name]["mode"] == mode, summary["taken_over"]
        if landing:
            deadline = time.monotonic() + 120.0
            while pilot.modes_after(t)[-1][1] and time.monotonic() < deadline:
                time.sleep(0.5)
        timeline = assert_kept_in(pilot, mode, t)
        if landing:
            assert timeline[-1][1] is False, f"{name} not seen disarmed: {timeline}"
        sent = bridge_flight_commands_after(out / f"{name}.tlog", handed[name]["wall_time_s"])
        assert sent == [], f"{name}: the bridge flew it after the handover: {sent}"
        step = next(e["step"] for e in summary["events"] if e["kind"] == "taken_over" and e["uav"] == name)
        assert not any(alive[i] for alive in summary["agent_alive"][step or 0 :]), summary["agent_alive"]
        report[name] = {"why": handed[name]["why"], "timeline": timeline, "step": step}
    return report


def deploy_observed(
    fleet, files, out: Path, stack: str | None = None
) -> tuple[subprocess.CompletedProcess, dict, dict, float]:
    """``acr deploy`` of every vehicle of ``fleet`` as an agent (none watched), each watched by an
    ``Observer`` closed before the fleet stops (its links must not outlive the vehicles). Checks
    that it flew every step and the flight (``check_flight``); returns (process, summary, the
    observer's report, wall seconds)."""
    obs = Observer(fleet)
    try:
        t0 = time.monotonic()
        proc = run_cli(*deploy_args(fleet, files, out, stack, watch=False))
        wall = time.monotonic() - t0
    finally:
        obs.close()
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = summary_of(out)
    assert summary["steps"] == CFG.episode.num_steps and summary["unaccounted"] == []
    return proc, summary, check_flight(obs, t0, out, list(range(AGENTS))), wall


def summary_of(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def record(name: str, wall_s: float, summary: dict, extra: dict) -> None:
    """One JSON line per scenario (wall time, steps, measured beside modelled energy) appended to
    $ACR_SCENARIO_LOG when it is set, for reports."""
    path = os.environ.get("ACR_SCENARIO_LOG")
    if not path:
        return
    line = {
        "scenario": name,
        "wall_s": round(wall_s, 1),
        "steps": summary.get("steps"),
        "energy_model_wh": summary.get("energy_model_wh"),
        "energy_measured_wh": summary.get("energy_measured_wh"),
        "battery_source": summary.get("battery", {}).get("source"),
        **extra,
    }
    with open(path, "a") as f:
        f.write(json.dumps(line) + "\n")
