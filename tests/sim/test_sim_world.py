"""The world: the env's draws for a seed; batteries, malfunctions, faults, noise; a clock per vehicle,
launch pads, no relaying between vehicles, the mesh hub and its briefings; the CLI."""

from __future__ import annotations

import select
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from acr_flight import gnss
from acr_flight.config import load_config
from acr_flight.dialect import connect
from acr_flight.model import MdpParams, draw_failures, sample_layout
from acr_sim import SimError, Simulator
from acr_sim.flavour import ARDUPILOT, PX4, mav
from acr_sim.simulator import BRIEFING_REPEAT_S, resolve_warmup
from helpers import QUICK_WARMUP, decoded


def _recv_all(sock: socket.socket, wait_s: float = 0.3) -> list:
    """Every MAVLink message that reaches ``sock`` within ``wait_s`` (a fresh parser per datagram)."""
    out, end = [], time.monotonic() + wait_s
    sock.settimeout(0.05)
    while time.monotonic() < end:
        try:
            data = sock.recv(65535)
        except TimeoutError:
            continue
        out += [decoded(m) for m in mav.MAVLink(None).parse_buffer(data) or []]
    return out


def _members(world, n: int = 2) -> list[socket.socket]:
    """Mesh members: UDP sockets that join the hub by sending it a heartbeat (once it has them all)."""
    socks = []
    for k in range(n):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        enc = mav.MAVLink(None, srcSystem=200 + k, srcComponent=191)
        sock.sendto(
            enc.heartbeat_encode(mav.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 0).pack(enc), ("127.0.0.1", world.mesh_port)
        )
        socks.append(sock)
    deadline = time.monotonic() + 5
    while world.mesh_stats().get("received", 0) < n and time.monotonic() < deadline:
        time.sleep(0.01)
    for sock in socks:
        _recv_all(sock, 0.05)  # the others' heartbeats
    return socks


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


def test_each_agent_on_its_own_pad_and_clock(make_world):
    w = make_world("px4")
    m, spacing = w.num_agents, w.cfg.sim.pad_spacing_m
    xs = [v.home[0] for v in w.vehicles[:m]]
    assert np.allclose(np.diff(xs), spacing) and np.isclose(np.mean(xs), w.cfg.map.width_m / 2)
    assert [tuple(v.pos[:2]) for v in w.vehicles[:m]] == [v.home for v in w.vehicles[:m]]
    g0, g1 = make_world.gcs(w, 0), make_world.gcs(w, 1)
    g0.step(6.0)
    time.sleep(0.2)  # g1's datagrams of the last advance leave just after g0's
    boot = [g.last(g.drain() + g.heard, "GLOBAL_POSITION_INT").time_boot_ms / 1000 for g in (g0, g1)]
    offsets = [v.boot_offset_s for v in w.vehicles[:2]]
    assert abs(offsets[0] - offsets[1]) > 1.0  # the clocks cannot be compared across vehicles ...
    for b, off in zip(boot, offsets):
        assert abs(b - off - w.now_s) < 0.2  # ... each runs from its own boot offset
    assert g0.last(g0.heard, "ACR_SIM_TIME").time_usec == w.now_us  # lockstep stays in world time


