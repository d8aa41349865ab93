"""A surveillance mission flown through MAVLink: the env's decision loop, fed by telemetry.

``lifecycle.fly`` runs a mission: ``prepare`` (heartbeats, streams, readiness in vehicle time,
preflight: nothing armed yet, so a problem refuses with ``Refused``) -> ``take_off`` -> ``fly``
(every decision step) -> ``come_home``; on any exception after arming, ``lifecycle.emergency``
holds every agent and brings it home. An agent the pilot in command takes over (``authority``)
is out of the mission from that moment: not alive to the policy, never commanded again, on any
path. What one agent's action and preflight are lives in ``actions`` and ``preflight`` (shared
with the onboard agents); the record, in ``record``.

Each decision step: telemetry snapshot -> ``model.observe`` (the env's own code) -> policy, with
the leader link over the radio mesh -> a move alpha or beta away (clipped to the map) or a
camera resolution command, sent to every agent at once, then their ACKs collected -> one step of
the vehicles' own time -> ``model.score_step`` on what the vehicles then report. The bridge never
touches a simulator: it hears and commands vehicles only over the wire, so the same loop flies
real PX4 or ArduPilot vehicles.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from acr_flight import model
from acr_flight.actor import Scheme
from acr_flight.bridge import leader_link, tolerance
from acr_flight.bridge.actions import (
    command_action,
    home_on_reserve,
    move_speed_mps,
    on_waypoints,
    plan_action,
    say_settled,
)
from acr_flight.bridge.backends import AUTOPILOT_BY_NAME, Orders
from acr_flight.bridge.clock import Deadline
from acr_flight.bridge.estimation import UserMap
from acr_flight.bridge.events import EventLog
from acr_flight.bridge.failsafe import (
    FailsafeWatch,
    Geofence,
    config_problems,
    non_agent_failures,
    outside_problems,
    vehicle_problems,
)
from acr_flight.bridge.fleet import Fleet
from acr_flight.bridge.homecoming import Homecoming
from acr_flight.bridge.mesh import MeshHub, MeshLink
from acr_flight.bridge.preflight import (
    OPTIONAL_PARAM_TRIES,
    accuracy_problems,
    agent_problems,
    apply_settings,
    say_camera,
    users_problems,
)
from acr_flight.bridge.record import MissionResult, energy_delta_wh, links_record
from acr_flight.bridge.takeoff import ARM_TIMEOUT_S, CLIMB_TIMEOUT_S, TakeOff, say_airborne
from acr_flight.bridge.vehicle import CAPACITY_PARAM, Vehicle, watched_vehicle
from acr_flight.bridge.waits import CONNECT_TIMEOUT_S, LOST_GRACE_S, READY_TIMEOUT_S
from acr_flight.bridge.wire import LinkError, LinkPool, Refusal, check_endpoints
from acr_flight.config import MissionConfig
from acr_flight.model import Energy, World

if TYPE_CHECKING:  # annotations only: an onboard agent imports this module without torch or rerun
    from acr_flight.actor import Actor
    from acr_flight.replay.recording import MissionRecorder

log = logging.getLogger(__name__)

#: How long (vehicle time) a camera has to send CAMERA_INFORMATION once asked.
CAMERA_WAIT_S = 3.0
#: Leader-link deadlines: vehicle time running free; wall time in lockstep, where it stands still.
LEADER_DEADLINE_S = 0.5


class Refused(Refusal):
    """Preflight said no: nothing was armed."""


@dataclass(frozen=True)
class Endpoints:
    """Where a mission's vehicles and radio mesh are, and how the bridge talks to them."""

    agent_urls: Sequence[str]  #: one per agent, commanded (URL or URL#SYSID)
    watch_urls: Sequence[str] = ()  #: the non-agent UAVs, read only
    mesh_url: str | None = None  #: the radio mesh's hub (a simulator's, ``acr mesh``'s); None: one here
    lockstep: bool = False  #: a simulator that waits for the bridge
    autopilot: str | None = None  #: the operator's override, checked against each HEARTBEAT
    signing_key: bytes | None = None  #: MAVLink 2 signing on every link
    tlog_dir: Path | None = None  #: where each link's .tlog goes (None: not written)


