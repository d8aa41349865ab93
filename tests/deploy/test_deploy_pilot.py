"""The pilot in command wins, against the simulator through ``acr deploy``: mid-mission a second
ground station on a vehicle's own link sends the leader home (RTL) and, on ArduPilot, switches
another agent to LOITER. Its own view (``helpers.Pilot``) shows each vehicle kept in the pilot's
mode until it disarmed (or to the end, for the one left hovering); the bridge's .tlog shows no
flight command to them after the handover; the others fly the mission and land; exit 0."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import yaml

from acr_flight.config import load_config
from acr_flight.launch import free_base_port
from acr_sim.simulator import LOCAL_PORT_OFFSET
from helpers import ROOT, Pilot, assert_kept_in, bridge_flight_commands_after, kinds, write_policy

pytestmark = pytest.mark.slow

SEED = 0
LEADER = int(np.random.default_rng(SEED).integers(4))  # the mission's first draw picks the leader
#: Sim seconds after the fleet is up (decision steps are 60 s): inside step 2.
IN_THE_MISSION_S = 80.0
#: stack -> {agent: the mode its pilot takes it into}
TAKEN = {
    "px4": {LEADER: "RTL"},
    "ardupilot": {LEADER: "RTL", (LEADER + 2) % 4: "LOITER"},
}


def _take_at(world, pilots: dict[int, Pilot], modes: dict[int, str], taken: dict) -> threading.Thread:
    """Once every agent is up at its survey altitude, a step and a bit later (mid-mission), each
    pilot takes its vehicle."""

    def run():
        m = world.num_agents
        while world.running and not all(world.snapshot(i)["alt_m"] > 15.0 for i in range(m)):
            threading.Event().wait(0.01)
        up_s = world.now_s
        while world.running and world.now_s < up_s + IN_THE_MISSION_S:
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
    pilots = {i: Pilot.connect(f"udpout:127.0.0.1:{world.vehicles[i].link.local_port}", i + 1) for i in modes}
    taken: dict[int, float] = {}
    try:
        thread = _take_at(world, pilots, modes, taken)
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
            assert step >= 1, f"{name} taken before the mission began"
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


def test_onboard_agents_hand_a_vehicle_to_the_pilot_and_fly_on(tmp_path):
    """The same rule for one ``acr agent`` process per UAV (``acr mission run --distributed``, the
    simulator running free at 10x): the leader's vehicle sent home by a second ground station is
    left to the pilot by its own agent, the others count it out and elect another leader."""
    cfg = load_config(episode__num_steps=4, fleet__non_agent_failure_prob=0.0)
    config = tmp_path / "mission.yaml"
    config.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
    base = free_base_port(cfg.fleet.num_agents + cfg.fleet.num_non_agents)
    out = tmp_path / "run"
    argv = ["mission", "run", str(config), "--scheme", "proposed", "--out", str(out), "--distributed"]
    argv += ["--speedup", "10", "--base-port", str(base), "--seed", str(SEED)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "acr_flight.cli", *argv], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    pilot = Pilot.connect(f"udpout:127.0.0.1:{base + LOCAL_PORT_OFFSET + LEADER}", LEADER + 1)
    try:
        deadline = time.monotonic() + 120
        while not any(armed for _, _, armed in pilot.beats):
            assert time.monotonic() < deadline and proc.poll() is None, "the leader never armed"
            time.sleep(0.2)
        time.sleep(8.0)  # about 80 s of sim time later: in the air, into the first steps
        taken = pilot.take("RTL")
        _, err = proc.communicate(timeout=240)
        assert proc.returncode == 0, err.decode()[-3000:]
        summary = json.loads((out / "summary.json").read_text())
        assert [k["uav"] for k in summary["taken_over"]] == [f"uav_{LEADER}"], summary["taken_over"]
        assert summary["taken_over"][0]["mode"] == "RTL" and summary["steps"] == 4
        timeline = assert_kept_in(pilot, "RTL", taken)
        assert timeline[-1][1] is False, timeline
        handed = summary["taken_over"][0]["wall_time_s"]
        assert bridge_flight_commands_after(out / f"uav_{LEADER}.tlog", handed) == []
        assert summary["leader"][-1] != LEADER
        assert any(e["kind"] == "taken_over" for e in summary["events"])
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.communicate(timeout=60)
        pilot.close()
