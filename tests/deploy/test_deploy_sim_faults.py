"""The simulator's fault knobs and behaviours issue 7's tests rely on: a leader-link relay that
rejects unsigned, wrong-key and replayed frames; loss on the mesh alone; a GPS fix loss; and a
DO_CHANGE_SPEED that sticks across later setpoints, as on PX4 and ArduPilot."""

from __future__ import annotations

import socket
import time

import pytest

from acr_flight.dialect import mavlink_module
from acr_sim.mavlink_link import signing_timestamp_now
from acr_sim.telemetry import gps_raw_int
from helpers import KEY

mav = mavlink_module()


def _encoder(key: bytes | None, sysid: int = 1):
    enc = mav.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if key is not None:
        enc.signing.secret_key, enc.signing.sign_outgoing = key, True
        enc.signing.link_id, enc.signing.timestamp = 0, signing_timestamp_now()
    return enc


def _embedding(enc, target_sysid: int) -> bytes:
    return bytes(enc.acr_leader_embedding_encode(1, [0.5] * 32, target_sysid, 0, 0, 1, 0, 0, 2, 32).pack(enc))


def _received_embeddings(sock: socket.socket) -> int:
    rx, n = mav.MAVLink(None), 0  # no key: signatures are the sender's business here, not checked
    while True:
        try:
            data = sock.recv(65535)
        except (BlockingIOError, TimeoutError):
            return n
        rx.buf, rx.buf_index, rx.expected_length = bytearray(), 0, mav.HEADER_LEN_V1 + 2
        n += sum(m.get_type() == "ACR_LEADER_EMBEDDING" for m in rx.parse_buffer(data) or [])


def _settled_stats(world, done, timeout_s: float = 3.0) -> dict:
    """Vehicle 0's link counters once ``done(stats)`` holds (the world's thread reads the socket)."""
    deadline = time.monotonic() + timeout_s
    while not done(stats := world.link_stats(0)) and time.monotonic() < deadline:
        time.sleep(0.01)
    return stats


@pytest.fixture
def agent1_port(sim_fleet):
    """A lockstep world with signing, and a socket standing in for agent 1's bridge (its base port)."""
    fleet = sim_fleet("px4", signing_key=KEY)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", fleet.base + 1))
    sock.settimeout(0.3)
    yield fleet, sock
    sock.close()


def test_signed_sim_relays_only_signed_fresh_leader_link_frames(agent1_port):
    fleet, sock = agent1_port
    to_agent0 = ("127.0.0.1", fleet.world.local_base_port)
    good = _embedding(_encoder(KEY), target_sysid=2)
    for frame in (_embedding(_encoder(None), 2), _embedding(_encoder(bytes(32)), 2), good, good):
        sock.sendto(frame, to_agent0)  # unsigned, wrong key, signed, the signed one replayed
    stats = _settled_stats(
        fleet.world,
        lambda s: (
            s.get("rx_frames", 0)
            + sum(s.get(k, 0) for k in ("rejected_unsigned", "rejected_bad_signature", "rejected_replay"))
            >= 4
        ),
    )
    assert (stats["rejected_unsigned"], stats["rejected_bad_signature"], stats["rejected_replay"]) == (1, 1, 1)
    assert stats["relayed"] == 1
    assert _received_embeddings(sock) == 1


def test_mesh_loss_drops_relayed_frames_only(sim_fleet):
    fleet = sim_fleet("px4", sim__mesh_loss_pct=50.0)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        enc = _encoder(None)
        for n in range(400):
            sock.sendto(_embedding(enc, 2), ("127.0.0.1", fleet.world.local_base_port))
            if n % 50 == 49:
                time.sleep(0.01)  # within the loopback socket's buffer
        stats = _settled_stats(fleet.world, lambda s: s.get("relayed", 0) + s.get("mesh_dropped", 0) >= 400)
        assert stats["relayed"] + stats["mesh_dropped"] == 400 and 140 < stats["mesh_dropped"] < 260, stats
        assert stats.get("tx_dropped", 0) == 0  # the vehicle's own telemetry is untouched
    finally:
        sock.close()


def test_gps_fix_loss_reports_no_fix_and_refuses_to_arm(sim_fleet):
    fleet = sim_fleet("ardupilot", sim__gps_fix_losses=[{"vehicle": 1, "at_s": 2.0}])
    v0, v1 = fleet.world.vehicles[:2]
    fleet.world.advance(1.0)
    assert v1.gps_fix
    fleet.world.advance(2.0)
    assert not v1.gps_fix and "gps fix lost" in v1.events and v0.gps_fix
    assert fleet.world.call(gps_raw_int, v1).fix_type == mav.GPS_FIX_TYPE_NO_FIX
    assert fleet.world.call(gps_raw_int, v0).fix_type == mav.GPS_FIX_TYPE_3D_FIX
    assert fleet.world.call(lambda: (v1.set_mode("GUIDED"), v1.arm())[1]) == mav.MAV_RESULT_DENIED
    assert fleet.world.call(lambda: (v0.set_mode("GUIDED"), v0.arm())[1]) == mav.MAV_RESULT_ACCEPTED


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_commanded_speed_sticks_across_later_setpoints(sim_fleet, autopilot):
    fleet = sim_fleet(autopilot)
    w, v = fleet.world, fleet.world.vehicles[0]
    w.call(lambda: (v.set_mode("GUIDED" if autopilot == "ardupilot" else "LOITER"), v.arm(), v.takeoff(20.0)))
    w.advance(15.0)
    assert w.call(v.set_speed, 2.0) == mav.MAV_RESULT_ACCEPTED
    x, y, z = v.pos
    w.call(v.reposition, x + 200.0, y, z, None, True)  # no speed of its own: the commanded one holds
    w.advance(20.0)
    assert w.snapshot(0)["speed_mps"] == pytest.approx(2.0, abs=0.05)
    w.call(v.set_speed, -1.0)  # -1: no change
    w.call(v.reposition, x + 400.0, y, z, None, True)
    w.advance(5.0)
    assert w.snapshot(0)["speed_mps"] == pytest.approx(2.0, abs=0.05)
    w.call(v.set_speed, -2.0)  # -2: back to the default
    w.advance(10.0)
    assert w.snapshot(0)["speed_mps"] == pytest.approx(v.param_si("cruise_mps"), abs=0.05)