@dataclass(frozen=True)
class FlightRules:
    """What a mission is held to, beyond the config: the rules the operator sets for one flight."""

    fence: Geofence | None = None  #: None: the config's map and altitudes
    require_camera: bool = False  #: refuse a vehicle whose camera does not answer
    ready_timeout_s: float = READY_TIMEOUT_S  #: vehicle time to wait for readiness
    lost_grace_s: float = LOST_GRACE_S  #: how long lost agents are called home once the rest are down
    leader_deadline_s: float = LEADER_DEADLINE_S


class Mission:
    """M agent vehicles (commanded) and K watched non-agent vehicles (read-only)."""

    def __init__(
        self,
        cfg: MissionConfig,
        policy: Actor | None,
        endpoints: Endpoints,
        rules: FlightRules = FlightRules(),
        *,
        seed: int = 0,
        scheme: str | None = None,
        recorder: MissionRecorder | None = None,
        fixed_actions: list[list[int]] | None = None,
    ):
        """``scheme``: the policy's unless given; ``fixed_actions``: flown instead of a policy's (T, M)."""
        e = endpoints
        self.cfg, self.policy, self.endpoints, self.rules = cfg, policy, e, rules
        self.p = model.MdpParams.from_config(cfg)
        if len(e.agent_urls) != self.p.num_agents:
            raise ValueError(f"the config has {self.p.num_agents} agents but {len(e.agent_urls)} endpoints were given")
        if e.autopilot is not None and e.autopilot not in AUTOPILOT_BY_NAME:
            raise ValueError(f"unknown autopilot {e.autopilot!r}: px4 or ardupilot")
        self.scheme = Scheme(scheme or (policy.scheme if policy else Scheme.COMP2))
        self.recorder = recorder
        self.result = MissionResult()
        self.events = EventLog(recorder, self.result.events)
        self.users = UserMap(cfg.sim.detection_noise_sigma_m)
        self.fence = rules.fence or Geofence.from_config(cfg)
        self.fixed_actions = fixed_actions
        self.rng = np.random.default_rng(seed)
        self.stats = leader_link.LinkStats()
        self.hub: MeshHub | None = None
        agents, watched = [], []
        check_endpoints([*e.agent_urls, *e.watch_urls])
        links = LinkPool()  # the entries of one URL (URL#SYSID) share its socket
        link: dict[str, Any] = {"signing_key": e.signing_key, "lockstep": e.lockstep, "links": links}
        try:
            for i, url in enumerate(e.agent_urls):
                tlog = e.tlog_dir / f"uav_{i}.tlog" if e.tlog_dir else None
                agents.append(
                    Vehicle(
                        f"uav_{i}",
                        url,
                        cfg,
                        users=self.users,
                        orders=Orders(i, self.fence),
                        autopilot=e.autopilot,
                        link_id=i,
                        tlog=tlog,
                        **link,
                    )
                )
            for k, url in enumerate(e.watch_urls):
                watched.append(watched_vehicle(cfg, k, url, e.tlog_dir, link_id=len(e.agent_urls) + k, **link))
            mesh_url = e.mesh_url
            if mesh_url is None:
                self.hub = MeshHub(seed=seed).start()
                mesh_url = self.hub.url
        except BaseException:
            for v in agents + watched:
                v.close()
            raise
        self.mesh_url = mesh_url
        self.agents, self.watched = agents, watched
        self.fleet = Fleet(agents, watched, e.lockstep, on_change=self._liveness_changed)
        self.link_ends: list[leader_link.LinkEnd] = []  # each agent's on the mesh, made once its system id is known
        self.failsafes = FailsafeWatch(agents, self.events)
        self.masked = np.zeros(self.p.num_agents, dtype=bool)  # lost or fixless: out of the CommNet
        self.returning = np.zeros(self.p.num_agents, dtype=bool)  # sent home on its battery reserve
        self.waypoint_xy: np.ndarray | None = None  # (M, 2) where each agent was sent
        self.tolerances: dict[str, tolerance.Tolerances] = {}  # by agent name, from preflight
        self.armed_any = False  # past the point where an exception must bring the fleet home
        self.unaccounted: list[str] = []
        self._non_agents_known: set[int] = set()  # watched or briefed at least once

    @property
    def links(self) -> list[Vehicle]:
        return self.fleet.vehicles

    def pump(self) -> None:
        self.fleet.pump()

    def _liveness_changed(self, v: Vehicle, lost: bool) -> None:
        """An agent's link that stops is "lost" (a warning: the bridge flies it no more); a watched
        non-agent that goes silent has failed, which is the mission's own event (``non_agent_failed``,
        the paper's malfunctions), not a warning."""
        if v in self.watched:
            return
        if lost:
            log.warning("%s: lost (nothing heard)", v.name)
        self.events.add("lost" if lost else "heard_again", "lost (nothing heard)" if lost else "heard again",
                        self.result.steps, v.name)  # fmt: skip

    # ------------------------------------------------------------ before arming

    def prepare(
        self, connect_timeout_s: float = CONNECT_TIMEOUT_S, briefing: list | None = None, dry_run: bool = False
    ) -> None:
        """Heartbeats, streams, readiness and preflight; raises ``Refusal`` with nothing armed."""
        self.connect(connect_timeout_s)
        self.wait_ready()
        if briefing is not None:
            for uid, xy in enumerate(briefing):
                self.users.observe(uid, xy, 0.0)
            self.events.add("briefing", f"{len(briefing)} users from the operator's briefing")
        self.preflight(dry_run)

    def connect(self, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
        """Every vehicle's first HEARTBEAT (wall clock), its streams, the mesh, cameras and packs."""
        self.fleet.connect(timeout_s)
        for v in self.agents:
            v.choose_flight()
        self.fleet.request_streams()
        for i, v in enumerate(self.agents):
            mesh = MeshLink(
                self.mesh_url,
                v.sysid,
                self.users,
                self.p.step_s,
                self.endpoints.signing_key,
                link_id=64 + i,
                tlog=self.endpoints.tlog_dir / f"mesh_{v.name}.tlog" if self.endpoints.tlog_dir else None,
            )
            self.link_ends.append(leader_link.LinkEnd(mesh, self.pump, self.stats))
            self.fleet.add_mesh(mesh)
        self.fleet.settle([v.camera.discover() for v in self.agents])
        capacity = [v.param(CAPACITY_PARAM[v.state.autopilot], tries=OPTIONAL_PARAM_TRIES) for v in self.agents]
        self.fleet.wait(
            lambda: all(v.camera.component is not None for v in self.agents),
            "cameras",
            CAMERA_WAIT_S,
            tick_s=0.5,
            quiet=True,
        )
        self.fleet.settle(capacity)
        for v, r in zip(self.agents, capacity):
            v.learn_capacity(r.value_read if r.accepted else None)
        self.fleet.settle([p for v in self.agents for p in v.camera.request_status()])

    def wait_ready(self) -> None:
        """GPS fix, home, EKF (and PX4's pre-arm checks) of every agent, a position of every watched
        vehicle, within ``ready_timeout_s`` of each one's own time."""

        def ready() -> bool:
            return all(not v.ready_problems() for v in self.agents) and all(
                w.position_xy() is not None for w in self.watched
            )

        if self.fleet.wait(ready, "readiness", self.rules.ready_timeout_s, self.links, tick_s=0.5, quiet=True):
            return
        problems = []
        for v in self.agents:
            if v.ready_problems():
                texts = v.state.last_texts(2)
                problems.append(
                    f"{v.name}: {'; '.join(v.ready_problems())} after {self.rules.ready_timeout_s:.0f} s of its time"
                    + (f" (it says: {' | '.join(texts)})" if texts else "")
                )
        problems += [f"{w.name}: no position (GPS fix) to watch" for w in self.watched if w.position_xy() is None]
        raise Refused("preflight failed:\n  " + "\n  ".join(problems))

    def preflight(self, dry_run: bool = False) -> None:
        """Refuse to fly, before arming anything, when a vehicle or the config is not fit; then
        (unless a dry run) set each agent's return altitude and speed."""
        problems = [p for v in self.links for p in v.link_problems()]  # heard since connecting
        for v in self.agents:
            problems += agent_problems(v, self.rules.require_camera)
            say_camera(self.events, v)
        self.tolerances, accuracy = accuracy_problems(self.agents, self.cfg)
        self.result.tolerances = {name: t.record() for name, t in self.tolerances.items()}
        margins = {name: t.fence_margin_m for name, t in self.tolerances.items()}
        problems += accuracy + vehicle_problems(self.agents) + outside_problems(self.agents, self.fence, margins)
        problems += config_problems(self.cfg, self.fence)
        if not problems:
            problems += users_problems(self.fleet, self.users, self.p)
        if not problems and not dry_run:
            problems += apply_settings(self.fleet, self.agents, self.cfg)
        if problems:
            raise Refused("preflight failed:\n  " + "\n  ".join(problems))

    # ------------------------------------------------------------ flying

    def take_off(self) -> None:
        """Arm and climb every agent at once, each to its own survey altitude."""
        self.failsafes.step = 0  # a handover from here on is put at step 0: before the first decision
        self.armed_any = True
        start, speed = self.p.start_xy, move_speed_mps(self.cfg)
        climbs = []
        for i, v in enumerate(self.agents):
            tol = self.tolerances_of(i)
            climbs.append(TakeOff(v, self.cfg.survey_altitude_of(i), tol.altitude_m, start, speed, tol.arrival_m))
        self.fleet.wait(
            lambda: all(c.done for c in climbs),
            "take-off",
            ARM_TIMEOUT_S + CLIMB_TIMEOUT_S,
            tick_s=1.0,
            quiet=True,
            on_tick=lambda: _each(c.step for c in climbs),
        )
        errors = [
            c.error or f"{c.v.name}: take-off unfinished ({c.phase})"
            for c in climbs
            if c.phase not in ("done", "taken_over")
        ]
        if errors:
            raise LinkError("take-off failed: " + "; ".join(errors))
        self.waypoint_xy = np.tile(start, (self.p.num_agents, 1))
        say_airborne(self.events)

    def tolerances_of(self, i: int) -> tolerance.Tolerances:
        """Agent i's tolerances, as preflight took them from its reports."""
        return self.tolerances[self.agents[i].name]

    def arrival_m(self) -> np.ndarray:
        """Each agent's arrival radius (M,)."""
        return np.array([self.tolerances_of(i).arrival_m for i in range(len(self.agents))])

    def snapshot(self, t: int, energy: Energy, holder: np.ndarray | None = None) -> World:
        """The world as the latest telemetry has it (B = 1; agents on their waypoints, see
        ``on_waypoints``), after ``t`` steps whose last cost ``energy``; ``holder`` is the
        allocation to carry (None: nobody held yet)."""
        p = self.p
        for i, v in enumerate(self.agents):
            if not self.masked[i] and (self.fleet.lost(v) or not v.state.has_fix):
                self.masked[i] = True
                why = "lost (nothing heard)" if self.fleet.lost(v) else f"no GPS fix (fix_type {v.state.fix_type})"
                self.events.add("masked", f"{why}: masked", self.result.steps, v.name)
        xy = np.stack([v.position_xy() for v in self.agents])
        alive = ~self.masked & ~self.returning & np.array([self._flies(v) for v in self.agents])
        non_xy, non_alive = self._non_agents()
        return World.of(
            t=[t],
            agent_xy=on_waypoints(xy, self.waypoint_xy, self.arrival_m())[None],
            res_idx=[[v.camera.resolution_index for v in self.agents]],
            battery_wh=[[v.battery_wh() for v in self.agents]],
            agent_alive=alive[None],
            energy=energy,
            non_agent_xy=non_xy[None],
            non_agent_alive=non_alive[None],
            user_xy=self.users.positions(p.num_users)[None],
            holder=holder,
        )

    @staticmethod
    def _flies(v: Vehicle) -> bool:
        """Neither failing nor handed over to the pilot in command."""
        return not v.state.emergency and not v.taken_over

    def _non_agents(self) -> tuple[np.ndarray, np.ndarray]:
        """The non-agent UAVs from their own links (--watch), else from the ground station's
        ACR_UAV_BRIEFING; one known by neither is masked, never given a made-up position."""
        k = self.p.num_non_agents
        xy, alive = np.zeros((k, 2)), np.zeros(k, dtype=bool)
        if self.watched:
            for j, w in enumerate(self.watched):
                if w.position_xy() is not None:
                    xy[j] = w.position_xy()
                alive[j] = not self.fleet.lost(w) and not w.state.emergency
            self._non_agents_known.update(range(k))
            return xy, alive
        briefed = {}
        for m in [e.mesh for e in self.link_ends] + self.agents:
            briefed.update(m.inbox.uav_briefing)
        for j in range(k):
            if j in briefed:
                xy[j], alive[j] = (briefed[j].x_m, briefed[j].y_m), bool(briefed[j].alive)
                self._non_agents_known.add(j)
        if k and not briefed:
            self.events.add("non_agents", f"the {k} non-agent UAVs are neither watched nor briefed: masked", once=True)
        return xy, alive

    def _deadline(self, i: int) -> Deadline:
        deadline_s = self.rules.leader_deadline_s
        wall_s = deadline_s if self.endpoints.lockstep else 10 * deadline_s + 1.0
        return Deadline(self.agents[i].state.clock, deadline_s, wall_s)

    def choose_actions(self, t: int, obs: np.ndarray, alive: np.ndarray, leader: int | None) -> np.ndarray:
        """Every agent's action; the leader link's chunks really cross the radio mesh."""
        m = self.p.num_agents
        if self.fixed_actions is not None:
            return np.asarray(self.fixed_actions[t - 1])
        pol = self.policy
        if pol is None:
            raise ValueError("a mission needs a policy or fixed actions")
        if not self.scheme.has_leader or leader is None:
            return np.array([pol.act_agent(obs[i]) for i in range(m)])
        t0 = time.monotonic()
        members = [i for i in range(m) if alive[i] and i != leader]
        sysids = {i: self.agents[i].sysid for i in range(m)}
        ends = self.link_ends
        for i in members:
            ends[i].send_to_leader(pol, obs[i], t, i, sysids[leader])
        actions = np.full(m, 8)
        actions[leader] = ends[leader].lead(
            pol, obs[leader], t, leader, {i: sysids[i] for i in members}, self._deadline(leader)
        )
        for i in members:
            actions[i] = ends[i].follow(pol, obs[i], t, leader, self._deadline(i))
        self.stats.round_trip_s.append(time.monotonic() - t0)
        return actions

    def send_actions(self, t: int, actions: np.ndarray, snap: World) -> np.ndarray:
        """Send every live agent's action at once, then collect the ACKs; returns the waypoints (M, 2)."""
        targets = snap.agent_xy[0].copy()
        pendings = []
        for i, v in enumerate(self.agents):
            if snap.agent_alive[0, i] and not v.taken_over:
                targets[i], _, _, pending = command_action(
                    self.p, self.cfg, v, i, snap.agent_xy[0, i], int(snap.res_idx[0, i]), int(actions[i])
                )
                pendings.append((v, pending))
        self.fleet.settle([pending for _, pending in pendings])
        for v, pending in pendings:
            say_settled(v, pending, self.events, t)
        return targets

    def fly(self) -> MissionResult:
        p, res = self.p, self.result
        m = p.num_agents
        leader = int(self.rng.integers(m)) if self.scheme.has_leader else None
        snap = self.snapshot(0, Energy.zeros(1, m))
        self.waypoint_xy = snap.agent_xy[0].copy()
        holder = model.allocate_world(p, snap)
        energy = snap.energy
        if leader is not None:
            leader_link.say_leader(self.events, leader)
        for t in range(1, p.num_steps + 1):
            t_start = time.perf_counter()
            self.failsafes.step = t
            self.pump()
            self._battery_failsafe(t)
            self._report(t)
            snap = self.snapshot(t - 1, energy, holder)
            alive = snap.agent_alive[0]
            if not alive.any():
                self.events.add("end", "no agent left", t)
                break
            leader = leader_link.hand_over(leader, alive, self.events, t)
            actions = self.choose_actions(t, model.observe(p, snap)[0], alive, leader)
            targets = self.send_actions(t, actions, snap)
            res.decision_overhead_s.append(time.perf_counter() - t_start)
            consumed_before = [v.consumed_wh() for v in self.agents]
            self.fleet.sleep(p.step_s)
            self.waypoint_xy = np.where(alive[:, None], targets, self.waypoint_xy)
            arrive = self.arrival_m()  # on its waypoint as on_waypoints has it
            arrived = self.fleet.wait(
                lambda: all(
                    np.linalg.norm(v.position_xy() - targets[i]) < arrive[i] or not self._flies(v) or self.fleet.lost(v)
                    for i, v in enumerate(self.agents)
                    if alive[i]
                ),
                "agents to reach their step targets",
                0.25 * p.step_s,
                quiet=True,
            )
            if not arrived:  # scored where they report (see on_waypoints); the mission goes on
                self.events.add("late", "agents not at their step targets after a quarter step more", t)
            after = self.snapshot(t, energy)
            flown = np.linalg.norm(after.agent_xy - snap.agent_xy, axis=-1)
            after.energy = energy = Energy(*model.step_energy_wh(p, flown, after.res_idx, snap.agent_alive))
            out = model.score_step(p, after, snap.agent_alive)
            after.holder = holder = out.holder
            measured = [energy_delta_wh(v.consumed_wh(), c0) for v, c0 in zip(self.agents, consumed_before)]
            res.record(after, out, actions, leader, self.recorder, measured)
            non_agent_failures(self.events, after, self._non_agents_known)
        res.energy_wh = np.sum(res.energy_model_wh, axis=0).round(4).tolist() if res.energy_model_wh else [0.0] * m
        res.leader_link = self.stats.summary()
        return res

    def _battery_failsafe(self, t: int) -> None:
        """An agent whose usable energy is spent (the env's drop-out) flies home on its reserve
        (RTL, at its own return altitude) and leaves the CommNet."""
        for i, v in enumerate(self.agents):
            if self.returning[i] or self.masked[i] or not self._flies(v) or v.battery_wh() > 0.0:
                continue
            self.returning[i] = True
            home_on_reserve(v, self.events, t, self.fleet)

    def _report(self, t: int) -> None:
        self.failsafes.observe(t)
        for uav, text in self.fence.take_breaches():
            self.events.add("geofence", text, t, f"uav_{uav}")

    # ------------------------------------------------------------ coming home

    def come_home(self) -> list[str]:
        """Every agent over its home at its own altitude, then down, one landing column at a time;
        returns the names of those unaccounted for (the pilot in command's are not)."""
        speed = move_speed_mps(self.cfg)
        alt_tol = max((t.altitude_m for t in self.tolerances.values()), default=tolerance.ALTITUDE_FLOOR_M)
        home = Homecoming(self.fleet, self.agents, self.events, self.cfg, speed, alt_tol,
                          self.result.steps, self.rules.lost_grace_s)  # fmt: skip
        self.unaccounted = [v.name for v in home.run()]
        return self.unaccounted

    # ------------------------------------------------------------ dry run

    def dry_run(self) -> list[str]:
        """The first decision, computed on the policy alone (no leader-link traffic) and listed as
        the commands it would send; nothing is sent."""
        p = self.p
        snap = self.snapshot(0, Energy.zeros(1, p.num_agents))
        snap.holder = model.allocate_world(p, snap)
        obs = model.observe(p, snap)
        leader = int(self.rng.integers(p.num_agents)) if self.scheme.has_leader else 0
        if self.fixed_actions is not None:
            actions = list(self.fixed_actions[0])
        elif self.policy is not None:
            actions = first_actions(self.policy, obs[0], leader)
        else:
            raise ValueError("a mission needs a policy or fixed actions")
        would = []
        for i, v in enumerate(self.agents):
            alt = self.cfg.survey_altitude_of(i)
            would.append(f"{v.name}: arm, take off to {alt:.0f} m ({v.flight.name})")
            target, new_res, _ = plan_action(p, snap.agent_xy[0, i], int(snap.res_idx[0, i]), int(actions[i]))
            if actions[i] >= 8:
                would.append(f"{v.name}: camera to {p.resolutions_p[new_res]}p (action {actions[i]})")
            else:
                admitted = self.fence.admit(i, float(target[0]), float(target[1]), alt, "dry-run")
                if admitted is None:  # not a finite position: nothing would be sent
                    would.append(f"{v.name}: no setpoint (action {actions[i]})")
                    continue
                x, y, a = admitted
                would.append(f"{v.name}: setpoint ({x:.1f}, {y:.1f}) m at {a:.0f} m (action {actions[i]})")
        for line in would:
            self.events.add("dry_run", f"not sent: {line}")
        return would

    # ------------------------------------------------------------ the record

    def summary(self) -> dict:
        """summary.json's content: the result, the events, and how battery and camera were read."""
        self.result.taken_over = [k.record() for k in self.failsafes.piloted]
        self.result.unaccounted = self.unaccounted
        return self.result.summary(links_record(self.agents, self.links))

    def close(self) -> None:
        self.fleet.close()
        if self.hub is not None:
            self.hub.stop()


def first_actions(actor: Actor, obs: np.ndarray, leader: int) -> list[int]:
    """Every agent's greedy action from its observation (M, D), as the actor protocol gives it with
    every message delivered: a CommNet agent (the proposed scheme's leader, every comp1 agent) acts
    on the mean of the others' messages (eq. 15). What a dry run shows, on any runtime."""
    m = len(obs)
    sends = np.stack([actor.message(obs[i], leader=i == leader) for i in range(m)])
    mean_of_others = (sends.sum(0) - sends) / max(m - 1, 1)
    return [
        actor.act_agent(
            obs[i], mean_of_others[i] if actor.scheme.net_for(i == leader) == "commnet" else None, i == leader
        )
        for i in range(m)
    ]


def _each(calls) -> None:
    """Call each of ``calls`` (a fleet wait's tick over several jobs)."""
    for call in calls:
        call()
