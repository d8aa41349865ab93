"""pymavlink mavutil as a ground station against the PX4 flavour, in lockstep, as PX4 1.16 SITL-SIH
behaves (docs/autopilots.md): AMSL altitudes in NAV_TAKEOFF and DO_REPOSITION, refusals
before ready, STATUSTEXT only to a GCS, the auto-disarm, OFFBOARD's rules, RTL_RETURN_ALT."""

from __future__ import annotations

import math
import time

import pytest
from pymavlink import mavutil

from acr_flight.geo import map_to_geodetic
from acr_flight.model import MdpParams, flight_power_w
from acr_sim.flavour import mav

NAN = math.nan
POSITION_ONLY = 0b110111111000
DENIED_TEXT = "Arming denied: Resolve system health failures first"


@pytest.fixture
def px4(make_world):
    w = make_world("px4")
    g = make_world.gcs(w, 0)
    g.hello()
    g.wait_ready()
    return w, g


def _fly_up(w, g, alt=20.0):
    """Arm and take off to ``alt`` m above home: PX4 reads NAV_TAKEOFF's param7 as AMSL."""
    assert g.arm() == mav.MAV_RESULT_ACCEPTED
    assert g.command(mav.MAV_CMD_NAV_TAKEOFF, *[NAN] * 6, w.origin.alt_m + alt) == 0
    g.step(alt / 1.5 + 10)  # MPC_TKO_SPEED 1.5 m/s
    return w.snapshot(0)


def _home(w):
    return w.vehicles[0].home


def test_heartbeat_identity_and_px4_mode_encoding(px4):
    w, g = px4
    hb = g.last(g.step(1.0), "HEARTBEAT", component=1)
    assert hb.autopilot == mav.MAV_AUTOPILOT_PX4 and hb.type == mav.MAV_TYPE_QUADROTOR
    assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.custom_mode == (4 << 16) | (3 << 24)  # AUTO.LOITER
    assert mavutil.mode_string_v10(hb) == "LOITER"
    assert g.conn.flightmode == "LOITER"


def test_streams_from_the_start(make_world):
    w = make_world("px4")
    g = make_world.gcs(w, 0)
    heard = {m.get_type() for m in g.step(6.0)}
    for kind in (
        "SYS_STATUS",
        "BATTERY_STATUS",
        "GLOBAL_POSITION_INT",
        "LOCAL_POSITION_NED",
        "ATTITUDE",
        "EXTENDED_SYS_STATE",
        "HOME_POSITION",
        "GPS_RAW_INT",
        "SYSTEM_TIME",
        "ACR_CAMERA_STATUS",
        "VFR_HUD",
        "MISSION_CURRENT",
    ):
        assert kind in heard, kind
    assert "EKF_STATUS_REPORT" not in heard  # ArduPilot's
    g.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    av = g.last(g.heard, "AUTOPILOT_VERSION")
    assert av.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    results = {
        i: g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, i, 500_000)
        for i in (mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_STATUSTEXT, mav.MAVLINK_MSG_ID_HEARTBEAT)
    }
    assert list(results.values()) == [mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_FAILED]
    assert g.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_CAMERA_INFORMATION) == mav.MAV_RESULT_DENIED


def test_no_position_before_the_fix_and_refusals_before_ready(make_world):
    w = make_world("px4")
    g = make_world.gcs(w, 0)
    assert g.arm() == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert g.texts(g.heard) == []  # no GCS heartbeat heard yet: PX4 keeps its texts
    g.heartbeat()
    msgs = g.step(1.5, dt=0.1)
    assert "GLOBAL_POSITION_INT" not in {m.get_type() for m in msgs}
    assert g.last(msgs, "GPS_RAW_INT").fix_type < 3
    assert g.arm() == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert DENIED_TEXT in g.texts(g.heard)  # 51 characters: two chunks, rejoined
    assert not g.last(msgs, "SYS_STATUS").onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK
    msgs = g.step(4.0)
    assert g.last(msgs, "GLOBAL_POSITION_INT").lat != 0
    assert g.last(msgs, "SYS_STATUS").onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK
    assert g.arm() == mav.MAV_RESULT_ACCEPTED and "Armed by external command" in g.texts(g.heard)


def test_home_and_position_in_geodetic(px4):
    w, g = px4
    pos = g.last(g.step(1.0), "GLOBAL_POSITION_INT")
    lat, lon = map_to_geodetic(w.origin, *_home(w))
    assert abs(pos.lat / 1e7 - lat) < 1e-6 and abs(pos.lon / 1e7 - lon) < 1e-6
    assert pos.relative_alt == 0 and pos.alt == int(w.origin.alt_m * 1000)


