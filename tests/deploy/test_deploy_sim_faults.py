"""The radio mesh the leader link travels on (a hub that relays; members that reject unsigned,
wrong-key and replayed frames; loss on the copies alone), and the simulator's behaviours the
deploy tests rely on: a GPS fix loss, and a DO_CHANGE_SPEED that sticks across later setpoints,
as on PX4 and ArduPilot."""

from __future__ import annotations

import socket
import time

import pytest

from acr_flight.bridge.mesh import MeshHub, MeshLink
from acr_flight.dialect import mavlink_module
from acr_flight.mavlink.signing import timestamp_now
from helpers import KEY, QUICK_WARMUP

mav = mavlink_module()


def _encoder(key: bytes | None, sysid: int = 1):
    enc = mav.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if key is not None:
        enc.signing.secret_key, enc.signing.sign_outgoing = key, True
        enc.signing.link_id, enc.signing.timestamp = 0, timestamp_now()
    return enc


def _embedding(enc, target_sysid: int) -> bytes:
    return bytes(enc.acr_leader_embedding_encode(1, [0.5] * 32, target_sysid, 0, 0, 1, 0, 0, 2, 32).pack(enc))


def _member(hub: MeshHub, sysid: int, key: bytes | None, link_id: int) -> MeshLink:
    return MeshLink(hub.url, sysid, None, 60.0, signing_key=key, link_id=link_id)


def _pump_until(links, done, timeout_s: float = 3.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not done() and time.monotonic() < deadline:
        for link in links:
            link.pump()
        time.sleep(0.005)


def test_signed_mesh_members_take_only_signed_fresh_leader_link_frames():
    """The hub relays bytes untouched; each member's link checks signatures itself, so unsigned,
    wrong-key and replayed chunks die at the receiver."""
    with MeshHub() as hub:
        receiver = _member(hub, 1, KEY, 0)
        sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            _pump_until([receiver], lambda: len(hub.members) >= 1)
            good = _embedding(_encoder(KEY, sysid=2), target_sysid=1)
            for frame in (_embedding(_encoder(None), 1), _embedding(_encoder(bytes(32)), 1), good, good):
                sender.sendto(frame, (hub.host, hub.port))  # unsigned, wrong key, signed, the signed one replayed
            _pump_until([receiver], lambda: receiver.link.rejected_signature >= 3)
            assert len(receiver.inbox.embeddings) == 1 and receiver.link.rejected_signature == 3
            assert hub.stats["relayed"] >= 4
        finally:
            sender.close()
            receiver.close()


def test_mesh_hub_loss_drops_copies_only():
    with MeshHub(loss_pct=50.0, seed=3) as hub:
        a, b = _member(hub, 1, None, 0), _member(hub, 2, None, 1)
        try:
            _pump_until([a, b], lambda: len(hub.members) >= 2)
            relayed0 = hub.stats["relayed"] + hub.stats["dropped"]
            for n in range(400):
                a.mav.send(a.mav.acr_leader_embedding_encode(1, [0.5] * 32, 2, 0, 0, 1, 0, 0, 2, 32))
                if n % 50 == 49:
                    b.pump()
                    time.sleep(0.01)  # within the loopback socket's buffer
            _pump_until([b], lambda: hub.stats["relayed"] + hub.stats["dropped"] >= relayed0 + 400)
            b.pump()
            assert 140 < hub.stats["dropped"] < 260, dict(hub.stats)
            assert len(b.inbox.embeddings) + hub.stats["dropped"] >= 400 - 5  # copies lost only at the hub
        finally:
            a.close()
            b.close()


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_commanded_speed_sticks_across_later_setpoints(sim_fleet, autopilot):
    fleet = sim_fleet(autopilot, **{f"sim__{k}": v for k, v in QUICK_WARMUP.items()})
    w, v = fleet.world, fleet.world.vehicles[0]
    w.advance(QUICK_WARMUP["ekf_ready_after_s"] + 0.5)  # both stacks refuse to arm before their EKF is ready
    w.call(lambda: (v.set_mode("GUIDED" if autopilot == "ardupilot" else "LOITER"), v.arm(), v.takeoff(20.0)))
    w.advance(15.0)
    x, y, z = v.pos
    # ArduPilot starts a series of setpoints after take-off at WPNAV_SPEED and loses a speed
    # commanded before the first (flavour.speed_resets_on_first_setpoint): the bridge sends its
    # speed after each setpoint, so the test does too
    w.call(v.reposition, x + 100.0, y, z, None, True)
    assert w.call(v.guidance.set_speed, 2.0) == mav.MAV_RESULT_ACCEPTED
    w.call(v.reposition, x + 200.0, y, z, None, True)  # no speed of its own: the commanded one holds
    w.advance(20.0)
    assert w.snapshot(0)["speed_mps"] == pytest.approx(2.0, abs=0.05)
    w.call(v.guidance.set_speed, -1.0)  # -1: no change
    w.call(v.reposition, x + 400.0, y, z, None, True)
    w.advance(5.0)
    assert w.snapshot(0)["speed_mps"] == pytest.approx(2.0, abs=0.05)
    w.call(v.guidance.set_speed, -2.0)  # -2: back to the default
    w.advance(10.0)
    assert w.snapshot(0)["speed_mps"] == pytest.approx(v.param_si("cruise_mps"), abs=0.05)
