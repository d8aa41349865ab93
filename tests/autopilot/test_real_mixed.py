"""A mixed fleet under one ``acr deploy`` with no ``--autopilot``: two real ArduCopter SITL and two
real PX4 SITL (SIH) agents, each flown as the autopilot its HEARTBEAT names (GUIDED setpoints on
ArduPilot, DO_REPOSITION in LOITER on PX4), watched by the independent observer link of each
(``flying.Observer``): all four climb, reach their setpoints, come home, land and disarm."""

from __future__ import annotations

import pytest
import sitl
from flying import AGENTS, RUN_TIMEOUT_S, Fleets, deploy_observed, homes, record

pytestmark = [pytest.mark.autopilot, pytest.mark.slow, pytest.mark.timeout(RUN_TIMEOUT_S + 180)]

ARDUPILOTS = 2  # uav_0 and uav_1; the rest are PX4


def test_a_mixed_fleet_flies_one_mission_each_vehicle_as_its_heartbeat_says(files, tmp_path):
    sitl.require("ardupilot")
    sitl.require("px4")
    pads = homes()[:AGENTS]
    params = [{"BATT_CAPACITY": 10000}] * ARDUPILOTS  # a 3300 mAh default pack empties in 20 min of hover
    out = tmp_path / "out"
    # ArduCopter at 5x and PX4 at 2x: four stacks and the bridge on a loaded 2-core host
    with (
        sitl.ArduPilotFleet(ARDUPILOTS, speedup=5, homes=pads[:ARDUPILOTS], params=params) as ardupilot,
        sitl.started(
            lambda: sitl.Px4Fleet(AGENTS - ARDUPILOTS, speedup=2, homes=pads[ARDUPILOTS:], observer=True)
        ) as px4,
    ):
        proc, summary, report, wall = deploy_observed(Fleets(ardupilot, px4), files, out)
        stacks = ["ardupilot"] * ARDUPILOTS + ["px4"] * (AGENTS - ARDUPILOTS)
        assert summary["autopilots"] == {f"uav_{i}": s for i, s in enumerate(stacks)}, summary["autopilots"]
        assert summary["autopilot"] is None  # none was given
        assert "(proposed, ardupilot, px4)" in proc.stderr, proc.stderr[-2000:]
    # each pack read as its own stack reports it: ArduPilot measures energy, PX4 SIH's is a timer
    for step in summary["energy_measured_wh"]:
        assert all(e is not None and e > 0 for e in step[:ARDUPILOTS]), step
        assert all(e is None for e in step[ARDUPILOTS:]), step
    record("mixed deploy, 2 ArduCopter + 2 PX4, no --autopilot", wall, summary, report)
