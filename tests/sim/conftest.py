"""Fixtures: a simulated world on free loopback ports and a pymavlink ground station for it."""

from __future__ import annotations

import time

import pytest

from acr_flight.config import load_config
from acr_flight.dialect import connect, mavlink_module
from acr_flight.launch import free_base_port
from acr_sim import Simulator

mav = mavlink_module()


class Gcs:
    """A pymavlink ground station on vehicle i's port (udpin), with lockstep helpers."""

    def __init__(self, world: Simulator, i: int = 0, sysid: int = 255, **kw):
        self.world = world
        self.i = i
        self.conn = connect(f"udpin:127.0.0.1:{world.base_port + i}", source_system=sysid, source_component=190, **kw)
        self.target = i + 1
        self.wait_until(lambda m: m.get_type() == "HEARTBEAT")

    def close(self) -> None:
        self.conn.close()

    def drain(self) -> list:
        out = []
        while (m := self.conn.recv_match(blocking=False)) is not None:
            out.append(m)
        return out

    def step(self, seconds: float, dt: float = 0.5) -> list:
        """Advance lockstep sim time over the wire in dt chunks; returns everything heard."""
        out = []
        end_us = self.world.now_us + int(seconds * 1e6)
        while self.world.now_us < end_us:
            target = min(end_us, self.world.now_us + int(dt * 1e6))
            self.conn.mav.acr_sim_control_send(target, 0, 0)
            out += self.wait_until(lambda m, target=target: m.get_type() == "ACR_SIM_TIME" and m.time_usec >= target)
        return out

    def wait_until(self, cond, timeout: float = 5.0) -> list:
        """Read until cond(message); everything read is returned and kept in ``self.heard``."""
        self.heard = out = []
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.conn.recv_match(blocking=True, timeout=0.05)
            if m is None:
                continue
            out.append(m)
            if cond(m):
                return out
        raise TimeoutError(f"condition not met; heard {sorted({x.get_type() for x in out})}")

    def hello(self) -> None:
        """Wait for the vehicle's heartbeat, answer so that it learns this client, run 1 s."""
        self.wait_until(lambda m: m.get_type() == "HEARTBEAT")
        self.conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self.step(1.0)

    def command(self, cmd: int, *params: float, target_component: int = 1) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.target, target_component, cmd, 0, *p)
        return self.ack(cmd)

    def command_int(self, cmd: int, frame: int, p1_4, x: int, y: int, z: float) -> int:
        self.conn.mav.command_int_send(self.target, 1, frame, cmd, 0, 0, *p1_4, x, y, z)
        return self.ack(cmd)

    def ack(self, cmd: int) -> int:
        msgs = self.wait_until(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, timeout=3)
        return msgs[-1].result

    def last(self, msgs, kind):
        hits = [m for m in msgs if m.get_type() == kind]
        assert hits, f"no {kind} among {sorted({m.get_type() for m in msgs})}"
        return hits[-1]


@pytest.fixture
def base_port_for():
    """``base_port_for(n)``: a free base port for n vehicles (see ``free_base_port``)."""
    return free_base_port


@pytest.fixture
def make_world():
    """``make_world(autopilot=..., lockstep=True, seed=0, signing_key=None, **cfg_overrides)``."""
    worlds: list[Simulator] = []
    gcss: list[Gcs] = []

    def start(
        autopilot: str = "px4",
        lockstep: bool = True,
        seed: int = 0,
        signing_key=None,
        speedup: float = 1.0,
        **overrides,
    ) -> Simulator:
        cfg = load_config(**overrides)
        base = free_base_port(cfg.num_uavs)
        w = Simulator(
            cfg,
            autopilot=autopilot,
            base_port=base,
            lockstep=lockstep,
            seed=seed,
            signing_key=signing_key,
            speedup=speedup,
        )
        worlds.append(w)
        return w.start()

    def gcs(world: Simulator, i: int = 0, **kw) -> Gcs:
        g = Gcs(world, i, **kw)
        gcss.append(g)
        return g

    start.gcs = gcs
    yield start
    for g in gcss:
        g.close()
    for w in worlds:
        w.stop()
