"""The simulated world: M agents, K non-agent UAVs, the users, a ground station, one event loop.

Each vehicle is an autopilot (``autopilot.Autopilot``, PX4 or ArduCopter flavour) over the
fleet's physics (``physics.Fleet``), with its own UDP link, its own clock (time_boot_ms starts at
a boot offset of its own, so clocks cannot be compared across vehicles) and, unless
``sim.camera`` is off, a camera component. The vehicles relay nothing between their links: the
leader link and the ground station's briefings travel on the mesh (``acr_flight.mavlink.hub``).

One thread services every socket and ticks the physics at a fixed dt, either against the wall
clock times ``speedup`` or, in lockstep, only when asked (``advance`` or an ACR_SIM_CONTROL
frame, in world time, answered by ACR_SIM_TIME). The world's random draws follow the ACR
environment's order (``sample_layout`` at creation, ``draw_failures`` at every decision-step
boundary), so a world with seed s has the env's users and non-agent failures for seed s.
"""

from __future__ import annotations

import logging
import math
import random
import selectors
import threading
import time
from pathlib import Path

import numpy as np

from acr_flight.config import MissionConfig, load_config
from acr_flight.mavlink.hub import MeshRelay
from acr_flight.mavlink.signing import parse_key
from acr_flight.model import MdpParams, draw_failures, sample_layout

from . import camera, commands, offboard
from .autopilot import Autopilot
from .estimator import Estimator
from .flavour import FLAVOURS, Flavour, Warmup, mav
from .mavlink_link import Link, SimError, bind_udp
from .mesh import GroundStation
from .mission import Mission
from .params import Params, autopilot_defaults
from .physics import Fleet
from .telemetry import Streams, emit

log = logging.getLogger(__name__)

PHYSICS_DT_S = 0.1
#: Default offsets of the vehicles' own (local) ports and of the mesh hub above the base port.
LOCAL_PORT_OFFSET = 1000
MESH_PORT_OFFSET = 2000
_MAX_TICKS_PER_WAKE = 50
#: In lockstep an idle world still sends a HEARTBEAT this often (wall seconds), so clients
#: listening with udpin learn each vehicle's address before they can ask for time.
LOCKSTEP_ANNOUNCE_S = 0.5
#: The most sim time one ACR_SIM_CONTROL request may advance the world by.
MAX_LOCKSTEP_ADVANCE_US = 3600 * 1_000_000
#: Each vehicle's clock reads up to this much at the world's start (s).
BOOT_OFFSET_MAX_S = 100.0
#: The ground station repeats its latest briefing this often (sim s), for members that join late.
BRIEFING_REPEAT_S = 5.0


def _mission_message(v, msg) -> None:
    if getattr(msg, "target_system", 0) in (0, v.sysid):
        v.mission.handle(v, msg)


def _param_message(v, msg) -> None:
    if getattr(msg, "target_system", 0) in (0, v.sysid):
        v.params.handle(msg, v.link.send, v.link.mav)


