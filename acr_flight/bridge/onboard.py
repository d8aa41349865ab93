"""One UAV's onboard agent (its companion computer), for missions flown as separate processes.

The agent owns its own vehicle's MAVLink link and its radio on the mesh, nothing else. What it
knows of the fleet it hears on the mesh: the other agents' ACR_AGENT_STATE, and the ground
station's briefings of the users and the non-agent UAVs. With that it builds the very
observation the env builds (``model.observe``), runs its part of the scheme - the leader's
CommNet on the mean of the members' embeddings, or a member's DNN - with the embeddings crossing
process boundaries as ACR_LEADER_EMBEDDING, and flies its action.

Steps are the ground station's decision steps (its briefings). The agents form up first: each
announces the first step it can fly, and the mission starts one step after the latest. A leader
that goes silent is replaced within the step by the lowest-index agent still heard, which every
agent computes alike. An agent whose vehicle the pilot in command takes over (``authority``) sends
that vehicle nothing more and says so on the mesh (ACR_AGENT_TAKEN_OVER): the others count it
out, elect a new leader if it led, and do not wait for it in their landing columns. At the end
each flies over its home at its own altitude and lands once every agent below it in its landing
column has said it landed (or went silent).

The agent's record is its report (JSON lines): a row per step as it opened, and a closing record
(its events with their wall times, the setpoints it sent, how it came home, its vehicle's part of
summary.json). ``merge_reports`` makes of the reports the record the central loop keeps, every
fleet-wide event said once, by the same code as the central loop's.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from acr_flight import model
from acr_flight.bridge import leader_link, lifecycle, tolerance
from acr_flight.bridge.actions import command_action, home_on_reserve, move_speed_mps, on_waypoints, say_settled
from acr_flight.bridge.backends import Orders
from acr_flight.bridge.clock import Deadline
from acr_flight.bridge.estimation import UserMap
from acr_flight.bridge.events import Event, EventLog
from acr_flight.bridge.failsafe import (
    FailsafeWatch,
    Geofence,
    Setpoint,
    config_problems,
    non_agent_failures,
    outside_problems,
    vehicle_problems,
)
from acr_flight.bridge.fleet import Fleet
from acr_flight.bridge.homecoming import OVER_HOME_M, PAD_SEPARATION_M, say_down
from acr_flight.bridge.mesh import MeshLink
from acr_flight.bridge.preflight import accuracy_problems, agent_problems, apply_settings, say_camera, users_problems
from acr_flight.bridge.record import MissionResult, energy_delta_wh, links_record, merge_links_records
from acr_flight.bridge.takeoff import ARM_TIMEOUT_S, CLIMB_TIMEOUT_S, TakeOff, say_airborne
from acr_flight.bridge.vehicle import Vehicle
from acr_flight.bridge.waits import CONNECT_TIMEOUT_S, READY_TIMEOUT_S
from acr_flight.bridge.wire import LinkError, mav
from acr_flight.config import MissionConfig
from acr_flight.model import Energy, World

if TYPE_CHECKING:
    from acr_flight.actor import Actor

log = logging.getLogger(__name__)

NO_ACTION = 255
#: Each agent's deadline (its own vehicle time) for the others' states and for the leader link: a
#: sixth of a decision step, so that agents a free-running simulator serves on a loaded host meet.
EXCHANGE_DEADLINE_S = 10.0


class OnboardAgent:
    def __init__(
        self,
        cfg: MissionConfig,
        policy: Actor,
        index: int,
        url: str,
        *,
        mesh_url: str,
        autopilot: str | None = None,
        leader: int | None,
        report: Path,
        signing_key: bytes | None = None,
        tlog: Path | None = None,
        mesh_tlog: Path | None = None,
        deadline_s: float = EXCHANGE_DEADLINE_S,
    ):
        """``tlog``, ``mesh_tlog``: where the vehicle's and the mesh link's frames go (None: not written)."""
        self.cfg, self.policy, self.index = cfg, policy, index
        self.p = model.MdpParams.from_config(cfg)
        self.scheme = policy.scheme
        self.leader = leader if self.scheme.has_leader else None
        self.users = UserMap(cfg.sim.detection_noise_sigma_m)
        self.fence = Geofence.from_config(cfg)
        self.vehicle = Vehicle(
            f"uav_{index}",
            url,
            cfg,
            users=self.users,
            orders=Orders(index, self.fence),
            autopilot=autopilot,
            signing_key=signing_key,
            tlog=tlog,
        )
        self.fleet = Fleet([self.vehicle], [], lockstep=False)
        self.mesh_url, self.signing_key, self.mesh_tlog = mesh_url, signing_key, mesh_tlog
        self._mesh: MeshLink | None = None  # joined at preflight, once the vehicle's system id is known
        self.report = Path(report)
        self.deadline_s = deadline_s
        self.stats = leader_link.LinkStats()
        self.link_end: leader_link.LinkEnd | None = None  # with the mesh
        self.events = EventLog()
        self.failsafes = FailsafeWatch([self.vehicle], self.events)
        self.waypoint: np.ndarray | None = None
        self.tol: tolerance.Tolerances | None = None  # from this vehicle's reports, at preflight
        self.e_b = self.e_c = 0.0
        self.returning = False
        self.landed = False
        self.result = MissionResult()  # only ``steps``: the agent's record is its report (``merge_reports``)
        self.unaccounted: list[str] = []
        self.reporting = False  # the report is this mission's (``prepare`` began it)
        self.airborne_wall_s: float | None = None  # when it reached the start point (Unix seconds)
        self.came_home = False

    # ------------------------------------------------------------ plumbing

    def pump(self) -> None:
        self.fleet.pump()

    @property
    def briefing_step(self) -> int:
        return max(self.vehicle.inbox.briefing_step, self._mesh.inbox.briefing_step if self._mesh else -1)

    @property
    def mesh(self) -> MeshLink:
        """This agent's radio on the mesh (``prepare`` joins it)."""
        if self._mesh is None:
            raise LinkError(f"{self.vehicle.name}: not on the radio mesh yet")
        return self._mesh

    def _deadline(self) -> Deadline:
        return Deadline(self.vehicle.state.clock, self.deadline_s, 10 * self.deadline_s + 2.0)

    def _write(self, record: dict) -> None:
        with self.report.open("a") as f:
            f.write(json.dumps(record) + "\n")

    def _uav_briefings(self) -> dict:
        """The ground station's latest ACR_UAV_BRIEFING of each non-agent UAV, heard on either link."""
        return {**self.vehicle.inbox.uav_briefing, **self.mesh.inbox.uav_briefing}

    def _in_mission(self) -> bool:
        """Neither gone home on its reserve nor handed to the pilot in command."""
        return not self.returning and not self.vehicle.taken_over

    def _own_xy(self) -> np.ndarray:
        return on_waypoints(self.vehicle.position_xy(), self.waypoint, self.tol.arrival_m if self.tol else 0.0)

    def _broadcast_state(self, step: int, ready_step: int = 0, action: int = NO_ACTION) -> None:
        xy = self._own_xy()
        if self.vehicle.taken_over:
            flags = mav.ACR_AGENT_TAKEN_OVER
        else:
            flags = mav.ACR_AGENT_RETURNING if self.returning else mav.ACR_AGENT_OPERATING
        if self.landed:
            flags |= mav.ACR_AGENT_LANDED
        self.mesh.mav.acr_agent_state_send(
            step=step,
            ready_step=ready_step,
            x_m=float(xy[0]),
            y_m=float(xy[1]),
            battery_wh=float(self.vehicle.battery_wh()),
            e_b_wh=float(self.e_b),
            e_c_wh=float(self.e_c),
            target_system=0,
            target_component=0,
            sender=self.index,
            resolution_index=self.vehicle.camera.resolution_index,
            flags=flags,
            action=action,
        )

    # ------------------------------------------------------------ start

    @property
    def agents(self) -> list[Vehicle]:
        """The vehicles this process commands: its own (``lifecycle``'s view of a mission)."""
        return [self.vehicle]

    def prepare(self, connect_timeout_s: float = CONNECT_TIMEOUT_S, briefing=None, dry_run: bool = False) -> None:
        """Heartbeat, streams, the mesh, readiness and this agent's preflight (the same checks as
        the central loop's, the users' briefing included); nothing armed yet. The users come from
        the ground station on the mesh, or from ``briefing``."""
        self.report.parent.mkdir(parents=True, exist_ok=True)
        self.report.write_text("")
        self.reporting = True
        v = self.vehicle
        self.fleet.connect(connect_timeout_s)
        v.choose_flight()
        self.fleet.request_streams()
        self._mesh = MeshLink(self.mesh_url, v.sysid, self.users, self.p.step_s, self.signing_key, tlog=self.mesh_tlog)
        self.fleet.add_mesh(self._mesh)
        self.link_end = leader_link.LinkEnd(self._mesh, self.pump, self.stats)
        self.fleet.settle([v.camera.discover()])
        if not self.fleet.wait(lambda: not v.ready_problems(), "readiness", READY_TIMEOUT_S, quiet=True):
            raise LinkError(f"{v.name}: preflight failed: {'; '.join(v.ready_problems())}")
        v.refuse_shared_link()  # heard since connecting
        tols, accuracy = accuracy_problems([v], self.cfg)
        self.tol = tols.get(v.name)
        margins = {v.name: self.tol.fence_margin_m} if self.tol else None
        say_camera(self.events, v)
        problems = agent_problems(v) + accuracy + vehicle_problems([v]) + outside_problems([v], self.fence, margins)
        problems += config_problems(self.cfg, self.fence)
        if briefing is not None:
            for uid, xy in enumerate(briefing):
                self.users.observe(uid, xy, 0.0)
        problems = problems or users_problems(self.fleet, self.users, self.p)
        problems = problems or ([] if dry_run else apply_settings(self.fleet, [v], self.cfg))
        if problems:
            raise LinkError("preflight failed: " + "; ".join(problems))
        self.fleet.settle(v.camera.request_status())

    def take_off(self) -> None:
        self.failsafes.step = 0  # a handover from here on is put at step 0: before the first decision
        start, speed, tol = self.p.start_xy, move_speed_mps(self.cfg), self.tol
        if tol is None:
            raise LinkError(f"{self.vehicle.name}: no tolerances: take-off before preflight")
        alt = self.cfg.survey_altitude_of(self.index)
        climb = TakeOff(self.vehicle, alt, tol.altitude_m, start, speed, tol.arrival_m)
        self.fleet.wait(lambda: climb.done, "take-off", ARM_TIMEOUT_S + CLIMB_TIMEOUT_S, quiet=True, on_tick=climb.step)
        if climb.phase not in ("done", "taken_over"):
            raise LinkError(climb.error or f"{self.vehicle.name}: take-off unfinished ({climb.phase})")
        self.waypoint = np.array(start)
        self.airborne_wall_s = time.time()

    def form_up(self) -> int:
        """Agree with the other agents on the first step; returns it.

        The first step is one after the latest agent's ready step. An agent that has heard
        everyone goes on announcing its ready step until that first step comes, so a peer that
        missed its first announcements (datagrams do get lost) still hears it in time.
        """
        ready = self.briefing_step + 1
        m = self.p.num_agents
        start = None

        def formed() -> bool:
            nonlocal start
            self._broadcast_state(0, ready_step=ready)
            peers = {i: s for i, s in self.mesh.inbox.peer_states.items() if s.step == 0}
            if start is None and len(peers) + 1 >= m:
                start = max([ready] + [s.ready_step for s in peers.values()]) + 1
                if self.briefing_step >= start:
                    raise LinkError(f"uav_{self.index}: formed up too late for step {start}")
            return start is not None and self.briefing_step >= start

        if not self.fleet.wait(formed, "the other agents", 4 * self.p.step_s + 120.0, quiet=True, tick_s=0.05):
            heard = sorted(i for i, s in self.mesh.inbox.peer_states.items() if s.step == 0)
            raise LinkError(f"uav_{self.index}: only heard agents {heard} while forming up")
        assert start is not None  # formed() holds only once start is set
        return start

    # ------------------------------------------------------------ one decision step

    def _fleet_picture(self, t: int) -> World:
        """The world (B = 1) after ``t - 1`` steps, from own telemetry, peers' states and the
        briefings. Only this agent's own energy terms are observed; others' are left at zero."""
        p, m, k = self.p, self.p.num_agents, self.p.num_non_agents
        xy = np.zeros((m, 2))
        res = np.zeros(m, dtype=np.int64)
        alive = np.zeros(m, dtype=bool)
        battery = np.zeros(m)
        for i, s in self.mesh.inbox.peer_states.items():
            if s.step == t and 0 <= i < m:
                xy[i] = (s.x_m, s.y_m)
                res[i] = s.resolution_index
                alive[i] = bool(s.flags & mav.ACR_AGENT_OPERATING)
                battery[i] = s.battery_wh
        i, v = self.index, self.vehicle
        xy[i], res[i], alive[i] = self._own_xy(), v.camera.resolution_index, self._in_mission()
        battery[i] = v.battery_wh()
        energy = Energy.zeros(1, m)
        energy.flight_wh[0, i], energy.camera_wh[0, i] = self.e_b, self.e_c
        na_xy = np.zeros((k, 2))
        na_alive = np.zeros(k, dtype=bool)
        for j, b in self._uav_briefings().items():
            if 0 <= j < k:
                na_xy[j] = (b.x_m, b.y_m)
                na_alive[j] = bool(b.alive)
        world = World.of(
            t=[t - 1],
            agent_xy=xy[None],
            res_idx=res[None],
            battery_wh=battery[None],
            agent_alive=alive[None],
            energy=energy,
            non_agent_xy=na_xy[None],
            non_agent_alive=na_alive[None],
            user_xy=self.users.positions(p.num_users)[None],
        )
        world.holder = model.allocate_world(p, world)
        return world

    def _act(self, t: int, obs: np.ndarray, alive: np.ndarray) -> int:
        """This agent's part of the scheme, with the leader link over the mesh."""
        pol, me, lead = self.policy, self.index, self.leader
        if lead is None:
            return pol.act_agent(obs)
        end = self.link_end
        if end is None:
            raise LinkError(f"{self.vehicle.name}: not on the radio mesh yet")
        peers = end.mesh.inbox.peer_states
        if me != lead:
            end.send_to_leader(pol, obs, t, me, peers[lead].get_srcSystem() if lead in peers else 0)
            return end.follow(pol, obs, t, lead, self._deadline())
        members = {int(i): peers[i].get_srcSystem() if i in peers else 0 for i in np.flatnonzero(alive) if i != lead}
        return end.lead(pol, obs, t, me, members, self._deadline())

    def step(self, t: int) -> None:
        """Decision step ``t``, or (``t`` past the last) the look at where the last one ended: as
        the central loop's, nothing is decided then and no event is put at a step the mission has not."""
        p, v = self.p, self.vehicle
        opened_s = time.time()  # the ground station's step has come: the last one ended
        ended_alive = self._in_mission()  # as the last step ended, before this one's failsafes
        decides = t <= p.num_steps
        if decides:
            self.failsafes.observe(t)
            if self._in_mission() and v.battery_wh() <= 0:
                self.returning = True
                home_on_reserve(v, self.events, t, self.fleet)
        self._broadcast_state(t)
        m = p.num_agents
        self.fleet.wait(
            lambda: sum(s.step >= t for s in self.mesh.inbox.peer_states.values()) >= m - 1,
            "the other agents' states",
            self.deadline_s,
            quiet=True,
        )
        snap = self._fleet_picture(t)
        alive = snap.agent_alive[0]
        if decides:
            self.leader = leader_link.hand_over(self.leader, alive, self.events, t)
        me = self.index
        record = {
            "t": t,
            "uav": me,
            "wall_s": opened_s,
            "x_m": float(snap.agent_xy[0, me, 0]),
            "y_m": float(snap.agent_xy[0, me, 1]),
            "res_idx": int(snap.res_idx[0, me]),
            "battery_wh": float(v.battery_wh()),
            "consumed_wh": v.consumed_wh(),
            "alive": bool(alive[me]),
            "ended_alive": ended_alive,
            "e_b_wh": self.e_b,
            "e_c_wh": self.e_c,
            "leader": self.leader,
            "peers_heard": [int(i) for i in np.flatnonzero(alive)],
            "non_agent_xy": snap.non_agent_xy[0].tolist(),
            "non_agent_alive": snap.non_agent_alive[0].tolist(),
            "non_agent_known": sorted(j for j in self._uav_briefings() if 0 <= j < p.num_non_agents),
            "user_xy": snap.user_xy[0].tolist(),
        }
        if not alive[me] or not decides:
            self._write({**record, "action": None})
            return
        obs = model.observe(p, snap)
        action = self._act(t, obs[0, me], alive)
        self.waypoint, new_res, flown, pending = command_action(
            p, self.cfg, v, me, snap.agent_xy[0, me], int(snap.res_idx[0, me]), action
        )
        self.fleet.settle([pending])
        if say_settled(v, pending, self.events, t):
            new_res = v.camera.resolution_index
        eb, ec = model.step_energy_wh(p, np.array([flown]), np.array([new_res]), np.array([True]))
        self.e_b, self.e_c = float(eb[0]), float(ec[0])
        self._write({**record, "action": int(action)})

    # ------------------------------------------------------------ the whole mission

    def fly(self) -> MissionResult:
        """Form up with the other agents, then fly every decision step (and one look at where the
        last ended); ``lifecycle.fly`` runs it, the same lifecycle as the central loop's."""
        start = self.form_up()
        for t in range(1, self.p.num_steps + 2):
            k = start + t - 1
            self.fleet.wait(lambda: self.briefing_step >= k, f"ground-station step {k}", 2 * self.p.step_s + 30.0)
            self.step(t)
            self.result.steps = min(t, self.p.num_steps)
        return self.result

    def come_home(self) -> list[str]:
        """Home and down (``land``); returns this agent's name if it was not seen landed (a vehicle
        the pilot in command has is not unaccounted for)."""
        self.came_home = True
        self.land()
        v = self.vehicle
        self.unaccounted = [] if self.landed or v.taken_over or not v.state.armed else [v.name]
        return self.unaccounted

    def dry_run(self) -> list[str]:
        return []

    def land(self) -> None:
        """Over home at its own altitude, then down once every agent below it in its landing column
        has said it landed (or has been silent for a step): the distributed form of
        ``homecoming``. The vehicle's own RTL if its link fails."""
        v, alt = self.vehicle, self.cfg.survey_altitude_of(self.index)
        self.returning = True
        if v.taken_over:
            self._broadcast_state(self.p.num_steps + 2)
            return
        assert v.state.home is not None  # preflight waits for it (``ready_problems``)
        home = v.state.home.xy
        speed = move_speed_mps(self.cfg)
        try:
            self.fleet.settle([v.flight.goto(*home, alt, speed, via="home")])

            def over_home() -> bool:
                self._broadcast_state(self.p.num_steps + 2)
                return math.dist(v.position_xy(), home) < OVER_HOME_M

            self.fleet.wait(over_home, "home", 600.0, tick_s=0.2)

            def column_clear() -> bool:
                self._broadcast_state(self.p.num_steps + 2)
                return all(
                    s.flags & (mav.ACR_AGENT_LANDED | mav.ACR_AGENT_TAKEN_OVER)
                    or s.sender > self.index  # higher agents fly higher (survey altitudes rise with the index)
                    or math.dist((s.x_m, s.y_m), home) > PAD_SEPARATION_M
                    for s in self.mesh.inbox.peer_states.values()
                )

            self.fleet.wait(column_clear, "the agents below to land", self.p.step_s, quiet=True, tick_s=0.2)
            self.fleet.settle([v.flight.land()])
            self.fleet.wait(lambda: not v.state.armed or v.taken_over, "landing", 600.0)
            if v.taken_over:
                return
            self.landed = True
            v.authority.release()
            for _ in range(20):  # say it a few times: datagrams get lost
                self._broadcast_state(self.p.num_steps + 2)
                self.fleet.sleep(0.5)
        except LinkError as e:
            log.warning("%s: landing not watched (%s): RTL", v.name, e)
            v.flight.rtl()  # withheld by the commander if the pilot in command has it
            self.pump()

    def close(self) -> None:
        """The report's closing record, on every way out of a mission begun (refused, flown,
        interrupted, failed), then the links."""
        if self.reporting:
            self._write(
                {
                    "t": "end",
                    "uav": self.index,
                    "wall_s": time.time(),
                    "events": [{**e.record(), "wall_s": e.wall_s} for e in self.events.events],
                    "leader_link": self.stats.summary(),
                    "tolerances": self.tol.record() if self.tol else None,
                    "taken_over": [k.record() for k in self.failsafes.piloted],
                    "setpoints": [s.__dict__ for s in self.fence.log],
                    "links": links_record([self.vehicle], [self.vehicle]),
                    "airborne_wall_s": self.airborne_wall_s,
                    "came_home": self.came_home,
                    "unaccounted": self.unaccounted,
                }
            )
            self.reporting = False
        self.fleet.close()


