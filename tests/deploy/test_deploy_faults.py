"""Injected faults against the simulator, both flavours, through ``acr deploy``: the mission goes
on, every setpoint sent stays in the fence, no battery empties in the air, and the fault shows
up in summary.json's events."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from helpers import assert_fenced, assert_no_battery_emptied_in_air, kinds, write_policy

#: Every test here flies vehicles for tens of seconds: the full suite's, not `-m 'not slow'`'s.
pytestmark = pytest.mark.slow

SEED = 0
LEADER = int(np.random.default_rng(SEED).integers(4))  # the mission's first draw picks the leader
#: Agents reach survey altitude at about 22 s sim time; decision steps start there, 60 s apart.
MID_MISSION_S = 100.0

CUT = (LEADER + 1) % 4
#: scenario -> (config overrides, the event (kind, uav) it must produce)
SCENARIOS = {
    "non_agent_malfunctions": ({"fleet__non_agent_failure_prob": 0.5}, ("non_agent_failed", None)),
    "agent_link_cut": ({"sim__link_cuts": [{"vehicle": CUT, "at_s": MID_MISSION_S}]}, ("lost", f"uav_{CUT}")),
    "leader_killed": ({}, ("vehicle_failure", f"uav_{LEADER}")),
    "battery_fault": (
        {"sim__battery_faults": [{"vehicle": 2, "at_s": MID_MISSION_S, "drop_wh": 95.0}]},
        ("battery", "uav_2"),
    ),
    # 2 m: 3 m would be refused at preflight (vertical, over half the 5 m separation: test_deploy_lifecycle)
    "gps_noise": ({"sim__gps_noise_sigma_m": 2.0}, ("landed", None)),
    "packet_loss_all_links": ({"sim__packet_loss_pct": 10.0}, ("landed", None)),
}


def _kill_at(world, index: int, at_s: float) -> threading.Thread:
    """The leader's UAV dies (motors stop) at a sim time, as a crash would."""

    def watch():
        while world.now_s < at_s and world.running:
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
    rc, summary, setpoints = fleet.deploy(tmp_path / "out", policy, "--seed", str(SEED))
    # a cut link's vehicle is never seen landed: unaccounted for (exit 3), the rest land
    assert rc == (3 if scenario == "agent_link_cut" else 0), summary.get("error")
    assert summary["steps"] == 4
    assert kinds(summary, *expected), summary["events"]
    assert_fenced(setpoints, fleet.cfg, summary)
    assert_no_battery_emptied_in_air(fleet)
    if scenario == "gps_noise":  # the tolerances flown were sized from the noise the simulator reports
        tols = summary["tolerances"]
        assert sorted(tols) == [f"uav_{i}" for i in range(4)]
        assert {(t["source"], t["horizontal_sigma_m"], t["arrival_m"], t["altitude_m"]) for t in tols.values()} == {
            ("h_acc/v_acc", 2.0, 6.0, 2.5)
        }
    if scenario == "agent_link_cut":
        assert summary["unaccounted"] == [f"uav_{CUT}"]
    if scenario == "leader_killed":
        assert summary["leader"][0] == LEADER and summary["leader"][-1] != LEADER
        assert any("takes over as leader" in e["text"] for e in kinds(summary, "leader"))


def test_px4_free_running_sim_with_battery_fault_and_gps_noise(sim_fleet, tmp_path):
    """PX4 flown by DO_REPOSITION against a sim running free at 10x: steps last their 60 s of the
    vehicles' own time, no offboard stream exists to be lost, and the battery fault sends uav_1 home."""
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
    rc, summary, setpoints = fleet.deploy(tmp_path / "out", policy)
    assert rc == 0, summary.get("error")
    assert summary["steps"] == 4
    assert {s["via"] for s in setpoints} <= {"Px4Reposition: start point", "Px4Reposition: goto", "Px4Reposition: home"}
    assert_fenced(setpoints, fleet.cfg, summary)
    assert kinds(summary, "battery", "uav_1")
    assert not kinds(summary, "failsafe"), summary["events"]
    assert_no_battery_emptied_in_air(fleet)


def _when_all_down(world, agents: int, but: int) -> float | None:
    """The world's time at which the last of the first ``agents`` vehicles but ``but`` disarmed
    (None if one never did); read from the vehicles' own record, so a busy machine cannot make
    it late."""
    times = world.call(lambda: [v.disarmed_at_s for i, v in enumerate(world.vehicles[:agents]) if i != but])
    return None if None in times else max(times)


def test_a_lost_agent_is_called_home_for_the_lost_grace_then_given_up(sim_fleet, tmp_path):
    """``--lost-grace S``: once the agents it hears are down, the bridge keeps sending the cut one
    RTL for S more seconds of their (here the lockstep simulator's) time, then reports it
    unaccounted for: the mission ends S after the last landing, to within the telemetry's delay."""
    grace_s = 45.0
    fleet = sim_fleet("ardupilot", seed=3, **{"fleet__non_agent_failure_prob": 0.0, **SCENARIOS["agent_link_cut"][0]})
    policy = write_policy(tmp_path / "proposed.pt", "proposed", fleet.cfg)
    rc, summary, _ = fleet.deploy(tmp_path / "out", policy, "--seed", str(SEED), "--lost-grace", str(grace_s))
    assert rc == 3 and summary["unaccounted"] == [f"uav_{CUT}"], summary.get("error")
    down_s = _when_all_down(fleet.world, fleet.cfg.fleet.num_agents, but=CUT)
    assert down_s is not None, "the simulator never saw the other agents disarmed"
    assert grace_s <= fleet.world.now_s - down_s <= grace_s + 10.0, (down_s, fleet.world.now_s)
