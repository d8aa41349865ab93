"""The pilot in command wins, against the simulator through ``acr deploy``: mid-mission a second
ground station on a vehicle's own link sends the leader home (RTL) and, on ArduPilot, switches
another agent to LOITER. Its own view (``helpers.Pilot``) shows each vehicle kept in the pilot's
mode until it disarmed (or to the end, for the one left hovering); the bridge's .tlog shows no
flight command to them after the handover; the others fly the mission and land; exit 0."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from helpers import Pilot, assert_kept_in, bridge_flight_commands_after, kinds, write_policy

pytestmark = pytest.mark.slow

SEED = 0
LEADER = int(np.random.default_rng(SEED).integers(4))  # the mission's first draw picks the leader
#: Decision steps start at about 22 s of sim time, 60 s apart: this is inside step 2.
MID_MISSION_S = 100.0
#: stack -> {agent: the mode its pilot takes it into}
TAKEN = {
    "px4": {LEADER: "RTL"},
    "ardupilot": {LEADER: "RTL", (LEADER + 2) % 4: "LOITER"},
}


def _take_at(world, pilots: dict[int, Pilot], modes: dict[int, str], at_s: float, taken: dict) -> threading.Thread:
    def run():
        while world.running and world.now_s < at_s:
            threading.Event().wait(0.01)
        for i, mode in modes.items():
            taken[i] = pilots[i].take(mode)

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_a_second_ground_station_takes_vehicles_and_the_bridge_never_takes_them_back(sim_fleet, tmp_path, autopilot):
    # running free, as a real vehicle does: in lockstep a whole decision step is one advance, with one
    # burst of telemetry at its end, so a mode held within it would show to nobody
    fleet = sim_fleet(autopilot, seed=3, lockstep=False, speedup=10.0, fleet__non_agent_failure_prob=0.0)
    world, modes = fleet.world, TAKEN[autopilot]
    pilots = {i: Pilot(f"udpout:127.0.0.1:{world.vehicles[i].link.local_port}", i + 1) for i in modes}
    taken: dict[int, float] = {}
    try:
        thread = _take_at(world, pilots, modes, MID_MISSION_S, taken)
        policy = write_policy(tmp_path / "proposed.pt", "proposed", fleet.cfg)
        rc, summary, _ = fleet.deploy(tmp_path / "out", policy, "--seed", str(SEED))
        thread.join(5)
        assert rc == 0, summary.get("error")
        assert set(taken) == set(modes), "the pilot never got the vehicles into its modes"
        assert summary["steps"] == fleet.cfg.episode.num_steps and summary["unaccounted"] == []
        handed = {k["uav"]: k for k in summary["taken_over"]}
        assert set(handed) == {f"uav_{i}" for i in modes}
        for i, mode in modes.items():
            name = f"uav_{i}"
            assert handed[name]["mode"] == mode and kinds(summary, "taken_over", name)
            timeline = assert_kept_in(pilots[i], mode, taken[i])
            sent = bridge_flight_commands_after(tmp_path / "out" / f"{name}.tlog", handed[name]["wall_time_s"])
            assert sent == [], f"{name}: the bridge flew it after the handover: {sent}"
            # out of the policy's alive mask from the step it was taken on
            step = kinds(summary, "taken_over", name)[0]["step"]
            assert not any(alive[i] for alive in summary["agent_alive"][step:]), summary["agent_alive"]
            if mode == "RTL":
                assert timeline[-1][1] is False, f"{name} not seen disarmed: {timeline}"
            else:  # the pilot still hovers it: the bridge did not land it
                assert world.snapshot(i)["armed"] and world.snapshot(i)["alt_m"] > 5.0, timeline
        # the leader was taken: another agent leads from then on
        assert summary["leader"][0] == LEADER and summary["leader"][-1] != LEADER
        for i in set(range(fleet.cfg.fleet.num_agents)) - set(modes):
            s = world.snapshot(i)
            assert not s["armed"] and s["alt_m"] == 0.0, (i, s)
    finally:
        for p in pilots.values():
            p.close()