def test_takeoff_altitude_is_amsl_and_auto_disarm(px4):
    w, g = px4
    assert g.arm() == mav.MAV_RESULT_ACCEPTED
    msgs = g.step(11.0)
    assert not w.snapshot(0)["armed"] and "Disarmed by auto preflight disarming" in g.texts(msgs)
    s = _fly_up(w, g, 20.0)
    assert s["armed"] and s["mode"] == "LOITER" and abs(s["alt_m"] - 20.0) < 0.5


def test_truthful_acks_arm_takeoff_land(px4):
    w, g = px4
    assert g.command(mav.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == mav.MAV_RESULT_ACCEPTED  # disarmed: PX4 ACKs it
    g.step(5)
    assert w.snapshot(0)["alt_m"] == 0.0 and w.snapshot(0)["mode"] == "TAKEOFF"  # ... and nothing flies
    assert g.set_mode("LOITER") == 0
    s = _fly_up(w, g)
    assert s["armed"] and s["mode"] == "LOITER"
    assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mav.MAV_RESULT_DENIED  # in the air
    assert w.snapshot(0)["armed"]
    assert g.command(mav.MAV_CMD_NAV_LAND) == mav.MAV_RESULT_ACCEPTED
    msgs = g.step(60)
    s = w.snapshot(0)
    assert s["alt_m"] == 0.0 and not s["armed"] and s["mode"] == "LOITER"  # PX4 shows LOITER once disarmed
    assert {"Landing detected", "Disarmed by landing"} <= set(g.texts(msgs))
    assert g.last(msgs, "EXTENDED_SYS_STATE").landed_state == mav.MAV_LANDED_STATE_ON_GROUND


def test_modes_by_name_through_mavutil(px4):
    """mavutil's PX4 mode names (set_mode_px4: its set_mode would read the camera's HEARTBEAT)."""
    w, g = px4
    g.conn.target_system = 1
    g.conn.set_mode_px4("POSCTL", 0, 0)
    assert g.ack(mav.MAV_CMD_DO_SET_MODE) == mav.MAV_RESULT_ACCEPTED
    assert w.snapshot(0)["mode"] == "POSCTL"
    g.conn.set_mode_px4("MISSION", 0, 0)  # no mission uploaded: refused, mode unchanged
    assert g.ack(mav.MAV_CMD_DO_SET_MODE) == mav.MAV_RESULT_DENIED
    assert w.snapshot(0)["mode"] == "POSCTL"
    g.conn.mav.set_mode_send(1, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (4 << 16) | (3 << 24))
    g.step(0.2)
    assert w.snapshot(0)["mode"] == "LOITER"


def test_param_protocol_and_mis_takeoff_alt(px4):
    w, g = px4
    g.conn.mav.param_request_list_send(1, 1)
    names = {m.param_id for m in g.step(0.2) if m.get_type() == "PARAM_VALUE"}
    assert {"MIS_TAKEOFF_ALT", "MPC_XY_CRUISE", "COM_OF_LOSS_T", "RTL_RETURN_ALT", "BAT1_CAPACITY"} <= names
    g.conn.mav.param_request_read_send(1, 1, b"COM_OBL_RC_ACT", -1)
    pv = g.wait_until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OBL_RC_ACT")[-1]
    assert pv.param_type == mav.MAV_PARAM_TYPE_INT32  # PX4's integers travel bytewise
    g.conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 22.0, mav.MAV_PARAM_TYPE_REAL32)
    pv = g.wait_until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MIS_TAKEOFF_ALT")[-1]
    assert pv.param_value == 22.0
    assert g.arm() == 0
    assert g.command(mav.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == 0  # NaN: MIS_TAKEOFF_ALT
    g.step(25)
    assert abs(w.snapshot(0)["alt_m"] - 22.0) < 0.5


def test_reposition_z_is_amsl_whatever_the_frame(px4):
    w, g = px4
    _fly_up(w, g)
    hx, hy = _home(w)
    lat, lon = map_to_geodetic(w.origin, hx + 100.0, hy + 50.0)
    amsl = w.origin.alt_m + 30.0
    res = g.command_int(
        mav.MAV_CMD_DO_REPOSITION,
        mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        [-1, 1, 0, NAN],
        int(lat * 1e7),
        int(lon * 1e7),
        amsl,
    )
    assert res == mav.MAV_RESULT_ACCEPTED
    g.step(40)
    s = w.snapshot(0)
    assert math.hypot(s["x_m"] - hx - 100, s["y_m"] - hy - 50) < 1.0 and abs(s["alt_m"] - 30.0) < 0.5
    assert s["mode"] == "LOITER"
    # COMMAND_LONG works too (lat/lon in degrees), and param1 is the leg's speed
    lat, lon = map_to_geodetic(w.origin, hx + 100.0, hy + 350.0)
    assert g.command(mav.MAV_CMD_DO_REPOSITION, 3.0, 1, 0, NAN, lat, lon, amsl) == mav.MAV_RESULT_ACCEPTED
    g.step(10)
    assert w.snapshot(0)["speed_mps"] == pytest.approx(3.0, abs=0.05)
    res = g.command_int(mav.MAV_CMD_DO_REPOSITION, mav.MAV_FRAME_BODY_FRD, [-1, 1, 0, 0], 0, 0, 10.0)
    assert res == mav.MAV_RESULT_UNSUPPORTED


def test_offboard_needs_a_stream_and_fails_safe(px4):
    w, g = px4
    _fly_up(w, g, 45.0)
    assert g.set_mode("OFFBOARD") == mav.MAV_RESULT_ACCEPTED  # ACKed without a stream ...
    g.step(1.0)
    assert w.snapshot(0)["mode"] == "LOITER"  # ... but it stays in LOITER
    hx, hy = _home(w)

    def setpoint():
        g.conn.mav.set_position_target_local_ned_send(
            0, 1, 1, mav.MAV_FRAME_LOCAL_NED, POSITION_ONLY, 50, -30, -45, 0, 0, 0, 0, 0, 0, 0, 0
        )

    for _ in range(10):
        setpoint()
        g.step(0.2, dt=0.2)
    assert g.set_mode("OFFBOARD") == mav.MAV_RESULT_ACCEPTED
    for _ in range(100):
        setpoint()
        g.step(0.25, dt=0.25)
    s = w.snapshot(0)
    assert s["mode"] == "OFFBOARD", list(w.vehicles[0].events)
    assert math.hypot(s["x_m"] - hx + 30, s["y_m"] - hy - 50) < 1.0 and abs(s["alt_m"] - 45) < 0.5
    g.step(2.0)  # the stream stops: COM_OF_LOSS_T later the vehicle falls back (COM_OBL_RC_ACT 0)
    assert w.snapshot(0)["mode"] == "POSCTL"
    setpoint()
    g.step(0.2, dt=0.2)
    assert w.snapshot(0)["mode"] == "OFFBOARD"  # back with the stream, as PX4 does


def test_offboard_without_stream_on_the_ground_blocks_arming(px4):
    w, g = px4
    assert g.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0) == mav.MAV_RESULT_ACCEPTED
    assert w.snapshot(0)["mode"] == "OFFBOARD"
    assert g.arm() == mav.MAV_RESULT_TEMPORARILY_REJECTED and DENIED_TEXT in g.texts(g.heard)
    assert g.command(mav.MAV_CMD_DO_SET_MODE, 1, 4, 3) == 0
    assert g.arm() == mav.MAV_RESULT_ACCEPTED


