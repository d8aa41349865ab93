"""Injected faults against the simulator, both flavours, through ``acr deploy``: the mission goes
on, every setpoint sent stays in the fence, no battery empties in the air, and the fault shows
up in summary.json's events."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from conftest import assert_no_battery_emptied_in_air

from helpers import assert_fenced, write_policy

SEED = 0
LEADER = int(np.random.default_rng(SEED).integers(4))  # the mission's first draw picks the leader
#: Agents reach survey altitude at about 22 s sim time; decision steps start there, 60 s apart.
MID_MISSION_S = 100.0

SCENARIOS = {
    "non_agent_malfunctions": ({"fleet__non_agent_failure_prob": 0.5}, "non_agent_"),
    "agent_link_cut": (
        {"sim__link_cuts": [{"vehicle": (LEADER + 1) % 4, "at_s": MID_MISSION_S}]},
        f"uav_{(LEADER + 1) % 4} lost (no heartbeat)",
    ),
    "leader_killed": ({}, "takes over as leader"),
    "battery_fault": (
        {"sim__battery_faults": [{"vehicle": 2, "at_s": MID_MISSION_S, "drop_wh": 95.0}]},
        "uav_2 battery at reserve: RTL, masked",
    ),
    "gps_noise": ({"sim__gps_noise_sigma_m": 3.0}, "all agents landed"),
    "packet_loss_all_links": ({"sim__packet_loss_pct": 10.0}, "all agents landed"),
}


def _kill_at(world, index: int, at_s: float) -> threading.Thread:
    """The leader's UAV dies (motors stop) at a sim time, as a crash would."""

    def watch():
        while world.now_s < at_s and world._thread is not None:
            threading.Event().wait(0.005)
        world.call(world.vehicles[index].fail, "killed")

    t = threading.Thread(target=watch, daemon=True)
    t.start()
    return t


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_fault_mission_goes_on_inside_the_fence(sim_fleet, tmp_path, autopilot, scenario):
    overrides, expected = SCENARIOS[scenario]
    fleet = sim_fleet(autopilot, seed=3, **{"fleet__non_agent_failure_prob": 0.0, **overrides})
    if scenario == "leader_killed":
        _kill_at(fleet.world, LEADER, MID_MISSION_S)
    policy = write_policy(tmp_path / "proposed.pt", "proposed", fleet.cfg)
    rc, summary, setpoints = fleet.deploy(
        tmp_path / "out", policy, "--seed", str(SEED), *(["--control", "mavlink"] if autopilot == "px4" else [])
    )
    assert rc == 0, summary.get("error")
    assert summary["steps"] == 4
    assert any(expected in e for e in summary["events"]), summary["events"]
    assert_fenced(setpoints, fleet.cfg, summary)
    assert_no_battery_emptied_in_air(fleet)
    if scenario == "leader_killed":
        assert summary["leader"][0] == LEADER and summary["leader"][-1] != LEADER
        assert any(f"uav_{LEADER} vehicle failure" in e for e in summary["events"])


def test_px4_mavsdk_offboard_stream_with_battery_fault_and_gps_noise(sim_fleet, tmp_path):
    """The MAVSDK backend against a sim at --speedup 10 (a setpoint stream needs running time):
    the stream at 50 Hz wall is 5 Hz of sim time, above PX4's 2 Hz, so OFFBOARD is never lost."""
    fleet = sim_fleet(
        "px4",
        seed=3,
        lockstep=False,
        speedup=10.0,
        fleet__non_agent_failure_prob=0.0,
        sim__gps_noise_sigma_m=2.0,
        sim__battery_faults=[{"vehicle": 1, "at_s": MID_MISSION_S, "drop_wh": 95.0}],
    )
    policy = write_policy(tmp_path / "proposed.pt", "proposed", fleet.cfg)
    rc, summary, setpoints = fleet.deploy(
        tmp_path / "out", policy, "--mavsdk-endpoints", ",".join(fleet.mavsdk), "--setpoint-hz", "50"
    )
    assert rc == 0, summary.get("error")
    assert summary["steps"] == 4 and summary["control"] == "mavsdk"
    assert {s["via"] for s in setpoints} == {"mavsdk offboard"}
    assert_fenced(setpoints, fleet.cfg, summary)
    assert all(n > 100 for n in summary["offboard_streamed"])
    assert any("uav_1 battery at reserve: RTL, masked" in e for e in summary["events"])
    assert not any("vehicle failsafe" in e for e in summary["events"]), summary["events"]
    assert all("offboard setpoints lost" not in ev for ev in fleet.vehicle_events())
    assert_no_battery_emptied_in_air(fleet)