def _set_mode_message(v, msg) -> None:
    if msg.target_system == v.sysid:
        result = commands.set_custom_mode(v, msg.custom_mode)
        v.link.send(
            v.link.mav.command_ack_encode(
                mav.MAVLINK_MSG_ID_SET_MODE, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )


def _timesync(v, msg) -> None:
    """Answer TIMESYNC requests with the vehicle's own clock (ns)."""
    if msg.tc1 == 0:
        v.link.send(v.link.mav.timesync_encode(int(v.clock_s * 1e9), msg.ts1))


def _setup_signing(v, msg) -> None:
    v.link.stats["setup_signing_refused"] += 1


_DISPATCH = {
    "COMMAND_LONG": commands.handle,
    "COMMAND_INT": commands.handle,
    "REQUEST_DATA_STREAM": commands.request_data_stream,
    "SET_MODE": _set_mode_message,
    "SET_POSITION_TARGET_LOCAL_NED": offboard.handle,
    "SET_POSITION_TARGET_GLOBAL_INT": offboard.handle,
    "TIMESYNC": _timesync,
    "SETUP_SIGNING": _setup_signing,
    **{k: _param_message for k in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET")},
    **{
        k: _mission_message
        for k in (
            "MISSION_COUNT",
            "MISSION_ITEM_INT",
            "MISSION_ITEM",
            "MISSION_REQUEST_LIST",
            "MISSION_REQUEST_INT",
            "MISSION_REQUEST",
            "MISSION_CLEAR_ALL",
            "MISSION_SET_CURRENT",
            "MISSION_ACK",
        )
    },
}
_CAMERA_KINDS = frozenset({"COMMAND_LONG", "COMMAND_INT", "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"})


def resolve_warmup(flavour: Flavour, sim) -> Warmup:
    """The config's warm-up times, each defaulting to the flavour's; a default is moved where it
    would come before an earlier given time or after a later one (fix <= home <= ready)."""
    order = ("gps_fix_s", "home_s", "ready_s")
    given = dict(zip(order, (sim.gps_fix_after_s, sim.home_after_s, sim.ekf_ready_after_s)))
    out = {}
    for i, key in enumerate(order):
        if given[key] is not None:
            out[key] = given[key]
            continue
        lo = max((given[k] for k in order[:i] if given[k] is not None), default=0.0)
        hi = min((given[k] for k in order[i + 1 :] if given[k] is not None), default=math.inf)
        out[key] = min(max(getattr(flavour.warmup, key), lo), hi)
    if not out["gps_fix_s"] <= out["home_s"] <= out["ready_s"]:
        raise SimError("sim warm-up times must come in order: gps_fix_after_s <= home_after_s <= ekf_ready_after_s")
    return Warmup(**out)


class Simulator:
    """Vehicle i (system id i + 1, component 1, camera component 100) sends to 127.0.0.1:(base_port + i)
    from its own socket 127.0.0.1:(local_base_port + i); with ``one_port`` every vehicle sends to
    127.0.0.1:base_port, as PX4 SITL instances 10 and above send their API link to 14549. The mesh hub
    listens on 127.0.0.1:mesh_port."""

    def __init__(
        self,
        cfg: MissionConfig | str | Path | None = None,
        autopilot: str = "px4",
        base_port: int = 14540,
        local_base_port: int | None = None,
        mesh_port: int | None = None,
        lockstep: bool = False,
        speedup: float = 1.0,
        seed: int = 0,
        signing_key: bytes | str | None = None,
        one_port: bool = False,
    ):
        self.cfg = cfg if isinstance(cfg, MissionConfig) else load_config(cfg)
        self.one_port = one_port
        if autopilot not in FLAVOURS:
            raise SimError(f"unknown autopilot {autopilot!r}: use px4 or ardupilot")
        if speedup <= 0:
            raise SimError("speedup must be positive")
        if isinstance(signing_key, str):
            signing_key = parse_key(signing_key, "signing key").secret
        self.flavour = FLAVOURS[autopilot]
        self.warmup = resolve_warmup(self.flavour, self.cfg.sim)
        self.base_port = base_port
        self.local_base_port = base_port + LOCAL_PORT_OFFSET if local_base_port is None else local_base_port
        self.mesh_port = base_port + MESH_PORT_OFFSET if mesh_port is None else mesh_port
        self.lockstep = lockstep
        self.speedup = speedup
        self.signing_key = signing_key
        cfg, sim = self.cfg, self.cfg.sim
        self.p = p = MdpParams.from_config(cfg)
        n = p.num_agents + p.num_non_agents
        ports = [self.mesh_port, *(self.local_base_port + i for i in range(n)), *map(self.remote_port, range(n))]
        if not all(0 < q < 65536 for q in ports):
            raise SimError(
                f"ports {min(ports)}..{max(ports)} (vehicle i sends to P+i from L+i, the mesh hub on M) "
                "do not all fit in 1..65535: give a lower --base-port"
            )
        self.rng = np.random.default_rng(seed)
        self.noise_rng = np.random.default_rng([seed, 1])
        if cfg.protocol.fixed_layout:
            users, non_agents = sample_layout(p, np.random.default_rng(cfg.protocol.layout_seed), 1)
        else:
            users, non_agents = sample_layout(p, self.rng, 1)
        self.users_xy = users[0]
        self.non_agent_xy = non_agents[0]
        self.non_agent_alive = np.ones((1, p.num_non_agents), bool)
        self.origin = cfg.map.origin
        self.gps_sigma_m = sim.gps_noise_sigma_m
        self.detection_sigma_m = sim.detection_noise_sigma_m
        self.reserve_wh = cfg.energy.reserve_wh
        self.epoch_us = int(time.time() * 1e6)
        self.now_us = 0
        self.step_k = 0
        self.dt_us = int(PHYSICS_DT_S * 1e6)
        self._battery_faults = sorted((f.at_s, f.vehicle, f.drop_wh) for f in sim.battery_faults)
        self._gps_fix_losses = sorted((f.at_s, f.vehicle) for f in sim.gps_fix_losses)
        self.links: list[Link] = []
        try:
            self._build(seed)  # the mesh hub is the last socket it opens
        except SimError:
            for link in self.links:
                link.close()
            raise
        self._next_brief_s = 0.0
        self._apply_due_faults(0.0)
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.errors = 0

    # ------------------------------------------------------------ construction

    def _build(self, seed: int) -> None:
        cfg, p, sim, flavour = self.cfg, self.p, self.cfg.sim, self.flavour
        m, k = p.num_agents, p.num_non_agents
        n = m + k
        self.fleet = fleet = Fleet(
            n,
            p,
            sim.max_accel_mps2,
            sim.max_climb_mps,
            sim.max_yaw_rate_dps,
            capacity_wh=cfg.energy.battery_wh + cfg.energy.reserve_wh,
        )
        cuts = {c.vehicle: c.at_s for c in sim.link_cuts}
        for c in [*cuts, *(f.vehicle for f in sim.battery_faults), *(f.vehicle for f in sim.gps_fix_losses)]:
            if not 0 <= c < n:
                raise SimError(f"fault names vehicle {c}, but the world has vehicles 0..{n - 1}")
        #: one launch pad per agent, sim.pad_spacing_m apart along the east, centred on the MDP's start
        homes = [p.start_xy + ((j - (m - 1) / 2) * sim.pad_spacing_m, 0.0) for j in range(m)] + list(self.non_agent_xy)
        clock_rng = random.Random(f"{seed}-clock")
        self.vehicles: list[Autopilot] = []
        for i in range(n):
            link = Link(
                i + 1,
                self.local_base_port + i,
                self.remote_port(i),
                self.signing_key,
                random.Random(f"{seed}-link-{i}"),
                sim.packet_loss_pct,
                sim.latency_ms / 1000.0,
                cuts.get(i),
            )
            self.links.append(link)
            v = Autopilot(
                i,
                i + 1,
                flavour,
                fleet,
                homes[i],
                cfg.map.origin.alt_m,
                Params(autopilot_defaults(flavour, cfg, i + 1), flavour.int_params),
                Estimator(self.warmup if i < m else Warmup(0.0, 0.0, 0.0)),  # non-agents have flown a while
                clock_rng.uniform(0.0, BOOT_OFFSET_MAX_S),
                world=self,
                link=link,
                streams=Streams(flavour.unasked_hz),
                mission=Mission(),
            )
            if sim.camera:
                v.camera = camera.Camera(v, streams_unasked=flavour.sim_messages_unasked)
            self.vehicles.append(v)
            fleet.pos[i, :2] = homes[i]
        self.hub = MeshRelay(
            bind_udp(self.mesh_port), random.Random(f"{seed}-mesh"), sim.mesh_loss_pct, sim.latency_ms / 1000.0
        )
        self.ground = GroundStation(sim.ground_station_sysid, self.hub, self.signing_key)
        fleet.target[:] = fleet.pos
        na_res = np.flatnonzero(p.resolutions_p == p.non_agent_resolution_p)
        for j in range(k):
            v = self.vehicles[m + j]
            fleet.pos[m + j, 2] = cfg.fleet.survey_altitude_m
            fleet.armed[m + j] = True
            fleet.res_idx[m + j] = na_res[0] if na_res.size else 0
            v.mode = self.flavour.mode(self.flavour.hold_mode)
            v.guidance.hold_here()

    def remote_port(self, i: int) -> int:
        """Where vehicle i sends."""
        return self.base_port if self.one_port else self.base_port + i

    @property
    def num_agents(self) -> int:
        return self.p.num_agents

    def is_non_agent(self, v: Autopilot) -> bool:
        return v.index >= self.p.num_agents

    def endpoints(self) -> list[dict]:
        """One entry per vehicle, then the mesh hub: who sends where, from which port."""
        out = [
            {
                "sysid": v.sysid,
                "role": "agent" if v.index < self.num_agents else "non-agent",
                "flavour": self.flavour.name,
                "port": self.remote_port(v.index),
                "local_port": v.link.local_port,
                "camera": v.camera is not None,
            }
            for v in self.vehicles
        ]
        out.append({"sysid": self.ground.sysid, "role": "mesh", "flavour": "hub", "port": self.mesh_port})
        return out

    # ------------------------------------------------------------ running

    def start(self) -> Simulator:
        """Run the event loop in a background thread."""
        if self._thread is None:
            self._wall0 = time.monotonic()
            self._next_announce = self._wall0
            self._sim0_us = self.now_us
            with self._lock:
                self._emit_all()
            self._thread = threading.Thread(target=self._run, name="acr-sim", daemon=True)
            self._thread.start()
            log.info(
                "%s world: %d vehicles from port %d, mesh hub on %d, %s",
                self.flavour.name,
                len(self.vehicles),
                self.base_port,
                self.mesh_port,
                "lockstep" if self.lockstep else f"speedup {self.speedup:g}x",
            )
        return self

    @property
    def running(self) -> bool:
        """Whether the event loop runs: from ``start`` until ``stop``."""
        return self._thread is not None

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        self.close()

    def close(self) -> None:
        for link in self.links:
            link.close()
        self.hub.close()

    def __enter__(self) -> Simulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def now_s(self) -> float:
        return self.now_us / 1e6

    def advance(self, seconds: float) -> float:
        """Lockstep: run the world ``seconds`` of sim time as fast as it can; returns sim time.
        Frames travel a few per datagram (pymavlink, MAVSDK and MAVProxy all read them)."""
        with self._lock:
            self._advance_to(self.now_us + int(round(seconds * 1e6)))
            return self.now_s

    def snapshot(self, i: int) -> dict:
        with self._lock:
            return self.vehicles[i].snapshot()

    def link_stats(self, i: int) -> dict:
        with self._lock:
            return dict(self.links[i].stats)

    def mesh_stats(self) -> dict:
        with self._lock:
            return dict(self.hub.stats)

    def call(self, fn, *args):
        """Run ``fn(*args)`` under the world's lock (for tests and tools poking at state)."""
        with self._lock:
            return fn(*args)

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        for v in self.vehicles:
            sel.register(v.link.sock, selectors.EVENT_READ, v)
        sel.register(self.hub.sock, selectors.EVENT_READ, None)
        try:
            while not self._stop.is_set():
                ready = sel.select(self._timeout_s())
                with self._lock:
                    for key, _ in ready:
                        if key.data is None:
                            self.hub.receive()
                        else:
                            self._service(key.data)
                    if not self.lockstep:
                        self._run_clock()
                    elif time.monotonic() >= self._next_announce:
                        self._announce()
                    self._flush_delayed()
                    self._flush_links()
        finally:
            sel.close()

    def _timeout_s(self) -> float:
        if self.lockstep:
            return 0.05
        wall_target_us = (time.monotonic() - self._wall0) * self.speedup * 1e6 + self._sim0_us
        return min(0.05, max(0.0, (self.now_us + self.dt_us - wall_target_us) / self.speedup / 1e6))

    def _announce(self) -> None:
        self._next_announce = time.monotonic() + LOCKSTEP_ANNOUNCE_S
        for v in self.vehicles:
            if not v.silent:
                emit(v, ["HEARTBEAT"])

    def _run_clock(self) -> None:
        target_us = (time.monotonic() - self._wall0) * self.speedup * 1e6 + self._sim0_us
        ticks = 0
        while self.now_us + self.dt_us <= target_us and ticks < _MAX_TICKS_PER_WAKE:
            self._tick(self.dt_us)
            self._emit_all()
            self._flush_links()
            ticks += 1

    def _advance_to(self, target_us: int) -> None:
        """Lockstep advance: physics at dt, then each due stream once, then ACR_SIM_TIME (on every
        link in the PX4 world, on the links that asked for time in the ArduPilot world; none on a
        silent vehicle's)."""
        while self.now_us < target_us:
            self._tick(min(self.dt_us, target_us - self.now_us))
        self._emit_all()
        self._flush_delayed()
        for v, link in zip(self.vehicles, self.links):
            if v.silent:  # a malfunctioning vehicle's link says nothing, the world's clock included
                continue
            if self.flavour.sim_messages_unasked or link.asked_sim_time:
                link.send(link.mav.acr_sim_time_encode(self.now_us))
        self._flush_links()

    # ------------------------------------------------------------ one tick

    def _tick(self, dt_us: int) -> None:
        self.now_us += dt_us
        now = self.now_s
        for i in self.fleet.integrate(dt_us / 1e6):
            self.vehicles[i].fail("battery")
        self._apply_due_faults(now)
        for v in self.vehicles:
            v.now_s = now
            v.link.now_s = now
            if not v.silent and v.busy(now):
                v.update(now)
        self.hub.now_s = now
        step = int(math.floor(now / self.p.step_s + 1e-9))
        while self.step_k < step:
            self.step_k += 1
            self._decision_boundary()
        if now >= self._next_brief_s:
            self._brief()

    def _apply_due_faults(self, now_s: float) -> None:
        """Battery and GPS faults whose time has come (those at 0 s before the first report)."""
        while self._battery_faults and self._battery_faults[0][0] <= now_s:
            _, i, drop = self._battery_faults.pop(0)
            self.fleet.energy_wh[i] = max(self.fleet.energy_wh[i] - drop, 0.0)
            self.vehicles[i].events.append(f"battery fault: -{drop} Wh")
        while self._gps_fix_losses and self._gps_fix_losses[0][0] <= now_s:
            self.vehicles[self._gps_fix_losses.pop(0)[1]].lose_gps_fix()

    def _decision_boundary(self) -> None:
        """Non-agent malfunctions are drawn once per decision step, as in the env; then a briefing."""
        alive = draw_failures(self.p, self.rng, self.non_agent_alive)
        for j in np.flatnonzero(self.non_agent_alive[0] & ~alive[0]):
            v = self.vehicles[self.num_agents + j]
            v.fail("malfunction")
            v.silent = True
        self.non_agent_alive = alive
        self._brief()

    def _brief(self) -> None:
        """The ground station's briefing on the mesh: every user, and each non-agent as it hears it."""
        non_agents = [(*v.pos[:2], not v.silent) for v in self.vehicles[self.num_agents :]]
        self.ground.brief(self.step_k, self.users_xy, non_agents)
        self._next_brief_s = self.now_s + BRIEFING_REPEAT_S

    def _emit_all(self) -> None:
        for v in self.vehicles:
            if v.silent:
                continue
            names = v.streams.due(v.now_s)
            if names:
                emit(v, names)
            if v.camera is not None:
                v.camera.emit_due(v.now_s)

    def _flush_links(self) -> None:
        for link in self.links:
            link.flush()

    def _flush_delayed(self) -> None:
        self.hub.flush(self.hub.now_s)
        for v in self.vehicles:
            for data in v.link.flush_delayed():
                for msg in v.link.decode(data):
                    self._on_message(v, msg)

    # ------------------------------------------------------------ incoming

    def _service(self, v: Autopilot) -> None:
        for msg in v.link.receive():
            self._on_message(v, msg)

    def _on_message(self, v: Autopilot, msg) -> None:
        """Route a frame to the vehicle's components by target_component (0: all of them)."""
        link = v.link
        try:
            kind = msg.get_type()
            if kind == "ACR_SIM_CONTROL":
                link.asked_sim_time = True
                self._sim_control(link, msg)
                return
            if v.silent:
                return
            if kind == "HEARTBEAT" and msg.type == mav.MAV_TYPE_GCS:
                link.gcs_heard_s = self.now_s
            target = getattr(msg, "target_component", None)
            if v.camera is not None and kind in _CAMERA_KINDS and target in (0, camera.COMPID):
                v.camera.handle(msg)
            if target in (None, 0, 1):
                handler = _DISPATCH.get(kind)
                if handler is not None:
                    handler(v, msg)
        except Exception:  # a hostile frame must never stop the world
            self.errors += 1
            link.stats["handler_errors"] += 1
            log.debug("handler error on sysid %d", v.sysid, exc_info=True)

    def _sim_control(self, link: Link, msg) -> None:
        if self.lockstep:
            target = msg.advance_to_us or self.now_us + msg.advance_by_us
            # One request moves the world at most an hour: a hostile or corrupt frame asking for
            # years would otherwise hold the event loop; a client that wants more asks again.
            target = min(int(target), self.now_us + MAX_LOCKSTEP_ADVANCE_US)
            self._advance_to(max(target, self.now_us))
        else:
            link.send(link.mav.acr_sim_time_encode(self.now_us))