def test_mission_upload_download_and_run(px4):
    w, g = px4
    hx, hy = _home(w)
    pts = [(hx + 50, hy), (hx + 50, hy + 60)]
    items = [(mav.MAV_CMD_NAV_TAKEOFF, hx, hy, 20.0)] + [(mav.MAV_CMD_NAV_WAYPOINT, x, y, 25.0) for x, y in pts]
    g.conn.mav.mission_count_send(1, 1, len(items), 0)
    for _ in items:
        req = g.wait_until(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST"))[-1]
        cmd, x, y, z = items[req.seq]
        lat, lon = map_to_geodetic(w.origin, x, y)
        g.conn.mav.mission_item_int_send(
            1,
            1,
            req.seq,
            mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            cmd,
            0,
            1,
            0,
            2.0,  # acceptance radius (NAV_ACC_RAD is 10 m)
            0,
            NAN,
            int(lat * 1e7),
            int(lon * 1e7),
            z,
            0,
        )
    ack = g.wait_until(lambda m: m.get_type() == "MISSION_ACK")[-1]
    assert ack.type == mav.MAV_MISSION_ACCEPTED
    g.conn.mav.mission_request_list_send(1, 1, 0)
    assert g.wait_until(lambda m: m.get_type() == "MISSION_COUNT")[-1].count == 3
    g.conn.mav.mission_request_int_send(1, 1, 2, 0)
    it = g.wait_until(lambda m: m.get_type() == "MISSION_ITEM_INT")[-1]
    assert it.seq == 2 and it.command == mav.MAV_CMD_NAV_WAYPOINT and it.z == 25.0
    g.arm()
    assert g.command(mav.MAV_CMD_MISSION_START, 0, 0) == mav.MAV_RESULT_ACCEPTED
    msgs = g.step(90)
    reached = [m.seq for m in msgs if m.get_type() == "MISSION_ITEM_REACHED"]
    assert reached == [0, 1, 2]
    s = w.snapshot(0)
    assert math.hypot(s["x_m"] - pts[1][0], s["y_m"] - pts[1][1]) < 2.5 and s["mode"] == "LOITER"
    assert g.last(msgs, "MISSION_CURRENT").total == 3


def test_rtl_at_rtl_return_alt_lands_and_disarms(px4):
    w, g = px4
    _fly_up(w, g, 20.0)
    hx, hy = _home(w)
    lat, lon = map_to_geodetic(w.origin, hx + 100.0, hy)
    g.command_int(
        mav.MAV_CMD_DO_REPOSITION,
        mav.MAV_FRAME_GLOBAL_INT,
        [-1, 1, 0, NAN],
        int(lat * 1e7),
        int(lon * 1e7),
        w.origin.alt_m + 20,
    )
    g.step(30)
    g.conn.mav.param_set_send(1, 1, b"RTL_RETURN_ALT", 40.0, mav.MAV_PARAM_TYPE_REAL32)  # m
    g.conn.mav.param_set_send(1, 1, b"RTL_CONE_ANG", 0.0, mav.MAV_PARAM_TYPE_INT32)
    assert g.command(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH) == mav.MAV_RESULT_ACCEPTED
    assert "Returning to launch" in g.texts(g.heard)
    g.step(12)
    assert abs(w.snapshot(0)["alt_m"] - 40.0) < 0.5
    g.step(120)
    s = w.snapshot(0)
    assert math.hypot(s["x_m"] - hx, s["y_m"] - hy) < 1.0 and s["alt_m"] == 0 and not s["armed"]


def test_camera_is_its_own_component(px4):
    w, g = px4
    hb = g.last(g.step(2.0), "HEARTBEAT", component=mav.MAV_COMP_ID_CAMERA)
    assert hb.type == mav.MAV_TYPE_CAMERA and hb.autopilot == mav.MAV_AUTOPILOT_INVALID
    cam = mav.MAV_COMP_ID_CAMERA
    assert g.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_CAMERA_INFORMATION, target_component=cam) == 0
    info = g.last(g.heard, "CAMERA_INFORMATION")
    assert info.resolution_v == 2160 and info.get_srcComponent() == cam
    assert g.no_ack(mav.MAV_CMD_SET_CAMERA_ZOOM, mav.ZOOM_TYPE_STEP, 1)  # PX4's autopilot: no ACK at all
    assert w.snapshot(0)["resolution_p"] == 720
    assert g.command(mav.MAV_CMD_SET_CAMERA_ZOOM, mav.ZOOM_TYPE_STEP, 1, target_component=cam) == 0
    st = g.last(g.heard, "ACR_CAMERA_STATUS")
    assert st.resolution_p == 1080 and st.get_srcComponent() == cam
    assert abs(st.coverage_radius_m - w.cfg.coverage_radius_m[1]) < 1e-3
    assert g.command(mav.MAV_CMD_SET_CAMERA_ZOOM, mav.ZOOM_TYPE_RANGE, 100, target_component=cam) == 0
    assert w.snapshot(0)["resolution_p"] == 2160
    s = _fly_up(w, g)
    assert s["alt_m"] > 19
    msgs = g.step(2.0)
    seen = {m.user_id for m in msgs if m.get_type() == "ACR_USER_DETECTION"}
    d = ((w.users_xy - [s["x_m"], s["y_m"]]) ** 2).sum(axis=1) ** 0.5
    assert seen == {i for i, di in enumerate(d) if di <= w.cfg.coverage_radius_m[2]}


def test_time_messages_follow_each_vehicles_own_clock(px4):
    w, g = px4
    g.step(10)
    offset = w.vehicles[0].boot_offset_s
    g.conn.mav.timesync_send(0, 12345)
    ts = g.wait_until(lambda m: m.get_type() == "TIMESYNC" and m.ts1 == 12345)[-1]
    assert abs(ts.tc1 / 1e9 - (w.now_s + offset)) < 1e-6
    g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_SYSTEM_TIME, 200_000)
    st = g.last(g.step(1.0), "SYSTEM_TIME")
    assert abs(st.time_boot_ms / 1000 - (w.now_s + offset)) < 0.11


def test_lockstep_minute_is_fast_and_battery_follows_power_model(px4):
    w, g = px4
    _fly_up(w, g)
    e0 = w.snapshot(0)["energy_wh"]
    t = time.perf_counter()
    w.advance(60.0)
    assert time.perf_counter() - t < 5.0
    p = MdpParams.from_config(w.cfg)
    expected = (flight_power_w(p, 0.0) + p.camera_power_w[0]) * 60 / 3600
    assert abs((e0 - w.snapshot(0)["energy_wh"]) - expected) < 1e-6
