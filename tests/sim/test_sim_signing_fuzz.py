"""MAVLink 2 signing through pymavlink (unsigned, wrong-key and replayed frames ignored and counted)
and a fuzz test."""

from __future__ import annotations

import random
import socket
import time

from acr_flight.dialect import mavlink_module
from acr_flight.mavlink.signing import timestamp_now
from helpers import QUICK_WARMUP

mav = mavlink_module()
KEY = bytes(range(32))


def _signed(conn, key: bytes) -> None:
    conn.mav.signing.secret_key = key
    conn.mav.signing.sign_outgoing = True
    conn.mav.signing.link_id = 3
    conn.mav.signing.timestamp = timestamp_now()


def test_signed_vehicle_accepts_only_fresh_frames_with_its_key(make_world):
    w = make_world("px4", signing_key=KEY.hex(), sim=QUICK_WARMUP)
    w.advance(5.0)  # ready to arm: only the signatures stand in the way
    g = make_world.gcs(w, 0)
    hb = g.wait_until(lambda m: m.get_type() == "HEARTBEAT")[-1]
    assert hb.get_msgbuf()[2] & mav.MAVLINK_IFLAG_SIGNED  # the vehicle signs what it sends
    # Unsigned: ignored and counted (the vehicle stays disarmed).
    g.conn.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    time.sleep(0.3)  # frames are handled in wall time even in lockstep
    assert not w.snapshot(0)["armed"] and w.link_stats(0)["rejected_unsigned"] >= 1
    # Wrong key.
    _signed(g.conn, bytes(32))
    g.conn.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    time.sleep(0.3)
    assert not w.snapshot(0)["armed"] and w.link_stats(0)["rejected_signature"] >= 1
    # The right key: accepted (time control must be signed too, so step() works again).
    _signed(g.conn, KEY)
    g.step(0.5)
    frame = g.conn.mav.command_long_encode(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(
        g.conn.mav
    )
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.sendto(frame, ("127.0.0.1", w.vehicles[0].link.local_port))
    g.step(0.5)
    assert w.snapshot(0)["armed"]
    # Replayed: the same signed arm frame again, after a disarm, does nothing.
    assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mav.MAV_RESULT_ACCEPTED
    sock.sendto(frame, ("127.0.0.1", w.vehicles[0].link.local_port))
    g.step(0.5)
    sock.close()
    assert not w.snapshot(0)["armed"] and w.link_stats(0)["rejected_signature"] >= 2
    # SETUP_SIGNING from the network is refused, even when signed.
    g.conn.mav.setup_signing_send(1, 1, [0] * 32, 0)
    g.step(0.5)
    assert w.link_stats(0)["setup_signing_refused"] == 1
    assert w.vehicles[0].link.key == KEY


def test_fuzzed_frames_never_stop_a_vehicle(make_world):
    w = make_world("px4", sim=QUICK_WARMUP)
    g = make_world.gcs(w, 0)
    g.hello()
    g.wait_ready()
    assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    assert g.command(mav.MAV_CMD_NAV_TAKEOFF, *[float("nan")] * 7) == 0
    rng = random.Random(1234)
    enc = mav.MAVLink(None, srcSystem=200, srcComponent=1)
    valid = [
        enc.command_long_encode(
            1,
            1,
            rng.choice([16, 20, 21, 22, 176, 192, 400, 511, 512, 531]),
            0,
            *[rng.uniform(-1e9, 1e9) for _ in range(7)],
        ).pack(enc)
        for _ in range(50)
    ] + [
        enc.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 30.0, 9).pack(enc),
        enc.mission_count_encode(1, 1, 3, 0).pack(enc),
        enc.set_mode_encode(1, 1, 0xFFFFFFFF).pack(enc),
    ]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    addr = ("127.0.0.1", w.vehicles[0].link.local_port)
    for n in range(3000):
        kind = n % 4
        if kind == 0:
            data = bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 300)))
        elif kind == 1:
            f = bytearray(rng.choice(valid))
            for _ in range(rng.randrange(1, 6)):
                f[rng.randrange(len(f))] = rng.getrandbits(8)
            data = bytes(f)
        elif kind == 2:
            f = rng.choice(valid)
            data = f[: rng.randrange(1, len(f))]
        else:
            f = bytearray(rng.choice(valid))
            f[0] = 0xFD
            f[1] = rng.getrandbits(8)  # a lying length
            data = bytes(f) + bytes(rng.getrandbits(8) for _ in range(rng.randrange(0, 40)))
        sock.sendto(data, addr)
        if n % 500 == 0:
            g.step(0.5)
    sock.close()
    g.step(20)
    assert w._thread is not None and w._thread.is_alive()
    assert w.link_stats(0)["rx_bad"] > 100
    g.conn.mav.param_request_read_send(1, 1, b"MIS_TAKEOFF_ALT", -1)
    assert g.wait_until(lambda m: m.get_type() == "PARAM_VALUE")[-1].param_id == "MIS_TAKEOFF_ALT"
    assert g.last(g.step(1.0), "HEARTBEAT", component=1).autopilot == mav.MAV_AUTOPILOT_PX4