def test_vehicles_relay_nothing_between_their_links(make_world):
    w = make_world("px4")
    g0, g2 = make_world.gcs(w, 0), make_world.gcs(w, 2)
    values = [float(np.float32(i / 7)) for i in range(32)]
    g0.conn.mav.acr_leader_embedding_send(3, values, 3, 1, 0, 0, 0, 0, 2, 32)  # to agent 2
    g0.conn.mav.command_long_send(3, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    heard = g0.step(6.0) + g2.drain()
    assert not [m for m in heard if m.get_type() == "ACR_LEADER_EMBEDDING"]
    assert not w.snapshot(2)["armed"]  # a command for sysid 3 on vehicle 1's link is not routed there
    assert {m.get_srcSystem() for m in heard if m.get_type() == "HEARTBEAT"} <= {1, 3}


def test_mesh_hub_relays_between_members_and_carries_the_briefings(make_world):
    w = make_world("px4", sim={"mesh_loss_pct": 0.0})
    a, b = _members(w)
    try:
        w.advance(BRIEFING_REPEAT_S + 0.1)  # the ground station repeats its briefing to who has joined
        heard = _recv_all(b)
        briefs = [m for m in heard if m.get_type() == "ACR_USER_BRIEFING"]
        assert len({m.user_id for m in briefs}) == w.cfg.users.num_users and briefs[0].get_srcSystem() == 250
        latest = {m.user_id: (m.x_m, m.y_m) for m in briefs}
        assert np.allclose([latest[u] for u in range(w.cfg.users.num_users)], w.users_xy, atol=1e-3)
        uavs = [m for m in heard if m.get_type() == "ACR_UAV_BRIEFING"]
        assert {m.uav_index for m in uavs} == set(range(w.p.num_non_agents))
        enc = mav.MAVLink(None, srcSystem=1, srcComponent=191)
        a.sendto(
            enc.acr_leader_embedding_encode(1, [0.5] * 32, 2, 0, 0, 1, 0, 0, 2, 32).pack(enc),
            ("127.0.0.1", w.mesh_port),
        )
        got = [m for m in _recv_all(b) if m.get_type() == "ACR_LEADER_EMBEDDING"]
        assert len(got) == 1 and got[0].values == [0.5] * 32
        assert not [m for m in _recv_all(a, 0.1) if m.get_type() == "ACR_LEADER_EMBEDDING"]  # not echoed
        g = make_world.gcs(w, 0)
        assert not [m for m in g.step(BRIEFING_REPEAT_S + 1) if m.get_type().endswith("_BRIEFING")]
    finally:
        a.close()
        b.close()


def test_mesh_loss(make_world):
    w = make_world("px4", sim={"mesh_loss_pct": 50.0})
    a, b = _members(w)
    try:
        enc = mav.MAVLink(None, srcSystem=1, srcComponent=191)
        for n in range(200):
            a.sendto(
                enc.acr_agent_state_encode(n, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0).pack(enc), ("127.0.0.1", w.mesh_port)
            )
            if n % 50 == 49:
                time.sleep(0.02)  # within the loopback socket's buffer
        got = [m for m in _recv_all(b, 1.0) if m.get_type() == "ACR_AGENT_STATE"]
        assert 60 < len(got) < 140
        assert w.link_stats(0).get("tx_dropped", 0) == 0  # the vehicles' own links are untouched
    finally:
        a.close()
        b.close()


def test_malfunctioning_non_agent_goes_silent(make_world):
    """Nothing at all on its link once it malfunctions, the world's clock included (a bridge in
    lockstep finds it lost by that); the world is stepped through an agent's link."""
    w = make_world("px4", fleet__non_agent_failure_prob=1.0)
    clock = make_world.gcs(w, 0)
    g = make_world.gcs(w, w.num_agents)  # listens on the first non-agent's port
    sysid = w.num_agents + 1

    def heard_after(seconds: float) -> list:
        clock.step(seconds, dt=5.0)
        time.sleep(0.2)  # the same advance's datagrams on the other link
        return g.drain()

    assert g.last(heard_after(2.0), "HEARTBEAT", component=1).get_srcSystem() == sysid
    after = [m for m in heard_after(65.0) if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1]
    assert w.vehicles[w.num_agents].failed == "malfunction"
    assert len(after) <= 12  # the heartbeats of the first minute only
    assert not [m for m in heard_after(5.0) if m.get_type() in ("HEARTBEAT", "ACR_USER_DETECTION", "ACR_SIM_TIME")]


def test_empty_battery_falls_and_fails(make_world):
    w = make_world("px4", energy__battery_wh=0.5, energy__reserve_wh=0.5)  # a 1 Wh pack
    v = w.vehicles[w.num_agents]  # a hovering non-agent
    w.advance(45.0)  # about 27 s of hover, then a 50 m fall
    assert v.failed == "battery" and w.snapshot(v.index)["alt_m"] == 0.0
    assert not w.snapshot(v.index)["armed"]


@pytest.mark.parametrize("flavour", [ARDUPILOT, PX4])
def test_battery_reports_like_an_analog_monitor(make_world, flavour):
    w = make_world(flavour.name, sim=QUICK_WARMUP)
    g = make_world.gcs(w, 0)
    g.hello()
    g.wait_ready()
    g.set_mode(flavour.hold_mode)
    assert g.arm() == 0
    assert (
        g.command(mav.MAV_CMD_NAV_TAKEOFF, *[float("nan")] * 6, 20.0 + (w.origin.alt_m if flavour is PX4 else 0)) == 0
    )
    g.step(60.0)
    b = g.last(g.step(2.0), "BATTERY_STATUS")
    used_wh = w.fleet.capacity_wh - w.snapshot(0)["energy_wh"]
    assert b.voltages[0] == int(flavour.battery_volts * 1000)
    assert b.energy_consumed == pytest.approx(used_wh * 36, abs=1)  # hJ
    assert b.current_consumed == pytest.approx(used_wh / flavour.battery_volts * 1000, abs=1)  # mAh
    g.conn.mav.param_request_read_send(1, 1, flavour.capacity_param.encode(), -1)
    capacity = g.wait_until(lambda m: m.get_type() == "PARAM_VALUE")[-1].param_value
    assert capacity == pytest.approx(w.fleet.capacity_wh / flavour.battery_volts * 1000, abs=1)
    assert b.battery_remaining == round(100 * (1 - b.current_consumed / capacity))
    g.conn.mav.param_set_send(1, 1, flavour.capacity_param.encode(), capacity / 2, mav.MAV_PARAM_TYPE_REAL32)
    b2 = g.last(g.step(2.0), "BATTERY_STATUS")
    assert b2.battery_remaining == round(100 * (1 - b2.current_consumed / (capacity / 2)))  # from the parameter


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_gps_fix_loss(make_world, autopilot):
    """No fix from 8 s on: fix_type 0-1, arming refused; ArduPilot reports a stale position with its
    EKF in constant-position mode, PX4 no position at all."""
    w = make_world(autopilot, sim=QUICK_WARMUP | {"gps_fix_losses": [{"vehicle": 0, "at_s": 8.0}]})
    g = make_world.gcs(w, 0)
    g.hello()
    g.wait_ready()
    g.set_mode("GUIDED" if autopilot == "ardupilot" else "LOITER")
    assert (
        g.arm() == 0
        and g.command(mav.MAV_CMD_NAV_TAKEOFF, *[float("nan")] * 6, 10 + w.origin.alt_m * (autopilot == "px4")) == 0
    )
    g.step(12.0)
    msgs = g.step(5.0)
    assert g.last(msgs, "GPS_RAW_INT").fix_type < 3
    positions = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
    if autopilot == "px4":
        assert positions == []
    else:
        assert len({(m.lat, m.lon, m.relative_alt) for m in positions}) == 1  # stale
        assert g.last(msgs, "EKF_STATUS_REPORT").flags & 0x80
    g.command(mav.MAV_CMD_NAV_LAND)
    g.step(30.0)
    assert not w.snapshot(0)["armed"] and g.arm() != mav.MAV_RESULT_ACCEPTED


def test_ardupilot_world_sends_its_own_messages_only_when_asked(make_world):
    """Camera status and sim time in the ArduPilot world: only once requested (SET_MESSAGE_INTERVAL to
    the camera component; ACR_SIM_CONTROL on that link)."""
    w = make_world("ardupilot")
    g0, g1 = make_world.gcs(w, 0), make_world.gcs(w, 1)
    msgs = g0.step(3.0) + g1.drain()
    assert "ACR_CAMERA_STATUS" not in {m.get_type() for m in msgs}
    assert not [m for m in g1.drain() if m.get_type() == "ACR_SIM_TIME"]  # g1 never asked for time
    cam = mav.MAV_COMP_ID_CAMERA
    assert (
        g0.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ACR_CAMERA_STATUS, 1e6, target_component=cam)
        == 0
    )
    assert g0.last(g0.step(2.0), "ACR_CAMERA_STATUS").get_srcComponent() == cam
    assert g0.command(mav.MAV_CMD_SET_CAMERA_ZOOM, mav.ZOOM_TYPE_STEP, 1) == mav.MAV_RESULT_UNSUPPORTED  # autopilot
    assert g1.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ACR_SIM_TIME, 1e6) == 0
    g0.step(1.0)
    assert [m for m in g1.drain() if m.get_type() == "ACR_SIM_TIME"]  # asked for: it comes


