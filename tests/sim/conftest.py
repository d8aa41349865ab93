"""Fixtures: a simulated world on free loopback ports and a pymavlink ground station for it."""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as apm

from acr_flight.config import load_config
from acr_flight.dialect import connect, mavlink_module
from acr_flight.launch import free_base_port
from acr_sim import Simulator
from helpers import decoded

mav = mavlink_module()
#: What a bridge reads, asked for by SET_MESSAGE_INTERVAL (Hz): ArduPilot sends nothing unasked.
STREAMS_HZ = {
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5,
    mav.MAVLINK_MSG_ID_GPS_RAW_INT: 2,
    mav.MAVLINK_MSG_ID_SYS_STATUS: 2,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS: 1,
    apm.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 2,
    mav.MAVLINK_MSG_ID_HOME_POSITION: 1,
    mav.MAVLINK_MSG_ID_SYSTEM_TIME: 1,
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1,
}


class Gcs:
    """A pymavlink ground station on vehicle i's port (udpin), with lockstep helpers. It sends a GCS
    HEARTBEAT before each lockstep advance (PX4 sends STATUSTEXT only to a link that heard one)."""

    def __init__(self, world: Simulator, i: int = 0, sysid: int = 255, **kw):
        self.world = world
        self.i = i
        self.conn = connect(f"udpin:127.0.0.1:{world.base_port + i}", source_system=sysid, source_component=190, **kw)
        self.target = i + 1
        self.wait_until(lambda m: m.get_type() == "HEARTBEAT")

    def close(self) -> None:
        self.conn.close()

    def recv(self, timeout: float = 0.05):
        """The next message (decoded), waiting up to ``timeout`` s; 0: only what is already here."""
        m = self.conn.recv_match(blocking=True, timeout=timeout) if timeout > 0 else self.conn.recv_match()
        return None if m is None else decoded(m)

    def drain(self) -> list:
        out = []
        while (m := self.recv(0)) is not None:
            out.append(m)
        return out

    def heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def step(self, seconds: float, dt: float = 0.5) -> list:
        """Advance lockstep sim time over the wire in dt chunks; returns everything heard."""
        out = []
        end_us = self.world.now_us + int(seconds * 1e6)
        while self.world.now_us < end_us:
            target = min(end_us, self.world.now_us + int(dt * 1e6))
            self.heartbeat()
            self.conn.mav.acr_sim_control_send(target, 0, 0)
            out += self.wait_until(lambda m, target=target: m.get_type() == "ACR_SIM_TIME" and m.time_usec >= target)
        return out

    def wait_until(self, cond, timeout: float = 5.0) -> list:
        """Read until cond(message); everything read is returned and kept in ``self.heard``."""
        self.heard = out = []
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.recv()
            if m is None:
                continue
            out.append(m)
            if cond(m):
                return out
        raise TimeoutError(f"condition not met; heard {sorted({x.get_type() for x in out})}")

    def hello(self) -> None:
        """Answer the vehicle's heartbeat (so it learns this client), ask for the streams a bridge
        reads, and run 1 s."""
        self.heartbeat()
        for msg_id, hz in STREAMS_HZ.items():
            self.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)
        self.step(1.0)

    def wait_ready(self, timeout_s: float = 120.0) -> list:
        """Step until the vehicle can arm in a position mode: 3D fix, home, EKF flags (ArduPilot) or
        the pre-arm bit (PX4), as the bridge must."""
        heard: list = []
        last: dict = {}
        while self.world.now_s < timeout_s:
            msgs = self.step(1.0)
            heard += msgs
            last.update({m.get_type(): m for m in msgs})
            gps, home, ekf, sys = (
                last.get(k) for k in ("GPS_RAW_INT", "HOME_POSITION", "EKF_STATUS_REPORT", "SYS_STATUS")
            )
            if gps is None or gps.fix_type < 3 or home is None:
                continue
            if self.world.flavour.name == "ardupilot":
                if ekf is not None and ekf.flags & 0x213 == 0x213 and not ekf.flags & 0x80:
                    return heard
            elif sys is not None and sys.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK:
                return heard
        raise TimeoutError(f"not ready by {timeout_s} s of sim time")

    def command(self, cmd: int, *params: float, target_component: int = 1, ack_from: int | None = None) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.target, target_component, cmd, 0, *p)
        return self.ack(cmd, target_component if ack_from is None else ack_from)

    def command_int(self, cmd: int, frame: int, p1_4, x: int, y: int, z: float) -> int:
        self.conn.mav.command_int_send(self.target, 1, frame, cmd, 0, 0, *p1_4, x, y, z)
        return self.ack(cmd)

    def ack(self, cmd: int, component: int = 1) -> int:
        msgs = self.wait_until(
            lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd and m.get_srcComponent() in (component, 0),
            timeout=3,
        )
        return msgs[-1].result

    def no_ack(self, cmd: int, *params: float, target_component: int = 1, wait_s: float = 0.5) -> bool:
        """Whether a COMMAND_LONG goes unanswered by ``target_component`` (PX4's camera commands)."""
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.target, target_component, cmd, 0, *p)
        try:
            self.wait_until(
                lambda m: (
                    m.get_type() == "COMMAND_ACK" and m.command == cmd and m.get_srcComponent() == target_component
                ),
                timeout=wait_s,
            )
        except TimeoutError:
            return True
        return False

    def set_mode(self, name: str) -> int:
        """DO_SET_MODE by the flavour's mode name (mavutil's own set_mode takes the autopilot type from
        the last HEARTBEAT heard, which on a vehicle with a camera may be the camera's)."""
        mode = self.world.flavour.by_name(name)
        if self.world.flavour.name == "px4":
            main, sub = mode.custom_mode >> 16 & 0xFF, mode.custom_mode >> 24
            return self.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)
        return self.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode.custom_mode)

    def arm(self) -> int:
        return self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def last(self, msgs, kind, component: int | None = None):
        hits = [m for m in msgs if m.get_type() == kind and (component is None or m.get_srcComponent() == component)]
        assert hits, f"no {kind} among {sorted({m.get_type() for m in msgs})}"
        return hits[-1]

    def texts(self, msgs) -> list[str]:
        """STATUSTEXTs heard, chunks joined, PX4's trailing tab stripped."""
        out, parts = [], {}
        for m in msgs:
            if m.get_type() != "STATUSTEXT":
                continue
            if m.id:
                parts.setdefault(m.id, []).append(m.text)
                if len(m.text) == 50:
                    continue
                out.append("".join(parts.pop(m.id)).rstrip("\t"))
            else:
                out.append(m.text.rstrip("\t"))
        return out


@pytest.fixture
def base_port_for():
    """``base_port_for(n)``: a free base port for n vehicles (see ``free_base_port``)."""
    return free_base_port


@pytest.fixture
def make_world():
    """``make_world(autopilot=..., lockstep=True, seed=0, signing_key=None, **cfg_overrides)``; homes
    are 30 m above the sea unless overridden, so AMSL / relative mistakes show."""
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
        overrides.setdefault("map__origin__alt_m", 30.0)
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
