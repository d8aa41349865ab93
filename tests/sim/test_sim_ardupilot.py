"""The ArduPilot flavour as ArduCopter 4.7 SITL behaves (docs/autopilots.md): streams only on
request, a 40-s warm-up with its refusals, GUIDED speeds, COMMAND_INT-only repositions, RTL_ALT in
cm; pymavlink mavutil as a ground station, and MAVProxy with piped commands."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from acr_flight.geo import map_to_geodetic
from acr_sim.flavour import mav
from helpers import QUICK_WARMUP

GUIDED = 4
POSITION_ONLY = 0b110111111000


@pytest.fixture
def apm(make_world):
    """A world with the real warm-up, vehicle 0 ready to arm."""
    w = make_world("ardupilot")
    g = make_world.gcs(w, 0)
    g.hello()
    g.wait_ready()
    return w, g


def _guided_takeoff(w, g, alt=20.0):
    assert g.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED) == 0
    assert g.arm() == mav.MAV_RESULT_ACCEPTED
    assert g.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt) == mav.MAV_RESULT_ACCEPTED
    g.step(alt / 2.5 + 5)
    assert abs(w.snapshot(0)["alt_m"] - alt) < 0.5


def _setpoint(g, w, x, y, alt):
    lat, lon = map_to_geodetic(w.origin, x, y)
    g.conn.mav.set_position_target_global_int_send(
        0, 1, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, POSITION_ONLY, int(lat * 1e7), int(lon * 1e7), alt, *[0] * 8
    )


def _speed_on_leg(g, w, x, y, alt) -> float:
    """The speed flown 10-20 s into a leg to (x, y)."""
    _setpoint(g, w, x, y, alt)
    g.step(10)
    return w.snapshot(0)["speed_mps"]


def test_nothing_but_heartbeats_until_asked(make_world):
    w = make_world("ardupilot")
    g = make_world.gcs(w, 0)
    g.heartbeat()
    heard = {m.get_type() for m in g.step(30.0, dt=1.0)} - {"ACR_SIM_TIME"}
    assert heard <= {"HEARTBEAT", "TIMESYNC", "STATUSTEXT", "HOME_POSITION", "GPS_GLOBAL_ORIGIN"}, heard
    assert "HOME_POSITION" in heard  # once, unasked, when the EKF origin is set (20 s)
    assert g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 200_000) == 0
    assert g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_STATUSTEXT, 200_000) == 2  # DENIED
    assert "No ap_message for mavlink id (253)" in g.texts(g.heard)
    assert g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ACR_CAMERA_STATUS, 200_000) == 2
    msgs = g.step(2.0, dt=0.1)
    assert 9 <= sum(m.get_type() == "GLOBAL_POSITION_INT" for m in msgs) <= 11  # 5 Hz of sim time
    g.command(mav.MAV_CMD_GET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)
    assert g.last(g.heard, "MESSAGE_INTERVAL").interval_us == 200_000


def test_request_data_stream_groups(make_world):
    w = make_world("ardupilot")
    g = make_world.gcs(w, 0)
    g.conn.mav.request_data_stream_send(1, 1, mav.MAV_DATA_STREAM_POSITION, 2, 1)
    msgs = g.step(3.0, dt=0.1)
    kinds = {m.get_type() for m in msgs}
    assert "GLOBAL_POSITION_INT" in kinds and "SYS_STATUS" not in kinds
    assert "LOCAL_POSITION_NED" not in kinds  # no EKF origin yet
    assert 5 <= sum(m.get_type() == "GLOBAL_POSITION_INT" for m in msgs) <= 7
    assert "LOCAL_POSITION_NED" in {m.get_type() for m in g.step(20.0)}
    g.conn.mav.request_data_stream_send(1, 1, mav.MAV_DATA_STREAM_ALL, 4, 1)
    kinds = {m.get_type() for m in g.step(2.0)}
    assert {"SYS_STATUS", "GPS_RAW_INT", "BATTERY_STATUS", "EKF_STATUS_REPORT", "ATTITUDE", "VFR_HUD"} <= kinds
    assert "HOME_POSITION" not in kinds and "EXTENDED_SYS_STATE" not in kinds  # in no group
    g.conn.mav.request_data_stream_send(1, 1, mav.MAV_DATA_STREAM_ALL, 0, 0)
    g.step(0.5)
    assert {m.get_type() for m in g.step(3.0)} <= {"HEARTBEAT", "TIMESYNC", "ACR_SIM_TIME", "STATUSTEXT"}


def test_warm_up_refusals_and_fixless_positions(make_world):
    """Zeros until the EKF origin (20 s), fix type 1 with a wrong position before the fix (10 s), arming
    refused with its reasons until the EKF uses GPS (40 s), EKF flags from const-pos to usable."""
    w = make_world("ardupilot")
    g = make_world.gcs(w, 0)
    g.hello()
    msgs = g.step(4.0)
    gps = g.last(msgs, "GPS_RAW_INT")
    assert gps.fix_type == mav.GPS_FIX_TYPE_NO_FIX and gps.satellites_visible == 3
    lat, lon = map_to_geodetic(w.origin, *w.vehicles[0].home)
    assert abs(gps.lat / 1e7 - lat) > 0.1  # the SITL receiver's garbage before its fix
    pos = g.last(msgs, "GLOBAL_POSITION_INT")
    assert (pos.lat, pos.lon, pos.alt) == (0, 0, 0)
    assert g.last(msgs, "EKF_STATUS_REPORT").flags & 0x80  # CONST_POS_MODE
    assert g.command(mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == 0  # GUIDED is accepted, arming is not
    assert g.arm() == mav.MAV_RESULT_FAILED
    assert "Arm: AHRS: waiting for home" in g.texts(g.heard)
    msgs = g.step(20.0)
    assert g.last(msgs, "GPS_RAW_INT").fix_type >= 3 and g.last(msgs, "GLOBAL_POSITION_INT").lat != 0
    assert "EKF3 IMU0 origin set" in g.texts(msgs)
    assert g.arm() == mav.MAV_RESULT_FAILED
    assert "Arm: Need Position Estimate" in g.texts(g.heard)
    assert not w.snapshot(0)["armed"]
    msgs = g.step(20.0)
    ekf = g.last(msgs, "EKF_STATUS_REPORT")
    assert ekf.flags & 0x213 == 0x213 and not ekf.flags & 0x80
    assert g.arm() == mav.MAV_RESULT_ACCEPTED and "Arming motors" in g.texts(g.heard)


def test_prearm_bit_is_set_before_guided_can_arm(make_world):
    """ArduPilot's SYS_STATUS pre-arm bit reflects STABILIZE's checks: healthy from home on, while
    arming is still refused (a bridge must not trust it alone)."""
    w = make_world("ardupilot")
    g = make_world.gcs(w, 0)
    g.hello()
    sys_status = g.last(g.step(25.0), "SYS_STATUS")
    assert sys_status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK
    assert g.arm() == mav.MAV_RESULT_FAILED


def test_auto_disarm_on_the_ground(apm):
    w, g = apm
    assert g.command(mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == 0
    assert g.arm() == mav.MAV_RESULT_ACCEPTED
    g.step(9.0)
    assert w.snapshot(0)["armed"]
    msgs = g.step(2.0)
    assert not w.snapshot(0)["armed"] and "Disarming motors" in g.texts(msgs)


def test_heartbeat_and_arducopter_mode_names(apm):
    w, g = apm
    hb = g.last(g.step(1.0), "HEARTBEAT", component=1)
    assert hb.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == 0
    assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert mavutil.mode_string_v10(hb) == "STABILIZE"
    g.conn.target_system = 1
    g.conn.set_mode("GUIDED")
    g.step(1.0)
    assert w.snapshot(0)["mode"] == "GUIDED" and g.conn.flightmode == "GUIDED"


def test_guided_takeoff_setpoint_and_rtl_at_rtl_alt(apm):
    w, g = apm
    assert g.arm() == mav.MAV_RESULT_ACCEPTED
    assert g.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 20) == mav.MAV_RESULT_FAILED  # not GUIDED
    assert g.command(mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == 0
    assert g.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 20) == mav.MAV_RESULT_ACCEPTED
    g.step(15)
    s = w.snapshot(0)
    assert abs(s["alt_m"] - 20) < 0.5 and s["mode"] == "GUIDED"
    hx, hy = w.vehicles[0].home
    _setpoint(g, w, hx + 30.0, hy, 25.0)
    g.step(15)
    s = w.snapshot(0)
    assert math.hypot(s["x_m"] - hx - 30, s["y_m"] - hy) < 1.0 and abs(s["alt_m"] - 25) < 0.5
    g.conn.mav.param_set_send(1, 1, b"RTL_ALT", 4000.0, mav.MAV_PARAM_TYPE_REAL32)  # cm
    assert g.set_mode("RTL") == 0
    g.step(9)
    assert abs(w.snapshot(0)["alt_m"] - 40.0) < 0.5  # climbed to RTL_ALT first (WPNAV_SPEED_UP 2.5 m/s)
    g.step(120)
    s = w.snapshot(0)
    assert not s["armed"] and s["alt_m"] == 0 and math.hypot(s["x_m"] - hx, s["y_m"] - hy) < 1.0
    assert s["mode"] == "RTL"  # ArduPilot keeps the mode after landing


def test_guided_speed_rules(apm):
    """WPNAV_SPEED (cm/s) on the first leg after take-off; DO_CHANGE_SPEED sent before that leg is
    lost, after it holds for later setpoints (as measured on ArduCopter 4.7)."""
    w, g = apm
    _guided_takeoff(w, g)
    hx, hy = w.vehicles[0].home
    assert g.command(mav.MAV_CMD_DO_CHANGE_SPEED, 1, 4.0, -1) == 0
    assert _speed_on_leg(g, w, hx, hy + 400, 20) == pytest.approx(10.0, abs=0.1)  # WPNAV_SPEED 1000
    assert g.command(mav.MAV_CMD_DO_CHANGE_SPEED, 1, 4.0, -1) == 0
    g.step(5)
    assert w.snapshot(0)["speed_mps"] == pytest.approx(4.0, abs=0.1)
    assert _speed_on_leg(g, w, hx + 300, hy + 400, 20) == pytest.approx(4.0, abs=0.1)


def test_reposition_only_as_command_int_and_its_speed_ignored(apm):
    w, g = apm
    _guided_takeoff(w, g)
    hx, hy = w.vehicles[0].home
    lat, lon = map_to_geodetic(w.origin, hx, hy + 300)
    frame = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert g.command(mav.MAV_CMD_DO_REPOSITION, 3.0, 1, 0, 0, lat, lon, 30) == mav.MAV_RESULT_UNSUPPORTED
    res = g.command_int(mav.MAV_CMD_DO_REPOSITION, frame, [3.0, 1, 0, 0], int(lat * 1e7), int(lon * 1e7), 30.0)
    assert res == mav.MAV_RESULT_ACCEPTED
    g.step(10)
    assert w.snapshot(0)["speed_mps"] == pytest.approx(10.0, abs=0.1)  # not 3
    g.step(40)
    s = w.snapshot(0)
    assert math.hypot(s["x_m"] - hx, s["y_m"] - hy - 300) < 1.0 and abs(s["alt_m"] - 30.0) < 0.5  # relative


def test_wpnav_speed_set_before_take_off(apm):
    w, g = apm
    g.conn.mav.param_set_send(1, 1, b"WPNAV_SPEED", 610.0, mav.MAV_PARAM_TYPE_REAL32)
    g.wait_until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "WPNAV_SPEED")
    _guided_takeoff(w, g)
    hx, hy = w.vehicles[0].home
    assert _speed_on_leg(g, w, hx + 400, hy, 20) == pytest.approx(6.1, abs=0.05)


def test_auto_mission_skips_home_item(apm):
    w, g = apm
    hx, hy = w.vehicles[0].home
    lat, lon = map_to_geodetic(w.origin, hx, hy + 20)
    items = [
        (mav.MAV_CMD_NAV_WAYPOINT, 0, 0, 0.0),
        (mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 10.0),
        (mav.MAV_CMD_NAV_WAYPOINT, int(lat * 1e7), int(lon * 1e7), 10.0),
    ]
    g.conn.mav.mission_count_send(1, 1, len(items), 0)
    for _ in items:
        req = g.wait_until(lambda m: m.get_type() == "MISSION_REQUEST_INT")[-1]
        cmd, x, y, z = items[req.seq]
        g.conn.mav.mission_item_int_send(
            1, 1, req.seq, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, 0, 1, 0, 0, 0, 0, x, y, z, 0
        )
    assert g.wait_until(lambda m: m.get_type() == "MISSION_ACK")[-1].type == mav.MAV_MISSION_ACCEPTED
    assert g.set_mode("GUIDED") == 0
    g.arm()
    assert g.set_mode("AUTO") == 0
    msgs = g.step(30)
    assert [m.seq for m in msgs if m.get_type() == "MISSION_ITEM_REACHED"] == [1, 2]
    s = w.snapshot(0)
    assert math.hypot(s["x_m"] - hx, s["y_m"] - hy - 20) < 2.5 and s["mode"] == "AUTO"


def test_ardupilot_params_in_their_units(apm):
    w, g = apm
    values = {}
    for name in (b"WPNAV_SPEED", b"RTL_ALT", b"BATT_CAPACITY", b"DISARM_DELAY"):
        g.conn.mav.param_request_read_send(1, 1, name, -1)
        pv = g.wait_until(lambda m, name=name: m.get_type() == "PARAM_VALUE" and m.param_id == name.decode())[-1]
        values[pv.param_id] = pv.param_value
    assert values["WPNAV_SPEED"] == 1000.0 and values["RTL_ALT"] == 1500.0 and values["DISARM_DELAY"] == 10.0
    e = w.cfg.energy
    assert values["BATT_CAPACITY"] == pytest.approx((e.battery_wh + e.reserve_wh) / 12.6 * 1000, abs=1)


@pytest.mark.skipif(
    shutil.which("mavproxy.py") is None and not (Path(sys.executable).parent / "mavproxy.py").exists(),
    reason="MAVProxy not installed",
)
@pytest.mark.slow
def test_mavproxy_flies_the_ardupilot_flavour(make_world, tmp_path):
    """MAVProxy asks for its streams itself (REQUEST_DATA_STREAM) and arms once the EKF is ready."""
    w = make_world("ardupilot", lockstep=False, speedup=4.0, sim=QUICK_WARMUP)
    exe = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")
    env = dict(os.environ, HOME=str(tmp_path), MAVLINK20="1")
    proc = subprocess.Popen(
        # --non-interactive stops MAVProxy reading stdin; a piped stdin is interactive enough.
        [sys.executable, exe, f"--master=udpin:127.0.0.1:{w.base_port}", "--nowait", "--state-basedir", str(tmp_path)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env=env,
        text=True,
        cwd=tmp_path,
    )
    try:

        def say(line: str) -> None:
            proc.stdin.write(line + "\n")
            proc.stdin.flush()

        def wait_for(cond, timeout_s: float, what: str, retry: str | None = None) -> None:
            deadline = time.monotonic() + timeout_s
            next_try = 0.0
            while time.monotonic() < deadline:
                if cond():
                    return
                if retry is not None and time.monotonic() > next_try:
                    say(retry)
                    next_try = time.monotonic() + 2.0
                time.sleep(0.1)
            raise AssertionError(f"timed out: {what}; vehicle {w.snapshot(0)}")

        wait_for(lambda: w.link_stats(0).get("rx_frames", 0) > 0, 20, "MAVProxy link up")
        wait_for(lambda: w.snapshot(0)["position_ok"], 20, "EKF ready")
        time.sleep(1.0)
        say("mode GUIDED")
        wait_for(lambda: w.snapshot(0)["mode"] == "GUIDED", 10, "GUIDED")
        wait_for(lambda: w.snapshot(0)["armed"], 20, "armed", retry="arm throttle")
        say("takeoff 20")
        wait_for(lambda: abs(w.snapshot(0)["alt_m"] - 20) < 0.5, 30, "takeoff 20")
        say("mode RTL")
        wait_for(lambda: not w.snapshot(0)["armed"] and w.snapshot(0)["alt_m"] == 0.0, 90, "RTL landed")
    finally:
        proc.kill()
        proc.communicate(timeout=10)
