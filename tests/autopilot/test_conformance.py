"""The conformance test (issue 13): one scripted pymavlink scenario (``conformance.fly``) flown
against ``acr sim`` in both flavours and against the real ArduCopter and PX4 SITL stacks.

Each record must match what the real stacks answered (``conformance.EXPECTED``: message sets
before and after requests, the ACK result of each command the bridge uses, mode transitions,
refusals before ready); where both a sim and its real stack ran, the sim must never accept what
the real stack refused. The real stacks run at 5x (ArduPilot) and 4x (PX4), the sim at 10x.
"""

from __future__ import annotations

import logging
import time

import conformance
import pytest
import sitl

from acr_flight.config import load_config
from acr_flight.launch import free_base_port
from acr_sim import Simulator
from acr_sim.flavour import PX4 as PX4_FLAVOUR

#: Every test here flies vehicles for tens of seconds: the full suite's, not `-m 'not slow'`'s.
pytestmark = pytest.mark.slow

log = logging.getLogger(__name__)

HOME_AMSL_M = sitl.DEFAULT_HOME[2]
SIM_SPEEDUP = 10.0
#: ArduPilot at 5x leaves the scenario ~20 s of its 40-s warm-up for the refusals on a loaded host.
REAL_SPEEDUP = {"ardupilot": 5.0, "px4": 4.0}
_records: dict[tuple[str, str], dict] = {}


def _sim_record(stack: str) -> dict:
    if ("sim", stack) not in _records:
        cfg = load_config(fleet__num_agents=1, fleet__num_non_agents=0, map__origin__alt_m=HOME_AMSL_M)
        base = free_base_port(1)
        t0 = time.monotonic()
        with Simulator(cfg, autopilot=stack, base_port=base, speedup=SIM_SPEEDUP) as world:
            client = sitl.Client(f"udpin:127.0.0.1:{base}", 1, describe=lambda: f"acr sim ({stack})")
            try:
                record = conformance.fly(client, stack, HOME_AMSL_M)
            finally:
                client.close()
            record["boot_offset_s"] = world.vehicles[0].boot_offset_s  # its clock's lead on the world's
        record["total_wall_s"] = time.monotonic() - t0
        _records["sim", stack] = record
    return _records["sim", stack]


def _real_record(stack: str) -> dict:
    if ("real", stack) not in _records:
        t0 = time.monotonic()
        fleet_cls = sitl.ArduPilotFleet if stack == "ardupilot" else sitl.Px4Fleet
        extra = {} if stack == "ardupilot" else {"thin_streams": False}  # the real unasked set
        fleet = fleet_cls(1, speedup=REAL_SPEEDUP[stack], **extra)
        try:
            v = fleet.allocate().vehicles[0]
            client = sitl.Client(v.url, v.sysid, exited=v.exited, describe=lambda: f"{stack} instance {v.instance}")
            try:
                fleet.spawn()  # heard from its first message on
                record = conformance.fly(client, stack, v.home[2])
            finally:
                client.close()
            record["cpu_s"] = v.cpu_seconds()
        finally:
            fleet.stop()
        record["total_wall_s"] = time.monotonic() - t0
        _records["real", stack] = record
    return _records["real", stack]


def _report(what: str, record: dict) -> None:
    log.info("%s: scenario %.1f s wall (%.1f s with start and stop)", what, record["wall_s"], record["total_wall_s"])


@pytest.mark.parametrize("stack", ["ardupilot", "px4"])
def test_sim_answers_as_the_real_stack(stack):
    record = _sim_record(stack)
    _report(f"acr sim {stack}", record)
    assert conformance.mismatches(record, stack) == []
    if stack == "px4":  # the sim is ready at 5 s of vehicle time: an arm before is refused, after accepted
        ready_s = record["boot_offset_s"] + PX4_FLAVOUR.warmup.ready_s  # on the vehicle's clock
        if record["arm_at_boot_acked_vehicle_s"] < ready_s:  # answered before it was ready
            assert record["arm_at_boot"] == conformance.TEMPORARILY_REJECTED, record
            assert any("Arming denied" in t for t in record["arm_at_boot_texts"])
        elif record["arm_at_boot_sent_vehicle_s"] >= ready_s:  # a loaded host sent it late
            assert record["arm_at_boot"] == conformance.ACCEPTED, record


@pytest.mark.autopilot
@pytest.mark.parametrize("stack", ["ardupilot", "px4"])
def test_real_stack_answers_as_recorded(stack, require_stack):
    require_stack(stack)
    record = _real_record(stack)
    _report(f"real {stack}", record)
    assert conformance.mismatches(record, stack) == []


@pytest.mark.autopilot
@pytest.mark.parametrize("stack", ["ardupilot", "px4"])
def test_sim_never_more_permissive_than_the_real_stack(stack, require_stack):
    require_stack(stack)
    assert conformance.more_permissive(_sim_record(stack), _real_record(stack)) == []