@dataclass
class MergedMission:
    """A distributed mission as the central loop records it: ``result`` (steps, events, the
    agents' records), ``links`` (``record.links_record`` of every process's vehicles) and the
    setpoints every agent sent, in the order sent."""

    result: MissionResult
    links: dict
    setpoints: list[Setpoint]

    def summary(self) -> dict:
        """summary.json's content, with the central run's keys."""
        return self.result.summary(self.links)


def merge_reports(
    cfg: MissionConfig,
    report_paths: list[Path],
    recorder=None,
    *,
    leader: int | None = None,
    links: list[dict] | None = None,
) -> MergedMission:
    """Score a distributed mission from its agents' reports, with the env's own ``score_step``.

    Each agent wrote, per step t, its state as the step opened and the action it took; the state
    at t + 1 is where step t ended (``ended_alive``: still in the mission then, before step t + 1's
    failsafes, as the central loop scores it). ``leader``: the mission's first (None for comp2). ``links``:
    ``record.links_record`` of vehicles other processes heard (the ground side's non-agents).

    Each agent said what happened to its own vehicle; what concerns the fleet is said here once,
    by the central loop's own code, from the merged steps: the first leader and each handover
    (the leader most acting agents followed), non-agent failures, airborne and landed. An event
    every agent logged alike (an emergency) is kept once. Every event goes to ``recorder`` at
    the wall time it happened.
    """
    p, m = model.MdpParams.from_config(cfg), cfg.fleet.num_agents
    rows: dict[int, dict[int, dict]] = {}
    ends: dict[int, dict] = {}
    for path in report_paths:
        for line in Path(path).read_text().splitlines():
            r = json.loads(line)
            if r["t"] == "end":
                ends[r["uav"]] = r
            else:
                rows.setdefault(r["t"], {})[r["uav"]] = r
    result = MissionResult()
    fleet_events = EventLog()  # said here, each at the wall time it happened
    steps = sorted(t for t in rows if t + 1 in rows)
    if leader is not None and rows:
        leader_link.say_leader(fleet_events, leader, min(r["wall_s"] for r in rows[min(rows)].values()))
    known: set[int] = set()  # the non-agents briefed so far
    for t in steps:
        before, after = rows[t], rows[t + 1]
        any_after = next(iter(after.values()))
        ended_s = min(r["wall_s"] for r in after.values())

        def column(rs, key, default):
            return np.array([[rs[i][key] if i in rs else default for i in range(m)]])

        world = World.of(
            t=[t],
            agent_xy=[[[after[i]["x_m"], after[i]["y_m"]] if i in after else [0.0, 0.0] for i in range(m)]],
            res_idx=column(after, "res_idx", 0),
            battery_wh=column(after, "battery_wh", 0.0),
            agent_alive=column(after, "ended_alive", False),
            energy=Energy(column(after, "e_b_wh", 0.0), column(after, "e_c_wh", 0.0)),
            non_agent_xy=[any_after["non_agent_xy"]],
            non_agent_alive=[any_after["non_agent_alive"]],
            user_xy=[any_after["user_xy"]],
        )
        acted = [i for i in range(m) if i in before and before[i]["action"] is not None]
        operating = column(before, "alive", False).astype(bool) & np.isin(np.arange(m), acted)[None]
        out = model.score_step(p, world, operating)
        world.holder = out.holder
        actions = [before[i]["action"] if i in acted else 8 for i in range(m)]
        followed = _most_followed([before[i]["leader"] for i in acted])
        if leader is not None and followed is not None and followed != leader:
            leader_link.say_handover(fleet_events, leader, followed, t, min(before[i]["wall_s"] for i in acted))
        leader = followed if followed is not None else leader
        measured = [
            energy_delta_wh(after[i].get("consumed_wh"), before[i].get("consumed_wh"))
            if i in after and i in before
            else None
            for i in range(m)
        ]
        result.record(world, out, actions, leader, recorder, measured, ended_s)
        known.update(j for r in after.values() for j in r["non_agent_known"])
        non_agent_failures(fleet_events, world, known, ended_s)
    result.energy_wh = np.sum(result.energy_model_wh, axis=0).round(4).tolist() if steps else [0.0] * m
    _closing(result, ends, rows, fleet_events, m)
    events = EventLog(recorder, result.events)
    for e in sorted(_agents_events(ends) + fleet_events.events, key=lambda e: e.wall_s):
        events.add(e.kind, e.text, e.step, e.uav, wall_s=e.wall_s)
    setpoints = sorted((Setpoint(**s) for r in ends.values() for s in r["setpoints"]), key=lambda s: s.wall_s)
    merged_links = merge_links_records([ends[i]["links"] for i in sorted(ends)] + (links or []))
    return MergedMission(result, merged_links, setpoints)


