"""The bridge against real autopilots: ArduCopter SITL and PX4 SITL (SIH), four agents and one
watched non-agent each, flown by ``acr deploy`` and ``acr mission run`` as a user runs them.

An independent pymavlink link to every vehicle (ArduPilot's SERIAL1, a second PX4 MAVLink
instance) watches what really happens: the climb, each setpoint the bridge sent reached within
a few metres, no position outside the mission area, the return home, the landing and the disarm.

Stacks come from ACR_ARDUPILOT_SITL / ACR_PX4_SITL (``sitl.py``); unset, these tests skip with a
one-line reason; set, a stack that does not start fails them. Each fleet is started once per
module and used in order: a refusal before anything flies, then the flights, the destructive
one (a vehicle killed mid-mission) last. Homes sit at 30 m AMSL, so an AMSL/relative mix-up
shows as a wrong height. The mission is short: a 600 m map, 3 steps of 20 s, 20-35 m altitudes.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

import sitl
from acr_flight import cli, geo
from acr_flight.config import load_config
from helpers import ROOT, write_policy

pytestmark = [pytest.mark.autopilot, pytest.mark.slow]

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


def _available(stack: str) -> None:
    env = sitl.ENV_ARDUPILOT if stack == "ardupilot" else sitl.ENV_PX4
    if not os.environ.get(env):
        pytest.skip(f"{env} is not set: no real {stack} stack to fly against")


def _homes() -> list[tuple[float, float, float, float]]:
    out = []
    for x, y in [*PADS, WATCHED_XY]:
        lat, lon = geo.map_to_geodetic(CFG.map.origin, x, y)
        out.append((float(lat), float(lon), HOME_AMSL_M, 0.0))
    return out


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """The mission config, an (untrained) proposed-scheme policy for it, and the users' briefing."""
    d = tmp_path_factory.mktemp("real")
    config = d / "mission.yaml"
    config.write_text(yaml.safe_dump(CFG.model_dump(mode="json")))
    users = np.random.default_rng(0).uniform(50.0, 550.0, (CFG.users.num_users, 2))
    briefing = d / "briefing.json"
    briefing.write_text(json.dumps({"users": users.tolist()}))
    return {"config": config, "policy": write_policy(d / "proposed.pt", "proposed", CFG), "briefing": briefing}


@pytest.fixture(scope="module")
def ardupilot():
    _available("ardupilot")
    params = [{"BATT_CAPACITY": 10000}] * (AGENTS + 1)  # a 3300 mAh default pack empties in 20 min of hover
    with sitl.ArduPilotFleet(AGENTS + 1, speedup=10, homes=_homes(), params=params) as fleet:
        yield fleet


@pytest.fixture(scope="module")
def px4():
    _available("px4")
    with sitl.Px4Fleet(AGENTS + 1, speedup=4, homes=_homes(), observer=True) as fleet:
        yield fleet


# ---------------------------------------------------------------- the independent view


class Observer:
    """Samples every vehicle's position and arming on its own second link, in a thread."""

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


@pytest.fixture
def observer_of():
    made = []

    def make(fleet) -> Observer:
        made.append(Observer(fleet))
        return made[-1]

    yield make
    for o in made:
        o.close()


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
        pad = PADS[i]
        assert math.hypot(x[-1] - pad[0], y[-1] - pad[1]) < 4.0, f"uav_{i} ended at ({x[-1]:.1f}, {y[-1]:.1f})"
        assert alt[-1] < 1.5 and not armed[-1], f"uav_{i} not landed and disarmed (alt {alt[-1]:.1f})"
        report[f"uav_{i}"] = {"max_alt_m": round(float(alt.max()), 1), "samples": len(s)}
    return report


def run_cli(*args: str, timeout: float = RUN_TIMEOUT_S) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "acr_flight.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


def deploy_args(fleet, files, out: Path, stack: str, watch: bool) -> list[str]:
    urls = fleet.urls
    return [
        "deploy",
        "--config",
        str(files["config"]),
        "--endpoints",
        ",".join(urls[:AGENTS]),
        *(["--watch", urls[AGENTS]] if watch else []),
        "--autopilot",
        stack,
        "--policy",
        str(files["policy"]),
        "--briefing",
        str(files["briefing"]),
        "--out",
        str(out),
        "--connect-timeout",
        "60",
    ]


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def _record(name: str, wall_s: float, summary: dict, extra: dict) -> None:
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


# ---------------------------------------------------------------- ArduPilot


