"""A surveillance mission flown through MAVLink: the env's decision loop, fed by telemetry.

Each decision step: telemetry snapshot -> ``model.observe`` (the env's own code)
-> policy, with the leader link over MAVLink -> a reposition alpha or beta away
(clipped to the map) or a camera resolution command -> wait one step of sim
time -> ``model.score_step`` on what the vehicles then report. The bridge never
touches the simulator: it hears and commands vehicles only over the wire, so
the same loop flies real PX4 or ArduPilot vehicles.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from acr_flight import model
from acr_flight.bridge import leader_link
from acr_flight.bridge.estimation import UserMap
from acr_flight.bridge.failsafe import FailsafeWatch, Geofence, altitude_tolerance_m, config_problems, vehicle_problems
from acr_flight.bridge.vehicle_link import LinkError, VehicleLink, mav
from acr_flight.config import MissionConfig
from acr_flight.model import Energy, World

if TYPE_CHECKING:  # annotations only: an onboard agent imports this module without torch or rerun
    from acr_flight.actor import Actor
    from acr_flight.replay.recording import MissionRecorder

#: A vehicle silent for this long in sim time is lost.
HEARTBEAT_LOST_S = 3.0
#: A vehicle reported this close to its waypoint is taken to be on it (see ``on_waypoints``).
ON_WAYPOINT_M = 2.0
#: Moves fly this much above the cruise speed, so that one, with its acceleration and braking,
#: ends inside its decision step (alpha is exactly one minute at cruise). The power model is
#: flat above cruise, so the energy of a step is unchanged.
MOVE_SPEED_FACTOR = 1.1


def on_waypoints(measured_xy: np.ndarray, waypoint_xy: np.ndarray | None, cfg: MissionConfig) -> np.ndarray:
    """The MDP's positions are the waypoints of its moves: an agent reported within
    ``ON_WAYPOINT_M`` (or 3 sigma of GPS noise) of its waypoint is placed on it, so fix
    quantisation and noise neither accumulate from step to step nor break the MDP's exact
    ties; one that is farther (blown off, failing) is placed where it reports."""
    if waypoint_xy is None:
        return measured_xy
    tol = max(ON_WAYPOINT_M, 3 * cfg.sim.gps_noise_sigma_m)
    on = np.linalg.norm(measured_xy - waypoint_xy, axis=-1) < tol
    return np.where(on[..., None], waypoint_xy, measured_xy)


def command_action(
    p: model.MdpParams,
    cfg: MissionConfig,
    link: VehicleLink,
    index: int,
    xy: np.ndarray,
    res_idx: int,
    action: int,
    pump,
) -> tuple[np.ndarray, int, float]:
    """Fly one agent's action: a reposition alpha or beta away (clipped to the map, at the agent's
    own survey altitude) or a camera resolution command. Returns the agent's new waypoint, its
    resolution index and the distance the MDP says it flies (``model.apply_actions``)."""
    target, new_res, flown = model.apply_actions(
        p, xy[None, None], np.array([[res_idx]]), np.array([[True]]), np.array([[action]])
    )
    if action >= 8:
        if new_res[0, 0] != res_idx:
            pct = 100.0 * new_res[0, 0] / max(p.num_resolutions - 1, 1)
            link.command(mav.MAV_CMD_SET_CAMERA_ZOOM, mav.ZOOM_TYPE_RANGE, pct, pump=pump)
    else:
        link.goto(
            *target[0, 0],
            cfg.survey_altitude_of(index),
            speed_mps=MOVE_SPEED_FACTOR * cfg.fleet.cruise_speed_mps,
            pump=pump,
        )
    return target[0, 0], int(new_res[0, 0]), float(flown[0, 0])


class Clock:
    """Sim time as the vehicles report it; in lockstep, the bridge advances it."""

    def __init__(self, links: list[VehicleLink], lockstep: bool, pump):
        self.links, self.lockstep, self.pump = links, lockstep, pump

    def now_s(self) -> float:
        return max(link.telemetry.sim_time_s for link in self.links)

    def advance(self, seconds: float, timeout_s: float = 30.0) -> float:
        """Let ``seconds`` of sim time pass. In lockstep, ask for it and wait until every link
        has said it got there (ACR_SIM_TIME), so no link's telemetry lags behind; a link that
        stays silent (cut) is waited for one second at most."""
        target = self.now_s() + seconds
        beats = [link.telemetry.heartbeats for link in self.links]
        start = time.monotonic()
        end = start + (timeout_s if self.lockstep else seconds * 2 + timeout_s)
        asked = -1.0
        heard = [l for l in self.links if l.heartbeat_age_s(self.now_s()) <= HEARTBEAT_LOST_S]
        while True:
            if self.lockstep and time.monotonic() - asked > 0.25:  # every link, again: one may be cut or lossy
                asked = time.monotonic()
                for link in self.links:
                    link.conn.mav.acr_sim_control_send(
                        advance_to_us=int(round(target * 1e6)), advance_by_us=0, target_system=0
                    )
            self.pump()
            reached = self.now_s() >= target - 1e-6
            if reached and (
                not self.lockstep
                or all(link.telemetry.sim_time_s >= target - 1e-6 for link in heard)
                or time.monotonic() - start > 1.0
            ):
                if self.lockstep:  # a burst's messages may arrive in any order: date its heartbeat at its end
                    for link, n in zip(self.links, beats):
                        if link.telemetry.heartbeats > n:
                            link.telemetry.heartbeat_sim_s = target
                return self.now_s()
            if time.monotonic() > end:
                raise LinkError(f"sim time did not reach {target:.1f} s (at {self.now_s():.1f} s)")
            time.sleep(0.0005)


@dataclass
class MissionResult:
    steps: int = 0
    support_rate: list[float] = field(default_factory=list)
    mean_resolution: list[float] = field(default_factory=list)
    users_per_agent: list[list[int]] = field(default_factory=list)
    users_per_uav: list[list[int]] = field(default_factory=list)
    holder: list[list[int]] = field(default_factory=list)
    rewards: list[list[float]] = field(default_factory=list)
    actions: list[list[int]] = field(default_factory=list)
    energy_wh: list[float] = field(default_factory=list)
    battery_wh: list[list[float]] = field(default_factory=list)
    agent_xy: list[list[list[float]]] = field(default_factory=list)  # per step, per agent, where it ended
    agent_alive: list[list[bool]] = field(default_factory=list)
    user_xy: list[list[float]] = field(default_factory=list)  # the users' last known positions
    leader: list[int | None] = field(default_factory=list)
    events: list[str] = field(default_factory=list)
    decision_overhead_s: list[float] = field(default_factory=list)
    leader_link: dict = field(default_factory=dict)

    def record(
        self, world: World, out: model.StepOutcome, actions, leader: int | None, recorder: MissionRecorder | None = None
    ) -> None:
        """Append decision step ``world.t`` as it ended (``world``, B = 1, holding ``out.holder``)."""
        m, alive = len(actions), world.agent_alive[0]
        self.steps = int(world.t[0])
        self.support_rate.append(float(out.support_rate[0]))
        self.mean_resolution.append(float(out.resolution_p[0][alive].mean()) if alive.any() else 0.0)
        self.users_per_agent.append(out.users_per_uav[0, :m].tolist())
        self.users_per_uav.append(out.users_per_uav[0].tolist())
        self.holder.append(out.holder[0].tolist())
        self.rewards.append(out.rewards.total[0].tolist())
        self.actions.append([int(a) for a in actions])
        self.battery_wh.append(world.battery_wh[0].tolist())
        self.agent_xy.append(world.agent_xy[0].round(2).tolist())
        self.agent_alive.append(alive.tolist())
        self.user_xy = world.user_xy[0].round(2).tolist()
        self.leader.append(leader)
        if recorder is not None:
            recorder.log_step(self.steps, world, float(out.support_rate[0]), leader, actions)

    def summary(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


class Mission:
    """M agent links (commanded) and K watched non-agent links (read-only)."""

    def __init__(
        self,
        cfg: MissionConfig,
        policy: Actor | None,
        agent_urls: list[str],
        watch_urls: list[str],
        *,
        lockstep: bool,
        seed: int = 0,
        scheme: str | None = None,
        recorder: MissionRecorder | None = None,
        fixed_actions: list[list[int]] | None = None,
        leader_deadline_s: float = 0.5,
        signing_key: bytes | None = None,
        control=None,
        fence: Geofence | None = None,
    ):
        """``control``: a backend that takes off and flies the agents instead of pymavlink
        (``px4_offboard.Px4Offboard``); ``fence`` defaults to the map and altitude limits."""
        self.cfg, self.policy = cfg, policy
        self.p = model.MdpParams.from_config(cfg)
        if len(agent_urls) != self.p.num_agents:
            raise ValueError(f"the config has {self.p.num_agents} agents but {len(agent_urls)} endpoints were given")
        self.scheme = scheme or (policy.scheme if policy else "comp2")
        self.users = UserMap(cfg.sim.detection_noise_sigma_m)
        self.agents = [
            VehicleLink(u, cfg, self.users, signing_key=signing_key, link_id=i) for i, u in enumerate(agent_urls)
        ]
        self.watched = [
            VehicleLink(u, cfg, signing_key=signing_key, link_id=len(agent_urls) + k) for k, u in enumerate(watch_urls)
        ]
        self.fence = fence or Geofence.from_config(cfg)
        self.fence.on_breach = self.event
        for i, link in enumerate(self.agents):
            link.index, link.fence = i, self.fence
        self.control = control
        self.failsafes = FailsafeWatch(self.p.num_agents)
        self.links = self.agents + self.watched
        self.clock = Clock(self.links, lockstep, self.pump)
        self.rng = np.random.default_rng(seed)
        self.recorder = recorder
        self.fixed_actions = fixed_actions
        self.leader_deadline_s = leader_deadline_s
        self.result = MissionResult()
        self.stats = leader_link.LinkStats()
        self.reassemblers = [leader_link.Reassembler() for _ in self.agents]
        self.lost = np.zeros(self.p.num_agents, dtype=bool)
        self.waypoint_xy: np.ndarray | None = None  # (M, 2) where each agent was sent
        self.returning = np.zeros(self.p.num_agents, dtype=bool)  # sent home on its battery reserve

    # ------------------------------------------------------------ plumbing

    def pump(self) -> None:
        for link in self.links:
            link.poll()

    def event(self, text: str) -> None:
        self.result.events.append(text)
        if self.recorder is not None:
            self.recorder.log_event(self.result.steps, text)

    def _wait(self, cond, what: str, sim_timeout_s: float, tick_s: float = 1.0) -> None:
        """Let sim time pass (in ticks) until ``cond()``; fail after ``sim_timeout_s``."""
        start = self.clock.now_s()
        while not cond():
            if self.clock.now_s() - start > sim_timeout_s:
                raise LinkError(f"timed out waiting for {what}")
            if self.clock.lockstep:
                self.clock.advance(tick_s)
            else:
                self.pump()
                time.sleep(0.01)

    # ------------------------------------------------------------ start and end

    def connect(self, timeout_s: float = 15.0) -> None:
        """Wait for every vehicle's heartbeat and position, and every agent's GPS fix report."""
        end = time.monotonic() + timeout_s
        while True:
            if self.clock.lockstep:
                self.clock.links[0].conn.mav.acr_sim_control_send(0, 200_000, 0)  # 0.2 s: let them talk
            time.sleep(0.02)
            self.pump()
            missing = [
                l.url
                for l in self.links
                if l.telemetry.sysid is None
                or l.telemetry.xy is None
                or (l in self.agents and l.telemetry.fix_type is None)
            ]
            if not missing:
                return
            if time.monotonic() > end:
                raise LinkError(f"no heartbeat and position within {timeout_s:.0f} s from: {', '.join(missing)}")

    def preflight(self) -> None:
        """Refuse to fly, before arming anything, when a vehicle is not ready."""
        problems = []
        for i, link in enumerate(self.agents):
            if (link.telemetry.fix_type or 0) < 3:
                problems.append(f"uav_{i}: no 3D position fix (fix_type {link.telemetry.fix_type})")
            if link.battery_wh() <= 0.0:
                problems.append(f"uav_{i}: no usable battery above the {self.cfg.energy.reserve_wh} Wh reserve")
            for mode in ("RTL", "LAND"):
                try:
                    link.mode_params(mode)
                except LinkError as e:
                    problems.append(str(e))
        problems += vehicle_problems(self.agents) + config_problems(self.cfg, self.fence)
        if problems:
            raise LinkError("preflight failed:\n  " + "\n  ".join(problems))

    def take_off(self) -> None:
        if self.control is not None:
            self.control.take_off(self)
            return
        for i, link in enumerate(self.agents):
            link.arm_and_take_off(self.cfg.survey_altitude_of(i), pump=self.pump)
        tol_m = altitude_tolerance_m(self.cfg)
        self._wait(
            lambda: all(
                abs(l.telemetry.rel_alt_m - self.cfg.survey_altitude_of(i)) < tol_m for i, l in enumerate(self.agents)
            ),
            "take-off to survey altitude",
            120.0,
        )
        # PX4 leaves its TAKEOFF mode for LOITER by itself once up: fly in the mode it settles in.
        try:
            self._wait(lambda: all(l.mode_name() != "TAKEOFF" for l in self.agents), "take-off mode to end", 10.0)
        except LinkError as e:
            self.event(str(e))
        for i, link in enumerate(self.agents):
            self.failsafes.fly_in(i, link.mode_name())
        self.event("all agents at survey altitude")

    def land(self) -> None:
        for i, link in enumerate(self.agents):
            if self.lost[i] or self.returning[i] or link.telemetry.failed:
                continue
            self.failsafes.expect(i, "RTL")
            try:
                link.rtl(pump=self.pump)
            except LinkError as e:
                self.event(f"uav_{i}: RTL not acknowledged ({e})")
        try:
            self._wait(
                lambda: all(
                    not l.telemetry.armed for i, l in enumerate(self.agents) if not (self.lost[i] or l.telemetry.failed)
                ),
                "landing",
                600.0,
                tick_s=5.0,
            )
            self.event("all agents landed")
        except LinkError as e:
            self.event(str(e))

    # ------------------------------------------------------------ the decision loop

    def snapshot(self, t: int, energy: Energy, holder: np.ndarray | None = None) -> World:
        """The world as the latest telemetry has it (B = 1; agents on their waypoints, see
        ``on_waypoints``), after ``t`` steps whose last cost ``energy``; ``holder`` is the
        allocation to carry (None: nobody held yet)."""
        p = self.p
        now = self.clock.now_s()
        for i, link in enumerate(self.agents):
            if not self.lost[i] and not link.telemetry.failed and not self._heard_recently(link, now):
                self.lost[i] = True
                self.event(f"step {self.result.steps}: uav_{i} lost (no heartbeat), masked")
        measured = on_waypoints(np.stack([l.position_xy() for l in self.agents]), self.waypoint_xy, self.cfg)
        alive = [
            not l.telemetry.failed and not self.lost[i] and not self.returning[i] for i, l in enumerate(self.agents)
        ]
        non_xy = np.stack([l.position_xy() for l in self.watched]) if self.watched else np.zeros((0, 2))
        return World(
            t=np.array([t]),
            agent_xy=measured[None],
            res_idx=np.array([[l.telemetry.resolution_index for l in self.agents]]),
            battery_wh=np.array([[l.battery_wh() for l in self.agents]]),
            agent_alive=np.array([alive]),
            energy=energy,
            non_agent_xy=non_xy[None],
            non_agent_alive=np.array([[self._heard_recently(l, now) for l in self.watched]], dtype=bool).reshape(1, -1),
            user_xy=self.users.positions(p.num_users)[None],
            holder=np.full((1, p.num_users), -1) if holder is None else holder,
        )

    def _heard_recently(self, link: VehicleLink, now_s: float) -> bool:
        return link.heartbeat_age_s(now_s) <= HEARTBEAT_LOST_S

    def choose_actions(self, t: int, obs: np.ndarray, alive: np.ndarray, leader: int | None) -> np.ndarray:
        """Every agent's action; the leader link's messages really cross the MAVLink links."""
        m = self.p.num_agents
        if self.fixed_actions is not None:
            return np.asarray(self.fixed_actions[t - 1])
        pol = self.policy
        if pol is None:
            raise ValueError("a mission needs a policy or fixed actions")
        if self.scheme == "comp2" or leader is None:
            return np.array([pol.act_agent(obs[i]) for i in range(m)])
        t0 = time.monotonic()
        members = [i for i in range(m) if alive[i] and i != leader]
        ll, links, dl = leader_link, self.agents, self.leader_deadline_s
        for i in members:
            ll.member_send(pol, links[i], obs[i], t, i, links[leader].target, self.stats)
        actions = np.full(m, 8)
        actions[leader] = ll.leader_act(
            pol,
            links[leader],
            self.reassemblers[leader],
            obs[leader],
            t,
            leader,
            members,
            {i: links[i].target for i in members},
            dl,
            self.pump,
            self.stats,
        )
        for i in members:
            actions[i] = ll.member_act(
                pol, links[i], self.reassemblers[i], obs[i], t, leader, dl, self.pump, self.stats
            )
        self.stats.round_trip_s.append(time.monotonic() - t0)
        return actions

    def send_actions(self, actions: np.ndarray, snap: World) -> np.ndarray:
        """Fly every live agent's action; returns the waypoints (M, 2)."""
        targets = snap.agent_xy[0].copy()
        for i, link in enumerate(self.agents):
            if snap.agent_alive[0, i]:
                try:
                    targets[i], _, _ = command_action(
                        self.p,
                        self.cfg,
                        link,
                        i,
                        snap.agent_xy[0, i],
                        int(snap.res_idx[0, i]),
                        int(actions[i]),
                        self.pump,
                    )
                except LinkError as e:  # retries are bounded: the mission goes on without this command
                    self.event(f"step {self.result.steps + 1}: uav_{i} command dropped ({e})")
        return targets

    def fly(self) -> MissionResult:
        p, res = self.p, self.result
        m = p.num_agents
        leader = None if self.scheme == "comp2" else int(self.rng.integers(m))
        snap = self.snapshot(0, Energy.zeros(1, m))
        self.waypoint_xy = snap.agent_xy[0].copy()
        holder = model.allocate_world(p, snap)
        energy = snap.energy
        if leader is not None:
            self.event(f"step 0: leader is uav_{leader}")
        for t in range(1, p.num_steps + 1):
            t_start = time.perf_counter()
            self.pump()
            self._battery_failsafe(t)
            self.failsafes.observe(self.agents, t, self.event)
            snap = self.snapshot(t - 1, energy, holder)
            alive = snap.agent_alive[0]
            if not alive.any():
                self.event(f"step {t}: no agent left")
                break
            if leader is not None and not alive[leader]:
                old, leader = leader, leader_link.next_leader(alive)
                self.event(f"step {t}: leader uav_{old} out, uav_{leader} takes over as leader")
            actions = self.choose_actions(t, model.observe(p, snap)[0], alive, leader)
            targets = self.send_actions(actions, snap)
            res.decision_overhead_s.append(time.perf_counter() - t_start)
            self.clock.advance(p.step_s)
            self.waypoint_xy = np.where(alive[:, None], targets, self.waypoint_xy)
            try:
                self._wait(
                    lambda: all(
                        np.linalg.norm(l.position_xy() - targets[i]) < 0.5
                        or l.telemetry.failed
                        or not self._heard_recently(l, self.clock.now_s())
                        for i, l in enumerate(self.agents)
                        if alive[i]
                    ),
                    "agents to reach their step targets",
                    0.25 * p.step_s,
                    tick_s=1.0,
                )
            except LinkError as e:  # scored where they report (see on_waypoints); the mission goes on
                self.event(f"step {t}: {e}")
            after = self.snapshot(t, energy)
            flown = np.linalg.norm(after.agent_xy - snap.agent_xy, axis=-1)
            after.energy = energy = Energy(*model.step_energy_wh(p, flown, after.res_idx, snap.agent_alive))
            out = model.score_step(p, after, snap.agent_alive)
            after.holder = holder = out.holder
            self._record(after, out, actions, leader)
        res.energy_wh = [float(p.battery_wh - l.battery_wh()) for l in self.agents]
        res.leader_link = {
            "sent_chunks": self.stats.sent,
            "received": self.stats.received,
            "missing_at_deadline": self.stats.missing_at_deadline,
            "fallbacks": self.stats.fallbacks,
            "round_trip_p50_s": _pct(self.stats.round_trip_s, 50),
            "round_trip_p99_s": _pct(self.stats.round_trip_s, 99),
        }
        return res

    def _battery_failsafe(self, t: int) -> None:
        """An agent whose usable energy is spent (the env's drop-out) flies home on its reserve
        and leaves the CommNet."""
        for i, link in enumerate(self.agents):
            if self.returning[i] or link.telemetry.failed or self.lost[i]:
                continue
            if link.battery_wh() <= 0.0:
                self.returning[i] = True
                self.event(f"step {t}: uav_{i} battery at reserve: RTL, masked")
                self.failsafes.expect(i, "RTL")
                try:
                    link.rtl(pump=self.pump)
                except LinkError as e:
                    self.event(f"step {t}: uav_{i} RTL not acknowledged ({e})")

    def _record(self, world: World, out: model.StepOutcome, actions, leader) -> None:
        self.result.record(world, out, actions, leader, self.recorder)
        for k in range(len(self.watched)):
            if not world.non_agent_alive[0, k] and f"non_agent_{k} failed" not in " ".join(self.result.events):
                self.event(f"step {int(world.t[0])}: non_agent_{k} failed (heartbeat lost)")

    def run(self, land: bool = True) -> MissionResult:
        """Connect, preflight, take off, fly every decision step, and (by default) come home."""
        self.connect()
        self.preflight()
        self.take_off()
        result = self.fly()
        if land:
            self.land()
        return result

    def close(self) -> None:
        if self.control is not None:
            self.control.close()
        for link in self.links:
            link.close()


def _pct(xs: list[float], q: float) -> float | None:
    return float(np.percentile(xs, q)) if xs else None


def write_summary(result: MissionResult, out_dir: Path, extra: dict | None = None) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "summary.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({**result.summary(), **(extra or {})}, indent=1))
    tmp.replace(path)
    return path