def test_a_vehicle_without_a_camera(make_world):
    w = make_world("ardupilot", sim={"camera": False})
    g = make_world.gcs(w, 0)
    heard = g.step(3.0)
    assert {m.get_srcComponent() for m in heard if m.get_type() == "HEARTBEAT"} == {1}
    cam = mav.MAV_COMP_ID_CAMERA
    assert g.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_CAMERA_INFORMATION, ack_from=1) == 0
    assert "CAMERA_INFORMATION" not in {m.get_type() for m in g.step(2.0)}  # ArduPilot ACKs, sends nothing
    assert g.no_ack(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_CAMERA_INFORMATION, target_component=cam)


def test_warm_up_keys_keep_their_order():
    sim = load_config(sim={"ekf_ready_after_s": 4.0}).sim
    assert resolve_warmup(ARDUPILOT, sim) == type(ARDUPILOT.warmup)(4.0, 4.0, 4.0)  # defaults moved below
    sim = load_config(sim={"gps_fix_after_s": 30.0}).sim
    w = resolve_warmup(ARDUPILOT, sim)
    assert (w.gps_fix_s, w.home_s, w.ready_s) == (30.0, 30.0, 40.0)
    with pytest.raises(SimError, match="in order"):
        resolve_warmup(PX4, load_config(sim={"gps_fix_after_s": 9.0, "ekf_ready_after_s": 3.0}).sim)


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
    offset_ms = w.vehicles[0].boot_offset_s * 1000
    late = [m for m in g.drain() if m.get_type() == "GLOBAL_POSITION_INT" and m.time_boot_ms - offset_ms > 10_050]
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
    pos = [m for m in g.step(8.0, dt=0.1) if m.get_type() == "LOCAL_POSITION_NED"]
    xs = np.array([m.x for m in pos])
    assert len(xs) > 20 and 1.0 < xs.std() < 6.0


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_gps_raw_int_reports_the_noise_it_adds(make_world, autopilot):
    """h_acc = v_acc = the GPS sigma, eph = epv the DOP the bridge reads back as it (``acr_flight.gnss``);
    before the fix nothing usable (eph / epv unknown), so no bridge sizes a tolerance from it."""
    w = make_world(autopilot, sim={"gps_noise_sigma_m": 3.0})  # fixed at 2 s (PX4), 10 s (ArduPilot)
    g = make_world.gcs(w, 0)
    g.hello()
    before = [m for m in g.step(0.5) if m.get_type() == "GPS_RAW_INT" and m.fix_type < 3]
    assert before and {(m.eph, m.epv) for m in before} == {(65535, 65535)}
    g.wait_ready()
    fixed = [m for m in g.step(3.0) if m.get_type() == "GPS_RAW_INT"]
    assert fixed and {(m.h_acc, m.v_acc, m.eph, m.epv) for m in fixed} == {(3000, 3000, 60, 60)}
    assert gnss.sigma_from_dop_m(fixed[-1].eph) == 3.0


