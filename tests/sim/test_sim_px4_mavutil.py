"""pymavlink mavutil as a ground station against the PX4 flavour, in lockstep."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from pymavlink import mavutil

from acr_flight.geo import map_to_geodetic
from acr_flight.model import MdpParams, flight_power_w
from acr_sim.flavour import mav


@pytest.fixture
def px4(make_world):
    w = make_world("px4")
    g = make_world.gcs(w, 0)
    g.hello()
    return w, g


def _fly_up(w, g, alt=None):
    assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    assert g.command(mav.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6, alt if alt is not None else math.nan) == 0
    g.step(40)
    return w.snapshot(0)


def test_heartbeat_identity_and_px4_mode_encoding(px4):
    w, g = px4
    hb = g.last(g.step(1.0), "HEARTBEAT")
    assert hb.autopilot == mav.MAV_AUTOPILOT_PX4 and hb.type == mav.MAV_TYPE_QUADROTOR
    assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.custom_mode == (4 << 16) | (3 << 24)  # AUTO.LOITER
    assert mavutil.mode_string_v10(hb) == "LOITER"
    assert g.conn.flightmode == "LOITER"


def test_streams_cover_the_issue_list(px4):
    w, g = px4
    heard = {m.get_type() for m in g.step(3.0)}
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
    g.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    av = g.last(g.heard, "AUTOPILOT_VERSION")
    assert av.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2


def test_home_and_position_in_geodetic(px4):
    w, g = px4
    pos = g.last(g.step(1.0), "GLOBAL_POSITION_INT")
    lat, lon = map_to_geodetic(w.origin, 1200.0, 1200.0)
    assert abs(pos.lat / 1e7 - lat) < 1e-6 and abs(pos.lon / 1e7 - lon) < 1e-6
    assert pos.relative_alt == 0


def test_truthful_acks_arm_takeoff_land(px4):
    w, g = px4
    assert g.command(mav.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == mav.MAV_RESULT_DENIED  # not armed
    assert w.snapshot(0)["alt_m"] == 0.0
    s = _fly_up(w, g)
    assert s["armed"] and s["mode"] == "LOITER"
    assert abs(s["alt_m"] - w.cfg.survey_altitude_of(0)) < 0.5
    assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mav.MAV_RESULT_DENIED  # in the air
    assert w.snapshot(0)["armed"]
    assert g.command(mav.MAV_CMD_NAV_LAND) == mav.MAV_RESULT_ACCEPTED
    msgs = g.step(90)
    s = w.snapshot(0)
    assert s["alt_m"] == 0.0 and not s["armed"] and s["mode"] == "LAND"
    assert g.last(msgs, "EXTENDED_SYS_STATE").landed_state == mav.MAV_LANDED_STATE_ON_GROUND


def test_modes_by_name_through_mavutil(px4):
    w, g = px4
    g.conn.target_system = 1
    g.conn.set_mode("POSCTL")
    assert g.ack(mav.MAV_CMD_DO_SET_MODE) == mav.MAV_RESULT_ACCEPTED
    assert w.snapshot(0)["mode"] == "POSCTL"
    g.conn.set_mode("MISSION")  # no mission uploaded: refused, mode unchanged
    assert g.ack(mav.MAV_CMD_DO_SET_MODE) == mav.MAV_RESULT_DENIED
    assert w.snapshot(0)["mode"] == "POSCTL"
    g.conn.mav.set_mode_send(1, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (4 << 16) | (3 << 24))
    g.step(0.2)
    assert w.snapshot(0)["mode"] == "LOITER"


def test_param_protocol_and_mis_takeoff_alt(px4):
    w, g = px4
    g.conn.mav.param_request_list_send(1, 1)
    names = {m.param_id for m in g.step(0.2) if m.get_type() == "PARAM_VALUE"}
    assert {"MIS_TAKEOFF_ALT", "MPC_XY_CRUISE", "COM_OF_LOSS_T", "ACR_CAM_RES"} <= names
    g.conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 22.0, mav.MAV_PARAM_TYPE_REAL32)
    pv = g.wait_until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MIS_TAKEOFF_ALT")[-1]
    assert pv.param_value == 22.0
    g.conn.mav.param_request_read_send(1, 1, b"MIS_TAKEOFF_ALT", -1)
    assert g.wait_until(lambda m: m.get_type() == "PARAM_VALUE")[-1].param_value == 22.0
    assert abs(_fly_up(w, g)["alt_m"] - 22.0) < 0.5


def test_reposition_honours_its_frame(px4):
    w, g = px4
    _fly_up(w, g)
    lat, lon = map_to_geodetic(w.origin, 1300.0, 1250.0)
    res = g.command_int(
        mav.MAV_CMD_DO_REPOSITION,
        mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        [-1, 1, 0, math.nan],
        int(lat * 1e7),
        int(lon * 1e7),
        30.0,
    )
    assert res == mav.MAV_RESULT_ACCEPTED
    g.step(40)
    s = w.snapshot(0)
    assert math.hypot(s["x_m"] - 1300, s["y_m"] - 1250) < 1.0 and abs(s["alt_m"] - 30.0) < 0.5
    res = g.command_int(
        mav.MAV_CMD_DO_REPOSITION,
        mav.MAV_FRAME_GLOBAL_INT,
        [-1, 1, 0, math.nan],
        int(lat * 1e7),
        int(lon * 1e7),
        w.origin.alt_m + 40.0,
    )
    g.step(10)
    assert res == 0 and abs(w.snapshot(0)["alt_m"] - 40.0) < 0.5
    res = g.command_int(mav.MAV_CMD_DO_REPOSITION, mav.MAV_FRAME_BODY_FRD, [-1, 1, 0, 0], 0, 0, 10.0)
    assert res == mav.MAV_RESULT_UNSUPPORTED


def test_offboard_needs_a_stream_and_fails_safe(px4):
    w, g = px4
    _fly_up(w, g)
    g.conn.target_system = 1
    g.conn.set_mode("OFFBOARD")
    assert g.ack(mav.MAV_CMD_DO_SET_MODE) == mav.MAV_RESULT_DENIED  # no setpoints yet
    mask = 0b110111111000  # position only
    for _ in range(10):
        g.conn.mav.set_position_target_local_ned_send(
            0, 1, 1, mav.MAV_FRAME_LOCAL_NED, mask, 50, -30, -45, 0, 0, 0, 0, 0, 0, 0, 0
        )
        g.step(0.2, dt=0.2)
    g.conn.set_mode("OFFBOARD")
    assert g.ack(mav.MAV_CMD_DO_SET_MODE) == mav.MAV_RESULT_ACCEPTED
    for _ in range(100):
        g.conn.mav.set_position_target_local_ned_send(
            0, 1, 1, mav.MAV_FRAME_LOCAL_NED, mask, 50, -30, -45, 0, 0, 0, 0, 0, 0, 0, 0
        )
        g.step(0.25, dt=0.25)
    s = w.snapshot(0)
    assert s["mode"] == "OFFBOARD", list(w.vehicles[0].events)
    assert math.hypot(s["x_m"] - 1170, s["y_m"] - 1250) < 1.0 and abs(s["alt_m"] - 45) < 0.5
    g.step(2.0)  # the stream stops: COM_OF_LOSS_T later the vehicle holds
    assert w.snapshot(0)["mode"] == "LOITER"


def test_mission_upload_download_and_run(px4):
    w, g = px4
    pts = [(1250.0, 1200.0), (1250.0, 1260.0)]
    items = [(mav.MAV_CMD_NAV_TAKEOFF, 1200.0, 1200.0, 20.0)] + [(mav.MAV_CMD_NAV_WAYPOINT, x, y, 25.0) for x, y in pts]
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
            0,
            0,
            math.nan,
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
    g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert g.command(mav.MAV_CMD_MISSION_START, 0, 0) == mav.MAV_RESULT_ACCEPTED
    msgs = g.step(60)
    reached = [m.seq for m in msgs if m.get_type() == "MISSION_ITEM_REACHED"]
    assert reached == [0, 1, 2]
    s = w.snapshot(0)
    assert math.hypot(s["x_m"] - 1250, s["y_m"] - 1260) < 2.5 and s["mode"] == "LOITER"
    assert g.last(msgs, "MISSION_CURRENT").total == 3


def test_rtl_returns_home_and_disarms(px4):
    w, g = px4
    _fly_up(w, g)
    lat, lon = map_to_geodetic(w.origin, 1300.0, 1200.0)
    g.command_int(
        mav.MAV_CMD_DO_REPOSITION,
        mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        [-1, 1, 0, math.nan],
        int(lat * 1e7),
        int(lon * 1e7),
        50.0,
    )
    g.step(30)
    assert g.command(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH) == mav.MAV_RESULT_ACCEPTED
    g.step(120)
    s = w.snapshot(0)
    assert math.hypot(s["x_m"] - 1200, s["y_m"] - 1200) < 1.0 and s["alt_m"] == 0 and not s["armed"]


def test_camera_resolution_change_status_and_detections(px4):
    w, g = px4
    g.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_CAMERA_INFORMATION)
    info = g.last(g.heard, "CAMERA_INFORMATION")
    assert info.resolution_v == 2160
    assert g.command(mav.MAV_CMD_SET_CAMERA_ZOOM, mav.ZOOM_TYPE_STEP, 1) == mav.MAV_RESULT_ACCEPTED
    st = g.last(g.heard, "ACR_CAMERA_STATUS")
    assert st.resolution_p == 1080 and abs(st.coverage_radius_m - w.cfg.coverage_radius_m[1]) < 1e-3
    assert g.command(mav.MAV_CMD_SET_CAMERA_ZOOM, mav.ZOOM_TYPE_RANGE, 100) == 0
    assert w.snapshot(0)["resolution_p"] == 2160
    _fly_up(w, g)
    msgs = g.step(2.0)
    seen = {m.user_id for m in msgs if m.get_type() == "ACR_USER_DETECTION"}
    d = np.hypot(w.users_xy[:, 0] - 1200, w.users_xy[:, 1] - 1200)
    assert seen == set(np.flatnonzero(d <= w.cfg.coverage_radius_m[2]).tolist())


def test_briefing_every_step_on_agent_ports(make_world):
    w = make_world("px4")
    gs = [make_world.gcs(w, i) for i in range(w.num_agents)]
    g = gs[0]
    msgs = g.step(61.0, dt=10)
    steps = {(m.step, m.user_id) for m in msgs if m.get_type() == "ACR_USER_BRIEFING"}
    assert {s for s, _ in steps} >= {1} and len([1 for s, _ in steps if s == 1]) == w.cfg.users.num_users
    b = [m for m in msgs if m.get_type() == "ACR_USER_BRIEFING" and m.step == 1]
    assert b[0].get_srcSystem() == 250 and b[0].num_users == 25
    xy = np.array([[m.x_m, m.y_m] for m in sorted(b, key=lambda m: m.user_id)])
    assert np.allclose(xy, w.users_xy, atol=1e-3)
    other = gs[3].drain()
    assert any(m.get_type() == "ACR_USER_BRIEFING" for m in other)


def test_leader_embedding_is_relayed_between_agents(make_world):
    w = make_world("px4")
    g0, g2 = make_world.gcs(w, 0), make_world.gcs(w, 2)
    values = [float(np.float32(i / 7)) for i in range(32)]
    g0.conn.mav.acr_leader_embedding_send(3, values, 3, 1, 0, 0, 0, 0, 2, 32)
    msgs = g2.wait_until(lambda m: m.get_type() == "ACR_LEADER_EMBEDDING")
    assert msgs[-1].values == values and msgs[-1].sender == 0
    assert w.link_stats(0)["relayed"] == 1


def test_time_messages_follow_sim_time(px4):
    w, g = px4
    g.step(10)
    g.conn.mav.timesync_send(0, 12345)
    ts = g.wait_until(lambda m: m.get_type() == "TIMESYNC")[-1]
    assert ts.ts1 == 12345 and abs(ts.tc1 / 1e9 - w.now_s) < 1e-6
    g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_SYSTEM_TIME, 200_000)
    st = g.last(g.step(1.0), "SYSTEM_TIME")
    assert abs(st.time_boot_ms / 1000 - w.now_s) < 0.11


def test_lockstep_minute_is_fast_and_battery_follows_power_model(px4):
    w, g = px4
    _fly_up(w, g)
    e0 = w.snapshot(0)["energy_wh"]
    t = time.perf_counter()
    w.advance(60.0)
    assert time.perf_counter() - t < 0.5
    p = MdpParams.from_config(w.cfg)
    expected = (flight_power_w(p, 0.0) + p.camera_power_w[0]) * 60 / 3600
    assert abs((e0 - w.snapshot(0)["energy_wh"]) - expected) < 1e-6