def _most_followed(leaders: list[int | None]) -> int | None:
    """The leader most agents followed at a step (the lowest index of a tie); None: none followed."""
    counts = Counter(x for x in leaders if x is not None)
    return min(counts, key=lambda x: (-counts[x], x)) if counts else None


def _closing(result: MissionResult, ends: dict[int, dict], rows: dict, fleet_events: EventLog, m: int) -> None:
    """From the agents' closing records: the tolerances, handovers, leader-link totals and who is
    unaccounted for (an agent that flew steps and wrote no closing record too), and the fleet's
    airborne and landed events as the central loop says them."""
    link_totals: dict[str, int] = {}
    for i in sorted(ends):
        r = ends[i]
        if r["tolerances"]:
            result.tolerances[f"uav_{i}"] = r["tolerances"]
        result.taken_over.extend(r["taken_over"])
        for key, n in r["leader_link"].items():
            if isinstance(n, int):
                link_totals[key] = link_totals.get(key, 0) + n
    result.leader_link = link_totals
    flew = {i for step in rows.values() for i in step}
    result.unaccounted = [
        f"uav_{i}" for i in range(m) if (f"uav_{i}" in ends[i]["unaccounted"] if i in ends else i in flew)
    ]
    airborne = [r["airborne_wall_s"] for r in ends.values()]
    if len(ends) == m and None not in airborne:
        say_airborne(fleet_events, max(airborne))
    home = [r for r in ends.values() if r["came_home"]]
    if home:
        piloted = [k["uav"] for k in result.taken_over]
        say_down(fleet_events, result.unaccounted, piloted, result.steps, max(r["wall_s"] for r in home))


