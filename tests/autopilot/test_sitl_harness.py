"""The harness that starts the real stacks for the flight tests: ``sitl.started`` stops a fleet
whose vehicles do not report their sensors in time and starts a fresh one, then gives up, with
no process left behind. Flown on real ArduCopter SITL, asked for a 3D fix within 1 s of wall
time at 1x: it gets one at ~10 s of its own time, so both attempts fail."""

from __future__ import annotations

import pytest
import sitl

pytestmark = [pytest.mark.autopilot, pytest.mark.timeout(180)]


def test_a_fleet_without_sensors_in_time_is_restarted_then_refused():
    sitl.require("ardupilot")
    made: list[sitl.SitlFleet] = []

    def make() -> sitl.SitlFleet:
        made.append(sitl.ArduPilotFleet(1, speedup=1))
        return made[-1]

    with pytest.raises(sitl.SitlError, match="3D GPS fix"):
        with sitl.started(make, attempts=2, sensors_timeout_s=1.0):
            pytest.fail("a fleet without a fix was handed to a test")
    assert len(made) == 2, "the fleet was not started afresh"
    assert all(v.pid is not None for fleet in made for v in fleet.vehicles), "a vehicle never started"
    assert not any(alive for fleet in made for alive in fleet.alive()), "a vehicle was left running"
