"""MAVSDK-Python 4.x (ctypes binding) flies the PX4 flavour. MAVSDK trusts COMMAND_ACK, so every
step is checked against the vehicle's true state through the Simulator API."""

from __future__ import annotations

import math
import time

import pytest

from acr_flight.geo import map_to_geodetic

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.offboard import Offboard, PositionNedYaw  # noqa: E402
from mavsdk.plugins.telemetry import Telemetry  # noqa: E402

#: Every test here flies vehicles for tens of seconds: the full suite's, not `-m 'not slow'`'s.
pytestmark = pytest.mark.slow

SPEEDUP = 5.0


def wait_for(cond, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture
def flown(make_world):
    w = make_world("px4", lockstep=False, speedup=SPEEDUP)  # the real warm-up: ready 5 s of vehicle time in
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    sdk.add_any_connection(f"udpin://127.0.0.1:{w.base_port}")
    system = sdk.first_autopilot(10.0)
    assert system is not None, "MAVSDK found no autopilot"
    action, telemetry = Action(system), Telemetry(system)
    yield w, system, action, telemetry
    sdk.destroy()


def _take_off(w, action, telemetry, alt_m=10.0):
    action.set_takeoff_altitude(alt_m)
    wait_for(lambda: w.vehicles[0].params["MIS_TAKEOFF_ALT"] == alt_m, 5, "MIS_TAKEOFF_ALT set")
    wait_for(lambda: telemetry.health().is_armable, 10, "armable (PX4's pre-arm checks pass)")
    action.arm()
    assert w.snapshot(0)["armed"]
    action.takeoff()
    wait_for(lambda: abs(w.snapshot(0)["alt_m"] - alt_m) < 0.5 and w.snapshot(0)["mode"] == "LOITER", 20, "takeoff")
    wait_for(
        lambda: telemetry.in_air() and abs(telemetry.position().relative_altitude_m - alt_m) < 1.0,
        5,
        "MAVSDK sees the vehicle in the air",
    )


def test_mavsdk_connect_position_battery_arm_takeoff_goto_offboard_rtl(flown):
    w, system, action, telemetry = flown
    wait_for(
        lambda: telemetry.battery().remaining_percent > 0.99 or telemetry.battery().remaining_percent > 99,
        10,
        "battery",
    )
    hx, hy = w.vehicles[0].home
    lat0, lon0 = map_to_geodetic(w.origin, hx, hy)
    wait_for(lambda: abs(telemetry.position().latitude_deg - lat0) < 1e-6, 10, "position")
    assert abs(telemetry.position().longitude_deg - lon0) < 1e-6
    _take_off(w, action, telemetry)
    assert telemetry.armed()

    lat, lon = map_to_geodetic(w.origin, hx + 40.0, hy + 30.0)
    action.goto_location(lat, lon, w.origin.alt_m + 15.0, 0.0)  # AMSL, as MAVSDK and PX4 mean it
    wait_for(
        lambda: (
            math.hypot(w.snapshot(0)["x_m"] - hx - 40, w.snapshot(0)["y_m"] - hy - 30) < 1.0
            and abs(w.snapshot(0)["alt_m"] - 15.0) < 0.5
        ),
        30,
        "goto_location",
    )

    offboard = Offboard(system)
    offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -12.0, 0.0))
    offboard.start()
    wait_for(lambda: w.snapshot(0)["mode"] == "OFFBOARD", 5, "offboard mode")
    offboard.set_position_ned(PositionNedYaw(20.0, -10.0, -12.0, 0.0))  # 20 m north, 10 m west of home
    wait_for(
        lambda: (
            math.hypot(w.snapshot(0)["x_m"] - hx + 10, w.snapshot(0)["y_m"] - hy - 20) < 1.0
            and abs(w.snapshot(0)["alt_m"] - 12.0) < 0.5
        ),
        30,
        "offboard position",
    )
    assert w.snapshot(0)["mode"] == "OFFBOARD"
    offboard.stop()

    action.return_to_launch()
    wait_for(lambda: not w.snapshot(0)["armed"], 90, "RTL landing")
    s = w.snapshot(0)
    assert math.hypot(s["x_m"] - hx, s["y_m"] - hy) < 1.0 and s["alt_m"] == 0.0
    wait_for(lambda: not telemetry.armed(), 5, "MAVSDK sees disarmed")


def test_mavsdk_land(flown):
    w, system, action, telemetry = flown
    _take_off(w, action, telemetry, 8.0)
    action.land()
    wait_for(lambda: not w.snapshot(0)["armed"] and w.snapshot(0)["alt_m"] == 0.0, 30, "landed")
    assert w.snapshot(0)["mode"] == "LOITER"  # PX4 shows LOITER once disarmed after landing