def test_ardupilot_preflight_refuses_before_the_ekf_has_a_position(ardupilot, files, tmp_path, capsys):
    """Straight after boot: ArduPilot gets a fix at ~10 s and an EKF position at ~40 s of its time;
    asked to be ready within 15 s the bridge refuses, names the vehicle and arms nothing."""
    argv = deploy_args(ardupilot, files, tmp_path / "out", "ardupilot", watch=False)
    rc = cli.main([*argv, "--ready-timeout", "15"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "uav_0: " in err and ("no 3D GPS fix" in err or "EKF has no absolute position" in err), err


@pytest.mark.parametrize("watch", [True, False], ids=["watch", "no-watch"])
def test_ardupilot_deploy_flies_four_vehicles(ardupilot, files, tmp_path, observer_of, watch):
    obs = observer_of(ardupilot)
    t0 = time.monotonic()
    proc = run_cli(*deploy_args(ardupilot, files, tmp_path / "out", "ardupilot", watch))
    wall = time.monotonic() - t0
    summary = _summary(tmp_path / "out")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert summary["steps"] == CFG.episode.num_steps and summary["unaccounted"] == []
    report = check_flight(obs, t0, tmp_path / "out", list(range(AGENTS)))
    assert all(len(s) == AGENTS for s in summary["energy_measured_wh"])
    assert all(e is not None and e > 0 for s in summary["energy_measured_wh"] for e in s)  # ArduPilot measures
    if watch:
        assert not [e for e in summary["events"] if e["kind"] == "non_agents"]
    assert {f"uav_{i}.tlog" for i in range(AGENTS)} <= {p.name for p in (tmp_path / "out").iterdir()}
    _record(f"ardupilot deploy {'--watch' if watch else 'no watch'}", wall, summary, report)


# ---------------------------------------------------------------- PX4


def test_px4_preflight_refuses_vehicles_outside_the_area(px4, files, tmp_path, capsys):
    shifted = load_config(CFG, map__origin__lat_deg=CFG.map.origin.lat_deg + 0.02)  # 2.2 km south of the pads
    config = tmp_path / "elsewhere.yaml"
    config.write_text(yaml.safe_dump(shifted.model_dump(mode="json")))
    argv = deploy_args(px4, files, tmp_path / "out", "px4", watch=False)
    argv[argv.index("--config") + 1] = str(config)
    rc = cli.main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "outside the 600 x 600 m mission area" in err, err


@pytest.mark.parametrize("watch", [True], ids=["watch"])
def test_px4_deploy_flies_four_vehicles(px4, files, tmp_path, observer_of, watch):
    obs = observer_of(px4)
    t0 = time.monotonic()
    proc = run_cli(*deploy_args(px4, files, tmp_path / "out", "px4", watch))
    wall = time.monotonic() - t0
    summary = _summary(tmp_path / "out")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert summary["steps"] == CFG.episode.num_steps and summary["unaccounted"] == []
    report = check_flight(obs, t0, tmp_path / "out", list(range(AGENTS)))
    # PX4 SIH's battery is a timer: its percentage is read as reported, its energy is not provided
    assert all(e is None for s in summary["energy_measured_wh"] for e in s)
    assert set(summary["battery"]["source"].values()) == {"battery_remaining"}
    _record("px4 deploy --watch", wall, summary, report)


def test_px4_mission_run_with_endpoints(px4, files, tmp_path, observer_of):
    obs = observer_of(px4)
    t0 = time.monotonic()
    proc = run_cli(
        "mission",
        "run",
        str(files["config"]),
        "--scheme",
        "proposed",
        "--policy",
        str(files["policy"]),
        "--out",
        str(tmp_path / "out"),
        "--endpoints",
        ",".join(u.replace("udpin:", "udpin://") for u in px4.urls[:AGENTS]),  # MAVSDK's spelling
        "--autopilot",
        "px4",
        "--briefing",
        str(files["briefing"]),
    )
    wall = time.monotonic() - t0
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = _summary(tmp_path / "out")
    assert summary["steps"] == CFG.episode.num_steps
    report = check_flight(obs, t0, tmp_path / "out", list(range(AGENTS)))
    _record("px4 mission run --endpoints", wall, summary, report)


def test_px4_deploy_without_watch_and_a_vehicle_killed_mid_mission(px4, files, tmp_path, observer_of):
    """uav_1's autopilot dies in the air: the others fly on and land; uav_1 is never assumed
    landed, the summary says it is unaccounted for and the exit code is 3."""
    obs = observer_of(px4)
    out = tmp_path / "out"
    t0 = time.monotonic()
    proc = subprocess.Popen(
        [sys.executable, "-m", "acr_flight.cli", *deploy_args(px4, files, out, "px4", watch=False)],
        cwd=ROOT,
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    lines: list[str] = []
    airborne = threading.Event()

    def read():
        for line in proc.stderr:
            lines.append(line)
            if "airborne" in line:
                airborne.set()

    threading.Thread(target=read, daemon=True).start()
    try:
        assert airborne.wait(RUN_TIMEOUT_S / 2), "".join(lines[-30:])
        time.sleep(CFG.episode.step_s / 4)  # into the first decision step, in the air
        sitl._signal(px4.vehicles[1], signal.SIGKILL)
        assert proc.wait(RUN_TIMEOUT_S) == 3, "".join(lines[-30:])
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    wall = time.monotonic() - t0
    summary = _summary(out)
    assert summary["unaccounted"] == ["uav_1"], summary["unaccounted"]
    assert [e for e in summary["events"] if e["kind"] == "lost" and e["uav"] == "uav_1"]
    assert [e for e in summary["events"] if e["kind"] == "non_agents"]  # not watched, not briefed: masked
    report = check_flight(obs, t0, out, [0, 2, 3])
    _record("px4 deploy no watch, uav_1 killed", wall, summary, report)
