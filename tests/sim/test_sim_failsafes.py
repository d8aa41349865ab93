"""The simulated autopilot's own failsafes and its obedience to any ground station, as the real
stacks have them: a critical battery and a geofence breach send the vehicle into the mode its
parameters name (set over the wire, as an operator sets them), and a second ground station on
the vehicle's link changes its mode while another flies it."""

from __future__ import annotations

import math
import struct

import pytest

from acr_flight.dialect import connect
from acr_flight.geo import map_to_geodetic
from acr_sim.flavour import mav
from helpers import QUICK_WARMUP

NAN = math.nan
GUIDED = 4
#: Each flavour's failsafe parameters, as (name, value, MAV_PARAM_TYPE), for a return home.
FENCE = {
    "px4": [("GF_MAX_HOR_DIST", 40.0, mav.MAV_PARAM_TYPE_REAL32), ("GF_ACTION", 3, mav.MAV_PARAM_TYPE_INT32)],
    "ardupilot": [
        ("FENCE_ENABLE", 1, mav.MAV_PARAM_TYPE_INT8),
        ("FENCE_RADIUS", 40.0, mav.MAV_PARAM_TYPE_REAL32),
        ("FENCE_ACTION", 1, mav.MAV_PARAM_TYPE_INT8),
    ],
}
BATTERY = {  # a critical level just below a full pack: reached after a few seconds in the air
    "px4": [("BAT_CRIT_THR", 0.999, mav.MAV_PARAM_TYPE_REAL32), ("COM_LOW_BAT_ACT", 3, mav.MAV_PARAM_TYPE_INT32)],
    "ardupilot": [("BATT_FS_CRT_ACT", 2, mav.MAV_PARAM_TYPE_INT8)],  # and BATT_CRT_MAH, from the pack
}


def _set(g, name: str, value: float, kind: int) -> None:
    as_float = float(value)
    if kind == mav.MAV_PARAM_TYPE_INT32 and g.world.flavour.name == "px4":  # PX4's integers travel bytewise
        as_float = struct.unpack("<f", struct.pack("<i", int(value)))[0]
    g.conn.mav.param_set_send(1, 1, name.encode(), as_float, kind)
    g.wait_until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name)


def _take_off(w, g, alt: float = 20.0) -> list:
    """Arm and climb to ``alt``; returns what was heard meanwhile."""
    if w.flavour.name == "ardupilot":
        assert g.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED) == 0
        assert g.arm() == mav.MAV_RESULT_ACCEPTED
        assert g.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt) == 0
    else:
        assert g.arm() == mav.MAV_RESULT_ACCEPTED
        assert g.command(mav.MAV_CMD_NAV_TAKEOFF, *[NAN] * 6, w.origin.alt_m + alt) == 0
    return g.step(20)


def _modes(w, msgs) -> list[str]:
    return [w.flavour.by_custom(m.custom_mode).name for m in msgs if m.get_type() == "HEARTBEAT" and m.type != 30]


def _go_east(w, g, metres: float, alt: float = 20.0) -> None:
    hx, hy = w.vehicles[0].home
    lat, lon = map_to_geodetic(w.origin, hx + metres, hy)
    lat_e7, lon_e7 = int(lat * 1e7), int(lon * 1e7)
    if w.flavour.name == "ardupilot":
        g.conn.mav.set_position_target_global_int_send(
            0, 1, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b110111111000, lat_e7, lon_e7, alt, 0, 0, 0, 0, 0, 0, 0, 0
        )
    else:
        g.command_int(
            mav.MAV_CMD_DO_REPOSITION, mav.MAV_FRAME_GLOBAL_INT, [-1, 1, 0, NAN], lat_e7, lon_e7, w.origin.alt_m + alt
        )


def _world(make_world, autopilot):
    w = make_world(autopilot, **{f"sim__{k}": v for k, v in QUICK_WARMUP.items()})
    g = make_world.gcs(w, 0)
    g.hello()
    g.wait_ready()
    return w, g


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_geofence_breach_returns_the_vehicle_home(make_world, autopilot):
    w, g = _world(make_world, autopilot)
    for p in FENCE[autopilot]:
        _set(g, *p)
    _take_off(w, g)
    assert abs(w.snapshot(0)["alt_m"] - 20.0) < 1.0
    _go_east(w, g, 100.0)
    msgs = g.step(40)
    assert "RTL" in _modes(w, msgs), _modes(w, msgs)
    assert any("ence" in t for t in g.texts(msgs)), g.texts(msgs)  # "Fence Breached", "...geofence violation"
    assert w.snapshot(0)["x_m"] - w.vehicles[0].home[0] < 60.0  # turned back near the 40 m fence
    g.step(120)
    s = w.snapshot(0)
    assert not s["armed"] and s["alt_m"] == 0.0 and s["mode"] in ("RTL", "LOITER")


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_critical_battery_sends_the_vehicle_home(make_world, autopilot):
    w, g = _world(make_world, autopilot)
    params = list(BATTERY[autopilot])
    if autopilot == "ardupilot":
        params.append(("BATT_CRT_MAH", w.vehicles[0].params["BATT_CAPACITY"] - 1.0, mav.MAV_PARAM_TYPE_REAL32))
    for p in params:
        _set(g, *p)
    msgs = _take_off(w, g) + g.step(60)
    assert "RTL" in _modes(w, msgs), _modes(w, msgs)
    assert any("battery" in e for e in w.vehicles[0].events) and any("ritical" in t for t in g.texts(msgs))
    s = w.snapshot(0)
    assert not s["armed"] and s["alt_m"] == 0.0


def test_with_the_failsafes_as_shipped_a_mission_length_flight_trips_none(make_world):
    """PX4's shipped critical level (7 %) is below the mission's reserve (20 of 120 Wh): the
    bridge brings a vehicle home on its reserve before the autopilot's own failsafe would."""
    w, g = _world(make_world, "px4")
    _take_off(w, g)
    assert abs(w.snapshot(0)["alt_m"] - 20.0) < 1.0
    _go_east(w, g, 100.0)
    g.step(60)
    assert w.snapshot(0)["mode"] == "LOITER" and not w.vehicles[0].failsafes.fired


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_a_second_ground_station_changes_the_mode_of_a_vehicle_another_flies(make_world, autopilot):
    w, g = _world(make_world, autopilot)
    _take_off(w, g)
    assert abs(w.snapshot(0)["alt_m"] - 20.0) < 1.0
    _go_east(w, g, 100.0)
    g.step(5)
    other = connect(f"udpout:127.0.0.1:{w.vehicles[0].link.local_port}", source_system=200, source_component=190)
    try:
        other.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        other.mav.command_long_send(1, 1, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0, 0)
        g.step(2)
        assert w.snapshot(0)["mode"] == "RTL"
        acks = []
        while (m := other.recv_match(type="COMMAND_ACK", blocking=False)) is not None:
            acks.append(m)
        assert any(a.command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH and a.result == 0 for a in acks)
    finally:
        other.close()
