"""Fuzz the two MAVLink inputs of issue 7 with random and mutated frames (sim/fuzz.py's four kinds):

    python bench/fuzz.py [COUNT]        # default 100,000 datagrams against each

- the bridge: Vehicle.pump on a udpin link, then a valid HEARTBEAT and COMMAND_ACK must
  still be heard;
- the simulator: one vehicle of an in-process Simulator (PX4 flavour, real-time clock, so a random
  ACR_SIM_CONTROL only asks the time), then the vehicle must still ACK a command and the world's
  thread must still run.

Prints what was sent, what each side parsed and rejected, and whether it kept working; exits 1
if either did not. The test suite runs the same functions on a small sample.
"""

from __future__ import annotations

import math
import random
import socket
import sys
import time
from collections import Counter

import numpy as np

from acr_flight.bridge.vehicle import Vehicle
from acr_flight.config import load_config
from acr_flight.launch import free_base_port
from acr_sim import Simulator
from acr_sim.fuzz import datagrams, mav

#: Datagrams sent between two drains, so the loopback socket buffer never overflows.
BATCH = 100


def _valid_frames(enc) -> list[bytes]:
    """Frames both inputs expect: telemetry, a leader-link chunk, and commands."""
    return [
        bytes(m.pack(enc))
        for m in (
            enc.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 0, 0, mav.MAV_STATE_ACTIVE),
            enc.acr_leader_embedding_encode(1, [1.0] * 32, 0, 0, 1, 1, 0, 0, 2, 32),
            enc.global_position_int_encode(1000, 375000000, 1270000000, 50000, 50000, 0, 0, 0, 0),
            enc.battery_status_encode(0, 0, 0, 2000, [3700] * 10, 100, -1, 3600, 90),
            enc.gps_raw_int_encode(10**6, 3, 375000000, 1270000000, 0, 100, 100, 0, 0, 10),
            enc.command_long_encode(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
            enc.set_position_target_global_int_encode(
                0,
                1,
                1,
                mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                0b110111111000,
                375000000,
                1270000000,
                50.0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
            ),
        )
    ]


def fuzz_bridge(count: int, seed: int = 0) -> dict:
    """``count`` fuzzed datagrams into a Vehicle; then it must hear a valid HEARTBEAT, a COMMAND_ACK
    for a command it has on its way, and a position."""
    port = free_base_port(1)
    link = Vehicle("uav_0", f"udpin:127.0.0.1:{port}", load_config(), users=None)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    enc = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    rng, sent, handled, poll_errors = random.Random(seed), Counter(), 0, []
    t0 = time.monotonic()
    try:
        for n, (kind, data) in enumerate(datagrams(rng, _valid_frames(enc), count, enc)):
            sock.sendto(data, ("127.0.0.1", port))
            sent[kind] += 1
            if n % BATCH == BATCH - 1:
                try:
                    handled += link.pump()
                except Exception as e:  # the finding this bench exists for
                    poll_errors.append(repr(e))
        handled += link.pump()
        heard = link.state.heartbeats
        valid = _valid_frames(enc)
        for frame in (valid[0], valid[4], valid[2]):  # a heartbeat, a fix, a position
            sock.sendto(frame, ("127.0.0.1", port))
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and link.state.heartbeats <= heard:
            link.pump()
            time.sleep(0.001)
        land = link.commander.command_long(mav.MAV_CMD_NAV_LAND) if link.state.sysid is not None else None
        sock.sendto(
            bytes(enc.command_ack_encode(mav.MAV_CMD_NAV_LAND, mav.MAV_RESULT_IN_PROGRESS, 0, 0, 0, 0).pack(enc)),
            ("127.0.0.1", port),
        )
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and land is not None and not land.done:
            link.pump()
            time.sleep(0.001)
        xy = link.position_xy()
        working = (
            link.state.heartbeats > heard
            and land is not None
            and land.result == mav.MAV_RESULT_IN_PROGRESS
            and not poll_errors
            and xy is not None
            and bool(np.all(np.isfinite(xy)))
        )
        return {
            "sent": sum(sent.values()),
            "by_kind": dict(sent),
            "messages_handled": handled,
            "rejected_malformed": link.link.rejected_malformed,
            "poll_errors": poll_errors,
            "kept_working": working,
            "wall_s": time.monotonic() - t0,
        }
    finally:
        sock.close()
        link.close()