def _agents_events(ends: dict[int, dict]) -> list[Event]:
    """What each agent said of its own vehicle, and once what several said alike of the fleet (an
    emergency); their leader events are left to the merge, which says the leader the fleet followed."""
    said = sorted(
        (Event(e["kind"], e["step"], e["uav"], e["text"], e["wall_s"]) for r in ends.values() for e in r["events"]),
        key=lambda e: e.wall_s,
    )
    out, fleet_wide = [], set()
    for e in said:
        if e.kind == "leader" or (e.uav is None and (e.kind, e.text) in fleet_wide):
            continue
        if e.uav is None:
            fleet_wide.add((e.kind, e.text))
        out.append(e)
    return out


def distributed_outcome(
    codes: dict[str, int | None], why: dict[str, str], interrupted: bool, unaccounted: list[str]
) -> lifecycle.Outcome:
    """How a mission of one process per agent ended, as ``lifecycle.fly`` says it of one process:
    ``codes`` each agent's exit status (by name), ``why`` a failed agent's last word. Ctrl-C on the
    ground side is an interruption; every agent refused, a refusal (nothing armed anywhere); any
    agent failed or refused, a failure (the others flew without it); then unaccounted, or flown."""
    error = "; ".join(f"{name}: {text}" for name, text in why.items()) or None
    if interrupted:
        return lifecycle.Outcome(lifecycle.EXIT_INTERRUPTED, interrupted=True)
    if codes and all(c == lifecycle.EXIT_REFUSED for c in codes.values()):
        return lifecycle.Outcome(lifecycle.EXIT_REFUSED, error=error, refused=True)
    if any(c not in (lifecycle.EXIT_FLOWN, lifecycle.EXIT_UNACCOUNTED) for c in codes.values()):
        return lifecycle.Outcome(lifecycle.EXIT_FAILED, error=error)
    if unaccounted:
        return lifecycle.Outcome(lifecycle.EXIT_UNACCOUNTED, error=f"unaccounted for: {', '.join(unaccounted)}")
    return lifecycle.Outcome(lifecycle.EXIT_FLOWN)
