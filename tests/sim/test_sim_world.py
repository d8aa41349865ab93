"""The world matches the env's draws for a seed; batteries, malfunctions, faults, noise; the CLI."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time

import numpy as np

from acr_flight.config import load_config
from acr_flight.dialect import connect
from acr_flight.model import MdpParams, draw_failures, sample_layout
from acr_sim import Simulator
from acr_sim.flavour import mav


def test_world_draws_follow_the_env_order(make_world):
    w = make_world("px4", fleet__non_agent_failure_prob=0.5, seed=7)
    p = MdpParams.from_config(w.cfg)
    rng = np.random.default_rng(7)
    users, non_agents = sample_layout(p, rng, 1)
    assert np.array_equal(w.users_xy, users[0])
    assert np.allclose(w.fleet.pos[p.num_agents :, :2], non_agents[0])
    alive = np.ones((1, p.num_non_agents), bool)
    w.advance(3 * p.step_s)
    for _ in range(3):
        alive = draw_failures(p, rng, alive)
    assert np.array_equal(w.non_agent_alive, alive)
    assert [bool(v.failed) for v in w.vehicles[p.num_agents :]] == (~alive[0]).tolist()


def test_fixed_layout_uses_the_layout_seed(make_world):
    w = make_world("px4", protocol__fixed_layout=True, seed=3)
    p = MdpParams.from_config(w.cfg)
    users, _ = sample_layout(p, np.random.default_rng(w.cfg.protocol.layout_seed), 1)
    assert np.array_equal(w.users_xy, users[0])


def test_malfunctioning_non_agent_goes_silent(make_world):
    w = make_world("px4", fleet__non_agent_failure_prob=1.0)
    g = make_world.gcs(w, w.num_agents)  # listens on the first non-agent's port
    assert g.last(g.step(2.0), "HEARTBEAT").get_srcSystem() == w.num_agents + 1
    heard = g.step(65.0, dt=5.0)
    after = [m for m in heard if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == w.num_agents + 1]
    assert w.vehicles[w.num_agents].failed == "malfunction"
    assert len(after) <= 12  # the heartbeats of the first minute only
    assert not [m for m in g.step(5.0) if m.get_type() in ("HEARTBEAT", "ACR_USER_DETECTION")]


def test_empty_battery_falls_and_fails(make_world):
    w = make_world("px4", energy__battery_wh=0.5, energy__reserve_wh=0.5)  # a 1 Wh pack
    v = w.vehicles[w.num_agents]  # a hovering non-agent
    w.advance(45.0)  # about 27 s of hover, then a 50 m fall
    assert v.failed == "battery" and w.snapshot(v.index)["alt_m"] == 0.0
    assert not w.snapshot(v.index)["armed"]


def test_battery_fault_and_link_cut_from_config(make_world):
    w = make_world(
        "px4",
        sim={
            "battery_faults": [{"vehicle": 4, "at_s": 5.0, "drop_wh": 30.0}],
            "link_cuts": [{"vehicle": 0, "at_s": 10.0}],
        },
    )
    g = make_world.gcs(w, 0)
    w.advance(6.0)
    assert w.snapshot(4)["energy_wh"] < w.cfg.energy.battery_wh + w.cfg.energy.reserve_wh - 30.0
    g.drain()
    w.advance(5.0)
    time.sleep(0.2)
    late = [m for m in g.drain() if m.get_type() == "GLOBAL_POSITION_INT" and m.time_boot_ms > 10_050]
    assert late == [] and w.link_stats(0)["tx_dropped"] > 0


def test_packet_loss_and_latency(make_world):
    w = make_world("px4", sim={"packet_loss_pct": 50.0, "latency_ms": 500.0})
    conn = connect(f"udpin:127.0.0.1:{w.base_port}")  # delayed frames leave in sim time only
    try:
        w.advance(10.0)
        stats = w.link_stats(0)
        assert 0.3 < stats["tx_dropped"] / (stats["tx_dropped"] + stats["tx_frames"]) < 0.7

        def stamps() -> list[str]:
            time.sleep(0.2)
            out = []
            while (m := conn.recv_match(blocking=False)) is not None:
                if m.get_type() != "HEARTBEAT":  # idle lockstep heartbeats come in wall time
                    out.append(m.get_type())
            return out

        stamps()
        w.advance(0.4)  # what was sent at 10.0 s is still on its way (500 ms)
        assert stamps() == []
        w.advance(0.2)
        assert stamps()
    finally:
        conn.close()


def test_gps_noise_on_reported_positions(make_world):
    w = make_world("px4", sim={"gps_noise_sigma_m": 3.0})
    g = make_world.gcs(w, 0)
    pos = [m for m in g.step(5.0, dt=0.1) if m.get_type() == "LOCAL_POSITION_NED"]
    xs = np.array([m.x for m in pos])
    assert len(xs) > 20 and 1.0 < xs.std() < 6.0


def test_cli_errors_and_clean_stop(base_port_for):
    base = base_port_for(load_config().num_uavs)
    cmd = [sys.executable, "-m", "acr_flight.cli", "sim", "--base-port", str(base), "--lockstep"]
    bad = subprocess.run(cmd + ["--signing-key", "xyz"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "signing key" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", base + 1000 + 2))
    try:
        busy = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    finally:
        blocker.close()
    assert busy.returncode == 2 and "in use" in busy.stderr
    proc = subprocess.Popen(cmd + ["--autopilot", "ardupilot"], stdout=subprocess.PIPE, text=True)
    try:
        lines = [proc.stdout.readline() for _ in range(7)]
        assert "ardupilot" in lines[0] and str(base) in lines[0]
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(10) == 0
    finally:
        proc.kill()
    again = Simulator(base_port=base)  # every socket was closed
    again.close()
    assert mav.MAV_AUTOPILOT_PX4 == 12


def test_one_lockstep_request_advances_at_most_an_hour(make_world):
    """A corrupt or hostile ACR_SIM_CONTROL asking for years must not hold the world."""
    w = make_world("px4")
    g = make_world.gcs(w, 0)
    t = time.perf_counter()
    g.conn.mav.acr_sim_control_send(2**63, 0, 0)
    g.wait_until(lambda m: m.get_type() == "ACR_SIM_TIME", timeout=30)
    assert w.now_us <= 3600 * 1_000_000 + 2_000_000
    assert time.perf_counter() - t < 30
    assert g.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == mav.MAV_RESULT_ACCEPTED