def fuzz_sim(count: int, seed: int = 0, autopilot: str = "px4") -> dict:
    """``count`` fuzzed datagrams into vehicle 0 of a Simulator; then it must still ACK a command."""
    cfg = load_config(episode__num_steps=3)
    base = free_base_port(cfg.fleet.num_agents + cfg.fleet.num_non_agents)
    world = Simulator(cfg, autopilot=autopilot, base_port=base, seed=seed).start()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)
    target = ("127.0.0.1", world.local_base_port)
    enc = mav.MAVLink(None, srcSystem=245, srcComponent=mav.MAV_COMP_ID_ONBOARD_COMPUTER)
    rng, sent = random.Random(seed), Counter()
    t0 = time.monotonic()
    try:
        for n, (kind, data) in enumerate(datagrams(rng, _valid_frames(enc), count, enc, target_sysid=1)):
            sock.sendto(data, target)
            sent[kind] += 1
            if n % BATCH == BATCH - 1:
                time.sleep(0.0005)  # let the world's thread drain its socket
        acked = _acks(world, sock, target, enc)
        stats = world.link_stats(0)
        state = world.snapshot(0)
        finite = all(math.isfinite(state[k]) for k in ("x_m", "y_m", "alt_m", "energy_wh"))
        alive = world._thread is not None and world._thread.is_alive()
        return {
            "sent": sum(sent.values()),
            "by_kind": dict(sent),
            "accepted_frames": stats.get("rx_frames", 0),
            "rejected_bad": stats.get("rx_bad", 0),
            "handler_errors": stats.get("handler_errors", 0),
            "vehicle_state": {k: state[k] for k in ("mode", "armed", "failed")},
            "kept_working": acked and alive and finite,
            "wall_s": time.monotonic() - t0,
        }
    finally:
        sock.close()
        world.stop()


def _acks(world, sock, target, enc, tries: int = 20) -> bool:
    """Whether the vehicle still answers REQUEST_MESSAGE(HEARTBEAT) with an ACCEPTED COMMAND_ACK."""
    rx = mav.MAVLink(None)
    req = bytes(
        enc.command_long_encode(
            1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, mav.MAVLINK_MSG_ID_HEARTBEAT, 0, 0, 0, 0, 0, 0
        ).pack(enc)
    )
    for _ in range(tries):
        sock.sendto(req, target)
        deadline = time.monotonic() + 0.2
        while time.monotonic() < deadline:
            try:
                data = sock.recv(65535)
            except TimeoutError:
                continue
            rx.buf, rx.buf_index, rx.expected_length = bytearray(), 0, mav.HEADER_LEN_V1 + 2
            for m in rx.parse_buffer(data) or []:
                if (
                    m.get_type() == "COMMAND_ACK"
                    and m.command == mav.MAV_CMD_REQUEST_MESSAGE
                    and m.result == mav.MAV_RESULT_ACCEPTED
                ):
                    return True
    return False


def main() -> int:
    count = int(sys.argv[1]) if len(sys.argv) > 1 else 100_000
    results = {"bridge (VehicleLink.poll)": fuzz_bridge(count), "simulator (vehicle 0, px4)": fuzz_sim(count)}
    for name, r in results.items():
        print(f"{name}: {r['sent']} datagrams {r['by_kind']} in {r['wall_s']:.1f} s")
        for k, v in r.items():
            if k not in ("sent", "by_kind", "wall_s"):
                print(f"    {k}: {v}")
    ok = all(r["kept_working"] for r in results.values())
    print("both kept working" if ok else "FAILED: an input stopped working")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
