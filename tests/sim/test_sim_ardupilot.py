"""The ArduPilot flavour: pymavlink mavutil as a ground station, and MAVProxy with piped commands."""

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


@pytest.fixture
def apm(make_world):
    w = make_world("ardupilot")
    g = make_world.gcs(w, 0)
    g.hello()
    return w, g


def test_heartbeat_and_arducopter_mode_names(apm):
    w, g = apm
    hb = g.last(g.step(1.0), "HEARTBEAT")
    assert hb.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == 0
    assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert mavutil.mode_string_v10(hb) == "STABILIZE"
    g.conn.target_system = 1
    g.conn.set_mode("GUIDED")
    g.step(1.0)
    assert w.snapshot(0)["mode"] == "GUIDED" and g.conn.flightmode == "GUIDED"


def test_guided_takeoff_setpoint_and_rtl(apm):
    w, g = apm
    assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    assert g.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 20) == mav.MAV_RESULT_DENIED  # not GUIDED
    g.conn.target_system = 1
    g.conn.set_mode("GUIDED")
    g.step(0.5)
    assert g.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 20) == mav.MAV_RESULT_ACCEPTED
    g.step(15)
    s = w.snapshot(0)
    assert abs(s["alt_m"] - 20) < 0.5 and s["mode"] == "GUIDED"
    lat, lon = map_to_geodetic(w.origin, 1230.0, 1200.0)
    g.conn.mav.set_position_target_global_int_send(
        0,
        1,
        1,
        mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        0b110111111000,
        int(lat * 1e7),
        int(lon * 1e7),
        25.0,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
    )
    g.step(15)
    s = w.snapshot(0)
    assert math.hypot(s["x_m"] - 1230, s["y_m"] - 1200) < 1.0 and abs(s["alt_m"] - 25) < 0.5
    g.conn.set_mode("RTL")
    g.step(90)
    s = w.snapshot(0)
    assert not s["armed"] and s["alt_m"] == 0 and math.hypot(s["x_m"] - 1200, s["y_m"] - 1200) < 1.0


def test_auto_mission_skips_home_item(apm):
    w, g = apm
    lat, lon = map_to_geodetic(w.origin, 1200.0, 1220.0)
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
    g.conn.target_system = 1
    g.conn.set_mode("GUIDED")
    g.step(0.5)
    g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    g.conn.set_mode("AUTO")
    msgs = g.step(30)
    assert [m.seq for m in msgs if m.get_type() == "MISSION_ITEM_REACHED"] == [1, 2]
    s = w.snapshot(0)
    assert math.hypot(s["x_m"] - 1200, s["y_m"] - 1220) < 2.5 and s["mode"] == "AUTO"


def test_ardupilot_params_in_centimetres(apm):
    w, g = apm
    g.conn.mav.param_request_read_send(1, 1, b"WPNAV_SPEED", -1)
    pv = g.wait_until(lambda m: m.get_type() == "PARAM_VALUE")[-1]
    assert abs(pv.param_value - w.cfg.fleet.cruise_speed_mps * 100) < 1e-3


@pytest.mark.skipif(
    shutil.which("mavproxy.py") is None and not (Path(sys.executable).parent / "mavproxy.py").exists(),
    reason="MAVProxy not installed",
)
def test_mavproxy_flies_the_ardupilot_flavour(make_world, tmp_path):
    w = make_world("ardupilot", lockstep=False, speedup=4.0)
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

        def wait_for(cond, timeout_s: float, what: str) -> None:
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                if cond():
                    return
                time.sleep(0.1)
            raise AssertionError(f"timed out: {what}; vehicle {w.snapshot(0)}")

        wait_for(lambda: w.link_stats(0).get("rx_frames", 0) > 0, 20, "MAVProxy link up")
        time.sleep(1.0)
        say("mode GUIDED")
        wait_for(lambda: w.snapshot(0)["mode"] == "GUIDED", 10, "GUIDED")
        say("arm throttle")
        wait_for(lambda: w.snapshot(0)["armed"], 10, "armed")
        say("takeoff 20")
        wait_for(lambda: abs(w.snapshot(0)["alt_m"] - 20) < 0.5, 30, "takeoff 20")
        say("mode RTL")
        wait_for(lambda: not w.snapshot(0)["armed"] and w.snapshot(0)["alt_m"] == 0.0, 60, "RTL landed")
    finally:
        proc.kill()
        proc.communicate(timeout=10)
