"""The bridge against real PX4 SITL (SIH): four agents and one watched non-agent, flown by
``acr deploy`` and ``acr mission run``, watched on a second MAVLink instance of each vehicle by
an independent pymavlink link (``flying.Observer``). The fleet starts once for this module: a
refusal before anything flies, then the flights, the destructive one (a vehicle killed
mid-mission) last. Stacks come from ACR_PX4_SITL (``sitl.py``)."""

from __future__ import annotations

import signal
import time

import pytest
import sitl
import yaml
from flying import (
    AGENTS,
    CFG,
    RUN_TIMEOUT_S,
    DeployRun,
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
from acr_flight.config import load_config

pytestmark = [pytest.mark.autopilot, pytest.mark.slow, pytest.mark.timeout(RUN_TIMEOUT_S + 120)]


@pytest.fixture(scope="module")
def px4():
    sitl.require("px4")
    # five SIH instances at 2x take about 0.8 of this 2-core machine's cores, leaving the bridge
    # and the observer room (at 4x they took 1.6 and starved the deploy process)
    with sitl.started(lambda: sitl.Px4Fleet(AGENTS + 1, speedup=2, homes=homes(), observer=True)) as fleet:
        yield fleet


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
    summary = summary_of(tmp_path / "out")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert summary["steps"] == CFG.episode.num_steps and summary["unaccounted"] == []
    report = check_flight(obs, t0, tmp_path / "out", list(range(AGENTS)))
    # PX4 SIH's battery is a timer: its percentage is read as reported, its energy is not provided
    assert all(e is None for s in summary["energy_measured_wh"] for e in s)
    assert set(summary["battery"]["source"].values()) == {"battery_remaining"}
    # tolerances from what each vehicle reports (SIH's GPS: h_acc 0.9 m, v_acc 1.78 m, docs/autopilots.md 0.7),
    # not from the config's simulator noise (0 m here)
    assert sorted(summary["tolerances"]) == [f"uav_{i}" for i in range(AGENTS)]
    for t in summary["tolerances"].values():
        assert t["source"] == "h_acc/v_acc", t
        assert (t["horizontal_sigma_m"], t["vertical_sigma_m"]) == (0.9, 1.78), t
        assert (t["arrival_m"], t["altitude_m"]) == (2.7, 2.5), t  # 3 sigma; altitude capped at half of 5 m
    record("px4 deploy --watch", wall, summary, report)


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
    summary = summary_of(tmp_path / "out")
    assert summary["steps"] == CFG.episode.num_steps
    report = check_flight(obs, t0, tmp_path / "out", list(range(AGENTS)))
    record("px4 mission run --endpoints", wall, summary, report)


def test_px4_a_second_ground_station_sends_one_vehicle_home_and_the_bridge_leaves_it(px4, files, tmp_path, observer_of):
    """Mid-mission another GCS sends uav_1 home (MAV_CMD_NAV_RETURN_TO_LAUNCH): PX4 enters RTL, the
    bridge hands it over, never sends it a command again (no Hold, no reposition, no land), and
    the others fly the mission and land; exit 0, uav_1 taken over and not unaccounted for."""
    obs = observer_of(px4)
    out = tmp_path / "out"
    t0 = time.monotonic()
    rc, taken, err = fly_with_pilot(px4, obs, deploy_args(px4, files, out, "px4", watch=True), {1: "RTL"})
    wall = time.monotonic() - t0
    summary = summary_of(out)
    assert rc == 0, err[-3000:]
    assert "uav_1: the pilot in command has it" in err and "the pilot in command has uav_1 (mode RTL)" in err, err
    assert summary["steps"] == CFG.episode.num_steps and summary["unaccounted"] == []
    report = check_takeover(obs, summary, out, taken, landing=True)
    report |= check_flight(obs, t0, out, [0, 2, 3])
    record("px4 deploy, a second GCS sends uav_1 home", wall, summary, report)


def test_px4_deploy_without_watch_and_a_vehicle_killed_mid_mission(px4, files, tmp_path, observer_of):
    """uav_1's autopilot dies in the air: the others fly on and land; uav_1 is never assumed
    landed, the summary says it is unaccounted for and the exit code is 3."""
    obs = observer_of(px4)
    out = tmp_path / "out"
    t0 = time.monotonic()
    # once the others are down, uav_1 is called home 30 s more of their time (300 s by default)
    run = DeployRun([*deploy_args(px4, files, out, "px4", watch=False), "--lost-grace", "30"])
    try:
        run.wait_airborne()
        sitl._signal(px4.vehicles[1], signal.SIGKILL)
        assert run.wait() == 3, run.tail()
    finally:
        run.stop()
    wall = time.monotonic() - t0
    summary = summary_of(out)
    assert summary["unaccounted"] == ["uav_1"], summary["unaccounted"]
    assert [e for e in summary["events"] if e["kind"] == "lost" and e["uav"] == "uav_1"]
    assert [e for e in summary["events"] if e["kind"] == "non_agents"]  # not watched, not briefed: masked
    report = check_flight(obs, t0, out, [0, 2, 3])
    record("px4 deploy no watch, uav_1 killed", wall, summary, report)
