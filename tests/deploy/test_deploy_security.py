"""The bridge's own input: with a signing key it drops unsigned, wrong-key and replayed frames
(commands' ACKs, telemetry and leader-link messages alike), keys never print, and random or
mutated frames never break Vehicle.pump."""

from __future__ import annotations

import importlib.util
import random
import socket

import numpy as np
import pytest

from acr_flight.bridge.vehicle import Vehicle
from acr_flight.commands.mission import free_base_port
from acr_flight.config import load_config
from acr_flight.dialect import mavlink_module
from acr_flight.mavlink.signing import SigningKey, load_signing_key, timestamp_now
from acr_sim.fuzz import KINDS
from helpers import KEY, ROOT, write_policy

mav = mavlink_module()


def _sender(key: bytes | None, sysid: int = 1, link_id: int = 0):
    enc = mav.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if key is not None:
        enc.signing.secret_key, enc.signing.sign_outgoing = key, True
        enc.signing.link_id, enc.signing.timestamp = link_id, timestamp_now()
    return enc


def _link(key: bytes | None):
    port = free_base_port(1)
    link = Vehicle("uav_0", f"udpin:127.0.0.1:{port}", load_config(), users=None, signing_key=key, link_id=0)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    return link, sock, ("127.0.0.1", port)


def _frames(enc):
    hb = enc.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 0, 0, mav.MAV_STATE_EMERGENCY).pack(enc)
    emb = enc.acr_leader_embedding_encode(
        step=1,
        values=[1.0] * 32,
        target_system=0,
        target_component=0,
        sender=1,
        layer=1,
        kind=0,
        chunk=0,
        num_chunks=2,
        count=32,
    ).pack(enc)
    return hb, emb


def test_signed_bridge_rejects_unsigned_wrong_key_and_replayed_frames():
    link, sock, addr = _link(KEY)
    try:
        good = _sender(KEY)
        ok_hb = good.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 0, 0, mav.MAV_STATE_ACTIVE).pack(
            good
        )
        sock.sendto(ok_hb, addr)
        for frame in (*_frames(_sender(None)), *_frames(_sender(bytes(32)))):
            sock.sendto(frame, addr)
        hb_signed, emb_signed = _frames(_sender(KEY, link_id=5))
        sock.sendto(hb_signed, addr)
        sock.sendto(emb_signed, addr)
        for _ in range(50):
            link.pump()
        assert link.state.emergency and len(link.inbox.embeddings) == 1  # the signed originals pass
        heartbeats = link.state.heartbeats
        link.inbox.embeddings.clear()
        before = link.link.rejected_signature
        sock.sendto(hb_signed, addr)  # replayed
        sock.sendto(emb_signed, addr)
        for _ in range(50):
            link.pump()
        assert link.state.heartbeats == heartbeats and len(link.inbox.embeddings) == 0
        assert before == 4 and link.link.rejected_signature == 6  # 2 unsigned + 2 wrong key, then 2 replays
    finally:
        sock.close()
        link.close()


def test_keys_come_from_file_or_env_and_never_print(tmp_path, monkeypatch):
    f = tmp_path / "key"
    f.write_text(KEY.hex() + "\n")
    key = load_signing_key(f)
    assert key.secret == KEY and KEY.hex() not in repr(key) and KEY.hex() not in f"{key}"
    monkeypatch.setenv("ACR_SIGNING_KEY", KEY.hex())
    assert load_signing_key(None).secret == KEY
    assert isinstance(key, SigningKey)


def test_fuzzed_frames_never_break_vehicle_link_poll():
    link, sock, addr = _link(None)
    rng = random.Random(7)
    enc = _sender(None)
    valid = [
        *_frames(enc),
        enc.global_position_int_encode(1000, 375000000, 1270000000, 50000, 50000, 0, 0, 0, 0).pack(enc),
        enc.battery_status_encode(0, 0, 0, 2000, [3700] * 10, 100, -1, 3600, 90).pack(enc),
        enc.gps_raw_int_encode(10**6, 3, 375000000, 1270000000, 0, 100, 100, 0, 0, 10).pack(enc),
    ]
    try:
        for n in range(3000):
            f = bytearray(rng.choice(valid))
            if n % 3 == 0:
                f = bytearray(rng.getrandbits(8) for _ in range(rng.randrange(1, 280)))
            elif n % 3 == 1:
                for _ in range(rng.randrange(1, 6)):
                    f[rng.randrange(len(f))] = rng.getrandbits(8)
            else:
                f = f[: rng.randrange(1, len(f))]
            sock.sendto(bytes(f), addr)
            if n % 200 == 0:
                link.pump()
        link.pump()
        heard = link.state.heartbeats
        sock.sendto(valid[0], addr)  # each datagram parses on its own: one copy is enough
        sock.sendto(valid[4], addr)  # a 3D fix, so that
        sock.sendto(valid[2], addr)  # this position counts
        for _ in range(50):
            link.pump()
        assert link.state.sysid == 1 and link.state.heartbeats == heard + 1
        assert link.position_xy() is not None and np.all(np.isfinite(link.position_xy()))
    finally:
        sock.close()
        link.close()


def _bench_fuzz():
    spec = importlib.util.spec_from_file_location("bench_fuzz", ROOT / "bench" / "fuzz.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("target", ["bridge", "sim"])
def test_fuzz_sample_of_bench_fuzz_keeps_both_inputs_working(target):
    """bench/fuzz.py's own harness on 4,000 datagrams (the benchmark sends 100,000)."""
    fuzz = _bench_fuzz()
    r = fuzz.fuzz_bridge(4000, seed=3) if target == "bridge" else fuzz.fuzz_sim(4000, seed=3)
    assert r["sent"] == 4000 and set(r["by_kind"]) == set(KINDS)
    assert r["kept_working"], r
    assert r.get("poll_errors", []) == [] and r.get("handler_errors", 0) == 0, r


@pytest.mark.parametrize("one_port", [False, True], ids=["own-ports", "one-port"])
def test_signed_deploy_flies_and_the_key_never_appears_in_logs_recordings_or_summaries(
    sim_fleet, tmp_path, capsys, one_port
):
    """Also behind one port (URL#SYSID), where each vehicle's frames are signed on its own link id."""
    fleet = sim_fleet("ardupilot", seed=6, signing_key=KEY, episode__num_steps=3, one_port=one_port)
    key_file = tmp_path / "key"
    key_file.write_text(KEY.hex())
    policy = write_policy(tmp_path / "proposed.pt", "proposed", fleet.cfg)
    rc, summary, _ = fleet.deploy(tmp_path / "out", policy, "--signing-key-file", str(key_file))
    logs = capsys.readouterr()
    assert rc == 0 and summary["signed"] and summary["steps"] == 3, summary.get("error")
    outputs = {p.name: p.read_bytes() for p in (tmp_path / "out").iterdir()}
    assert {"summary.json", "mission.rrd", "setpoints.json"} <= set(outputs)
    for name, data in {**outputs, "stdout": logs.out.encode(), "stderr": logs.err.encode()}.items():
        for form in (KEY, KEY.hex().encode(), KEY.hex().upper().encode()):
            assert form not in data, name
