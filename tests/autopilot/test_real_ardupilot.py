"""The bridge against real ArduCopter SITL: four agents and one watched non-agent, flown by
``acr deploy`` as a user runs it, watched on each vehicle's SERIAL1 by an independent pymavlink
link (``flying.Observer``): the climb, each setpoint reached within a few metres, no position
outside the mission area, the return home, the landing and the disarm. The fleet starts once
for this module (a refusal first, then the flights) and stops before the PX4 module's starts.
Stacks come from ACR_ARDUPILOT_SITL (``sitl.py``)."""

from __future__ import annotations

import time

import pytest
import sitl
from flying import (
    AGENTS,
    CFG,
    RUN_TIMEOUT_S,
    check_flight,
    check_takeover,
    deploy_args,
    fly_with_pilot,
    homes,
    record,
    run_cli,
    summary_of,
)

from acr_flight import cli

pytestmark = [pytest.mark.autopilot, pytest.mark.slow, pytest.mark.timeout(RUN_TIMEOUT_S + 120)]


@pytest.fixture(scope="module")
def ardupilot():
    sitl.require("ardupilot")
    params = [{"BATT_CAPACITY": 10000}] * (AGENTS + 1)  # a 3300 mAh default pack empties in 20 min of hover
    with sitl.ArduPilotFleet(AGENTS + 1, speedup=10, homes=homes(), params=params) as fleet:
        yield fleet


def test_ardupilot_preflight_refuses_before_the_ekf_has_a_position(files, tmp_path, capsys):
    """Straight after boot: ArduPilot gets a fix at ~10 s and an EKF position at ~40 s of its time;
    asked to be ready within 15 s the bridge refuses, names the vehicle and arms nothing. A fleet of
    its own at 1x: at 10x an idle host's vehicles were ready (4 s of wall time) before the bridge
    had loaded its policy, and the test flew instead of refusing."""
    sitl.require("ardupilot")
    with sitl.ArduPilotFleet(AGENTS, speedup=1, homes=homes()[:AGENTS]) as young:
        argv = deploy_args(young, files, tmp_path / "out", "ardupilot", watch=False)
        rc = cli.main([*argv, "--ready-timeout", "15"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "uav_0: " in err and ("no 3D GPS fix" in err or "EKF has no absolute position" in err), err


@pytest.mark.parametrize("watch", [True], ids=["watch"])
def test_ardupilot_deploy_flies_four_vehicles(ardupilot, files, tmp_path, observer_of, watch):
    obs = observer_of(ardupilot)
    t0 = time.monotonic()
    proc = run_cli(*deploy_args(ardupilot, files, tmp_path / "out", "ardupilot", watch))
    wall = time.monotonic() - t0
    summary = summary_of(tmp_path / "out")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert summary["steps"] == CFG.episode.num_steps and summary["unaccounted"] == []
    report = check_flight(obs, t0, tmp_path / "out", list(range(AGENTS)))
    assert all(len(s) == AGENTS for s in summary["energy_measured_wh"])
    assert all(e is not None and e > 0 for s in summary["energy_measured_wh"] for e in s)  # ArduPilot measures
    # tolerances from what each vehicle reports (SITL's GPS: h_acc = v_acc = 0.3 m, docs/autopilots.md 0.7),
    # 3 sigma raised to the 2 m / 1 m floors
    assert {(t["source"], t["horizontal_sigma_m"], t["vertical_sigma_m"]) for t in summary["tolerances"].values()} == {
        ("h_acc/v_acc", 0.3, 0.3)
    }
    assert {(t["arrival_m"], t["altitude_m"]) for t in summary["tolerances"].values()} == {(2.0, 1.0)}
    assert len(summary["tolerances"]) == AGENTS
    if watch:
        assert not [e for e in summary["events"] if e["kind"] == "non_agents"]
    assert {f"uav_{i}.tlog" for i in range(AGENTS)} <= {p.name for p in (tmp_path / "out").iterdir()}
    record(f"ardupilot deploy {'--watch' if watch else 'no watch'}", wall, summary, report)


def test_ardupilot_a_second_ground_station_takes_two_vehicles_and_the_bridge_leaves_them(
    ardupilot, files, tmp_path, observer_of
):
    """Mid-mission (no --watch: the non-agent is masked) a second GCS on SERIAL1 sends uav_1 home
    and switches uav_2 to LOITER, as a pilot's RC switch would: each stays in the pilot's mode (uav_1
    until it lands and disarms; uav_2, its throttle stick low in SITL, for as long as it is armed),
    the bridge sends neither a command again, the others fly and land; exit 0, none unaccounted for."""
    obs = observer_of(ardupilot)
    out = tmp_path / "out"
    t0 = time.monotonic()
    argv = deploy_args(ardupilot, files, out, "ardupilot", watch=False)
    rc, taken, err = fly_with_pilot(ardupilot, obs, argv, {1: "RTL", 2: "LOITER"})
    wall = time.monotonic() - t0
    summary = summary_of(out)
    try:
        assert rc == 0, err[-3000:]
        assert summary["steps"] == CFG.episode.num_steps and summary["unaccounted"] == []
        assert {k["uav"] for k in summary["taken_over"]} == {"uav_1", "uav_2"}
        report = check_takeover(obs, summary, out, {1: taken[1]}, landing=True)
        report |= check_takeover(obs, summary, out, {2: taken[2]}, landing=False)
        report |= check_flight(obs, t0, out, [0, 3])
        record("ardupilot deploy, a second GCS takes uav_1 (RTL) and uav_2 (LOITER)", wall, summary, report)
    finally:
        if obs.pilots[2].beats and obs.pilots[2].beats[-1][2]:
            obs.pilots[2].take("LAND")  # the pilot lands it