@pytest.mark.slow
def test_cli_errors_and_clean_stop(base_port_for):
    base = base_port_for(load_config().num_uavs)
    cmd = [sys.executable, "-m", "acr_flight.cli", "sim", "--base-port", str(base), "--lockstep"]
    bad = subprocess.run(cmd + ["--signing-key", "xyz"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "signing key" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    for busy_port in (base + 1000 + 2, base + 2000):  # a vehicle's own port, the mesh hub's
        blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        blocker.bind(("127.0.0.1", busy_port))
        try:
            busy = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        finally:
            blocker.close()
        assert busy.returncode == 2 and "in use" in busy.stderr and str(busy_port) in busy.stderr
    proc = subprocess.Popen(cmd + ["--autopilot", "ardupilot"], stdout=subprocess.PIPE, text=True)
    try:
        lines = [proc.stdout.readline() for _ in range(9)]
        assert "ardupilot" in lines[0] and str(base) in lines[0]
        assert f"mesh hub on 127.0.0.1:{base + 2000}" in lines[7]
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(10) == 0
    finally:
        proc.kill()
    again = Simulator(base_port=base)  # every socket was closed
    again.close()


@pytest.mark.slow
def test_one_lockstep_request_advances_at_most_an_hour(make_world):
    """A corrupt or hostile ACR_SIM_CONTROL asking for years must not hold the world."""
    w = make_world("px4")
    g = make_world.gcs(w, 0)
    g.conn.mav.acr_sim_control_send(2**63, 0, 0)
    g.wait_until(lambda m: m.get_type() == "ACR_SIM_TIME", timeout=300)  # an hour of sim time, on a loaded host
    assert 3600 * 1_000_000 <= w.now_us <= 3600 * 1_000_000 + 2_000_000
    assert g.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == mav.MAV_RESULT_ACCEPTED


def test_cli_one_port_sends_every_vehicle_to_one_port_told_apart_by_system_id(base_port_for):
    """`acr sim --one-port`: each vehicle says it sends to P, and on one socket bound there every
    system id 1..N speaks, each from its own port (as PX4 SITL instances 10 and above on 14549)."""
    n = load_config().num_uavs
    base = base_port_for(n)
    cmd = [sys.executable, "-m", "acr_flight.cli", "sim", "--base-port", str(base), "--one-port", "--speedup", "5"]
    conn = connect(f"udpin:127.0.0.1:{base}")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    try:
        lines = [proc.stdout.readline() for _ in range(n)]
        assert all(f"sends to 127.0.0.1:{base} from 127.0.0.1:{base + 1000 + i}" in ln for i, ln in enumerate(lines))
        senders: dict[int, set] = {}
        deadline = time.monotonic() + 30
        while len(senders) < n and time.monotonic() < deadline:
            data, addr = conn.port.recvfrom(65535) if _readable(conn.port) else (b"", None)
            for msg in mav.MAVLink(None).parse_buffer(data) or []:
                if msg.get_type() == "HEARTBEAT":
                    senders.setdefault(msg.get_srcSystem(), set()).add(addr[1])
        assert senders == {i + 1: {base + 1000 + i} for i in range(n)}, senders
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        finally:
            proc.kill()
            conn.close()


def _readable(sock, timeout_s: float = 0.1) -> bool:
    return bool(select.select([sock], [], [], timeout_s)[0])


@pytest.mark.parametrize("source", ["file", "env"])
def test_acr_sim_signs_with_a_key_from_a_file_or_the_environment(base_port_for, tmp_path, source):
    """The key never needs the command line (where ``ps`` shows it): ``--signing-key-file`` or
    ``$ACR_SIGNING_KEY``; every frame the vehicles send is then signed. A bad key is one line, exit 2."""
    import os

    from acr_flight.mavlink.signing import KEY_ENV

    base = base_port_for(load_config().num_uavs)
    cmd = [sys.executable, "-m", "acr_flight.cli", "sim", "--base-port", str(base), "--speedup", "5"]
    env = {k: v for k, v in os.environ.items() if k != KEY_ENV}
    key_file = tmp_path / "key"
    if source == "file":
        key_file.write_text("zz" * 32)
        args, bad_env = [*cmd, "--signing-key-file", str(key_file)], env
    else:
        args, bad_env = cmd, {**env, KEY_ENV: "zz" * 32}
    bad = subprocess.run(args, capture_output=True, text=True, timeout=60, env=bad_env)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
    assert (str(key_file) if source == "file" else f"${KEY_ENV}") in bad.stderr and "zz" not in bad.stderr
    good_env = {**env, KEY_ENV: "ab" * 32} if source == "env" else env
    key_file.write_text("ab" * 32)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", base))
    sock.settimeout(20)
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=good_env)
    try:
        data, _ = sock.recvfrom(65535)
        assert data[0] == 0xFD and data[2] & 0x01, "an unsigned frame"  # MAVLink 2, MAVLINK_IFLAG_SIGNED
    finally:
        proc.terminate()
        proc.wait(timeout=30)
        sock.close()


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_each_component_numbers_its_frames_one_by_one(make_world, autopilot):
    """As the real stacks do: clients (pymavlink, MAVProxy, QGroundControl) count each gap in a
    sender's sequence numbers as frames lost, so a sender that never advanced them would look lossy."""
    w = make_world(autopilot)
    heard = make_world.gcs(w).step(5.0)
    seqs: dict[tuple[int, int], list[int]] = {}
    for m in heard:
        seqs.setdefault((m.get_srcSystem(), m.get_srcComponent()), []).append(m.get_seq())
    assert len(seqs[(1, 1)]) >= 10, seqs.keys()
    for sender, numbers in seqs.items():
        assert all(b == (a + 1) % 256 for a, b in zip(numbers, numbers[1:])), (sender, numbers[:20])
