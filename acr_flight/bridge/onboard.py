"""One UAV's onboard agent (its companion computer), for missions flown as separate processes.

The agent owns its own vehicle's MAVLink link and nothing else. What it knows
of the fleet it hears: the other agents' ACR_AGENT_STATE over the radio mesh,
the non-agent UAVs and the users from the ground station's briefings. With that
it builds the very observation the env builds (``model.observe``), runs its part
of the scheme - the leader's CommNet on the mean of the members' embeddings, or
a member's DNN - with the embeddings crossing process boundaries as
ACR_LEADER_EMBEDDING, and flies its action.

Steps are the ground station's decision steps (the simulator's, in sim time).
The agents form up first: each announces the first step it can fly, and the
mission starts one step after the latest. A leader that goes silent is replaced
within the step by the lowest-index agent still heard, which every agent
computes alike.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from acr_flight import model
from acr_flight.bridge import leader_link
from acr_flight.bridge.estimation import UserMap
from acr_flight.bridge.mission import command_action, on_waypoints
from acr_flight.bridge.vehicle_link import LinkError, VehicleLink, mav
from acr_flight.config import MissionConfig
from acr_flight.model import Energy, World

if TYPE_CHECKING:
    from acr_flight.actor import Actor

NO_ACTION = 255


class OnboardAgent:
    def __init__(
        self,
        cfg: MissionConfig,
        policy: Actor,
        index: int,
        url: str,
        *,
        leader: int | None,
        report: Path,
        state_deadline_s: float = 0.3,
        leader_deadline_s: float = 0.3,
    ):
        self.cfg, self.policy, self.index = cfg, policy, index
        self.p = model.MdpParams.from_config(cfg)
        self.scheme = policy.scheme
        self.leader = None if self.scheme == "comp2" else leader
        self.users = UserMap(cfg.sim.detection_noise_sigma_m)
        self.link = VehicleLink(url, cfg, self.users, source_system=200 + index)
        self.report = Path(report)
        self.state_deadline_s, self.leader_deadline_s = state_deadline_s, leader_deadline_s
        self.reassembler = leader_link.Reassembler()
        self.stats = leader_link.LinkStats()
        self.waypoint: np.ndarray | None = None
        self.e_b = self.e_c = 0.0
        self.returning = False
        self.events: list[str] = []

    # ------------------------------------------------------------ plumbing

    def pump(self) -> None:
        self.link.poll()

    def _until(self, cond, what: str, timeout_s: float) -> None:
        end = time.monotonic() + timeout_s
        while not cond():
            if time.monotonic() > end:
                raise LinkError(f"uav_{self.index}: timed out waiting for {what}")
            self.pump()
            time.sleep(0.002)

    def _write(self, record: dict) -> None:
        with self.report.open("a") as f:
            f.write(json.dumps(record) + "\n")

    def _own_xy(self) -> np.ndarray:
        return on_waypoints(self.link.position_xy(), self.waypoint, self.cfg)

    def _broadcast_state(self, step: int, ready_step: int = 0, action: int = NO_ACTION) -> None:
        xy = self._own_xy()
        flags = mav.ACR_AGENT_RETURNING if self.returning else mav.ACR_AGENT_OPERATING
        self.link.conn.mav.acr_agent_state_send(
            step=step,
            ready_step=ready_step,
            x_m=float(xy[0]),
            y_m=float(xy[1]),
            battery_wh=float(self.link.battery_wh()),
            e_b_wh=float(self.e_b),
            e_c_wh=float(self.e_c),
            target_system=0,
            target_component=0,
            sender=self.index,
            resolution_index=self.link.telemetry.resolution_index,
            flags=flags,
            action=action,
        )

    # ------------------------------------------------------------ start

    def form_up(self, timeout_s: float = 120.0) -> int:
        """Connect, take off, and agree with the other agents on the first step; returns it.

        The first step is one after the latest agent's ready step. An agent that has heard
        everyone goes on announcing its ready step until that first step comes, so a peer
        that missed its first announcements (datagrams do get lost) still hears it in time.
        """
        tel = self.link.telemetry
        self._until(
            lambda: tel.sysid is not None and tel.xy is not None and tel.fix_type is not None,
            "heartbeat, position and GPS fix report",
            timeout_s,
        )
        if self.link.telemetry.fix_type < 3 or self.link.battery_wh() <= 0:
            raise LinkError(
                f"uav_{self.index}: preflight failed (fix {self.link.telemetry.fix_type}, "
                f"battery {self.link.battery_wh():.1f} Wh usable)"
            )
        alt = self.cfg.survey_altitude_of(self.index)
        self.link.arm_and_take_off(alt, pump=self.pump)
        self._until(lambda: abs(self.link.telemetry.rel_alt_m - alt) < 1.0, "take-off", timeout_s)
        ready = self.link.telemetry.briefing_step + 1
        m = self.p.num_agents
        end = time.monotonic() + timeout_s
        start = None
        while True:
            self._broadcast_state(0, ready_step=ready)
            self.pump()
            peers = {i: s for i, s in self.link.peer_states.items() if s.step == 0}
            if start is None and len(peers) + 1 >= m:
                start = max([ready] + [s.ready_step for s in peers.values()]) + 1
                if self.link.telemetry.briefing_step >= start:
                    raise LinkError(f"uav_{self.index}: formed up too late for step {start}")
                end = time.monotonic() + 30.0 + 4 * self.p.step_s  # as long as run() waits for a step
            if start is not None and self.link.telemetry.briefing_step >= start:
                return start
            if time.monotonic() > end:
                if start is not None:
                    raise LinkError(f"uav_{self.index}: timed out waiting for ground-station step {start}")
                later = {i: s.step for i, s in sorted(self.link.peer_states.items()) if s.step != 0}
                raise LinkError(
                    f"uav_{self.index}: only heard agents {sorted(peers)} while forming up"
                    + (f" (and these already flying, at steps {later})" if later else "")
                )
            time.sleep(0.05)

    # ------------------------------------------------------------ one decision step

    def _fleet_picture(self, t: int) -> World:
        """The world (B = 1) after ``t - 1`` steps, from own telemetry, peers' states and the
        briefings. Only this agent's own energy terms are observed; others' are left at zero."""
        p, m, k = self.p, self.p.num_agents, self.p.num_non_agents
        xy = np.zeros((m, 2))
        res = np.zeros(m, dtype=np.int64)
        alive = np.zeros(m, dtype=bool)
        battery = np.zeros(m)
        for i, s in self.link.peer_states.items():
            if s.step == t and 0 <= i < m:
                xy[i] = (s.x_m, s.y_m)
                res[i] = s.resolution_index
                alive[i] = bool(s.flags & mav.ACR_AGENT_OPERATING)
                battery[i] = s.battery_wh
        i = self.index
        xy[i], res[i], alive[i] = self._own_xy(), self.link.telemetry.resolution_index, not self.returning
        battery[i] = self.link.battery_wh()
        energy = Energy.zeros(1, m)
        energy.flight_wh[0, i], energy.camera_wh[0, i] = self.e_b, self.e_c
        na_xy = np.zeros((k, 2))
        na_alive = np.zeros(k, dtype=bool)
        for j, b in self.link.uav_briefing.items():
            if 0 <= j < k:
                na_xy[j] = (b.x_m, b.y_m)
                na_alive[j] = bool(b.alive)
        world = World(
            t=np.array([t - 1]),
            agent_xy=xy[None],
            res_idx=res[None],
            battery_wh=battery[None],
            agent_alive=alive[None],
            energy=energy,
            non_agent_xy=na_xy[None],
            non_agent_alive=na_alive[None],
            user_xy=self.users.positions(p.num_users)[None],
            holder=np.zeros((1, p.num_users), np.int64),
        )
        world.holder = model.allocate_world(p, world)
        return world

    def _act(self, t: int, obs: np.ndarray, alive: np.ndarray) -> int:
        """This agent's part of the scheme, with the leader link over the mesh."""
        pol, me, lead = self.policy, self.index, self.leader
        if lead is None:
            return pol.act_agent(obs)
        if me != lead:
            leader_link.member_send(pol, self.link, obs, t, me, lead + 1, self.stats)
            return leader_link.member_act(
                pol, self.link, self.reassembler, obs, t, lead, self.leader_deadline_s, self.pump, self.stats
            )
        members = [int(i) for i in np.flatnonzero(alive) if i != lead]
        return leader_link.leader_act(
            pol,
            self.link,
            self.reassembler,
            obs,
            t,
            me,
            members,
            {i: i + 1 for i in members},
            self.leader_deadline_s,
            self.pump,
            self.stats,
        )

    def step(self, t: int) -> None:
        p = self.p
        if not self.returning and self.link.battery_wh() <= 0:
            self.returning = True
            self.events.append(f"step {t}: uav_{self.index} battery at reserve: RTL, masked")
            self.link.command(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, pump=self.pump)
        self._broadcast_state(t)
        m = p.num_agents
        end = time.monotonic() + self.state_deadline_s
        while sum(s.step >= t for s in self.link.peer_states.values()) < m - 1 and time.monotonic() < end:
            self.pump()
            time.sleep(0.001)
        snap = self._fleet_picture(t)
        alive = snap.agent_alive[0]
        if self.leader is not None and not alive[self.leader] and alive.any():
            old, self.leader = self.leader, leader_link.next_leader(alive)
            self.events.append(f"step {t}: leader uav_{old} out, uav_{self.leader} takes over as leader")
        me = self.index
        record = {
            "t": t,
            "uav": me,
            "x_m": float(snap.agent_xy[0, me, 0]),
            "y_m": float(snap.agent_xy[0, me, 1]),
            "res_idx": int(snap.res_idx[0, me]),
            "battery_wh": float(self.link.battery_wh()),
            "alive": bool(alive[self.index]),
            "e_b_wh": self.e_b,
            "e_c_wh": self.e_c,
            "leader": self.leader,
            "peers_heard": [int(i) for i in np.flatnonzero(alive)],
            "non_agent_xy": snap.non_agent_xy[0].tolist(),
            "non_agent_alive": snap.non_agent_alive[0].tolist(),
            "user_xy": snap.user_xy[0].tolist(),
        }
        if not alive[self.index] or t > p.num_steps:
            self._write({**record, "action": None})
            return
        obs = model.observe(p, snap)
        action = self._act(t, obs[0, me], alive)
        self.waypoint, new_res, flown = command_action(
            p, self.cfg, self.link, me, snap.agent_xy[0, me], int(snap.res_idx[0, me]), action, self.pump
        )
        eb, ec = model.step_energy_wh(p, np.array([flown]), np.array([new_res]), np.array([True]))
        self.e_b, self.e_c = float(eb[0]), float(ec[0])
        self._write({**record, "action": int(action)})

    # ------------------------------------------------------------ the whole mission

    def run(self) -> None:
        self.report.parent.mkdir(parents=True, exist_ok=True)
        self.report.write_text("")
        start = self.form_up()
        for t in range(1, self.p.num_steps + 2):  # T steps, then one look at where the last one ended
            k = start + t - 1
            self._until(
                lambda: self.link.telemetry.briefing_step >= k, f"ground-station step {k}", 30.0 + 4 * self.p.step_s
            )
            self.step(t)
        self._write(
            {
                "t": "end",
                "uav": self.index,
                "events": self.events,
                "leader_link": {
                    "sent_chunks": self.stats.sent,
                    "received": self.stats.received,
                    "missing_at_deadline": self.stats.missing_at_deadline,
                    "fallbacks": self.stats.fallbacks,
                },
            }
        )
        if not self.returning:
            self.link.command(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, pump=self.pump)

    def close(self) -> None:
        self.link.close()


def merge_reports(cfg: MissionConfig, report_paths: list[Path], recorder=None):
    """Score a distributed mission from its agents' reports, with the env's own ``score_step``.

    Each agent wrote, per step t, its state as the step opened and the action
    it took; the state at t + 1 is where step t ended. Returns a
    ``MissionResult`` like the central loop's.
    """
    from acr_flight.bridge.mission import MissionResult

    p, m = model.MdpParams.from_config(cfg), cfg.fleet.num_agents
    rows: dict[int, dict[int, dict]] = {}
    result = MissionResult()
    link_totals: dict[str, int] = {}
    for path in report_paths:
        for line in Path(path).read_text().splitlines():
            r = json.loads(line)
            if r["t"] == "end":
                result.events.extend(r["events"])
                for key, n in r["leader_link"].items():
                    link_totals[key] = link_totals.get(key, 0) + n
            else:
                rows.setdefault(r["t"], {})[r["uav"]] = r
    steps = sorted(t for t in rows if t + 1 in rows)
    for t in steps:
        before, after = rows[t], rows[t + 1]
        any_after = next(iter(after.values()))

        def column(rs, key, default):
            return np.array([[rs[i][key] if i in rs else default for i in range(m)]])

        world = World(
            t=np.array([t]),
            agent_xy=np.array([[[after[i]["x_m"], after[i]["y_m"]] if i in after else [0.0, 0.0] for i in range(m)]]),
            res_idx=column(after, "res_idx", 0),
            battery_wh=column(after, "battery_wh", 0.0),
            agent_alive=column(after, "alive", False).astype(bool),
            energy=Energy(column(after, "e_b_wh", 0.0), column(after, "e_c_wh", 0.0)),
            non_agent_xy=np.array([any_after["non_agent_xy"]]).reshape(1, -1, 2),
            non_agent_alive=np.array([any_after["non_agent_alive"]], dtype=bool).reshape(1, -1),
            user_xy=np.array([any_after["user_xy"]]),
            holder=np.zeros((1, p.num_users), np.int64),
        )
        operating = column(before, "alive", False).astype(bool) & np.array(
            [[i in before and before[i]["action"] is not None for i in range(m)]]
        )
        out = model.score_step(p, world, operating)
        world.holder = out.holder
        actions = [before[i]["action"] if i in before and before[i]["action"] is not None else 8 for i in range(m)]
        leader = next((r["leader"] for r in before.values() if r["action"] is not None), None)
        result.record(world, out, actions, leader, recorder)
    if steps:
        last = rows[steps[-1] + 1]
        result.energy_wh = [
            float(p.battery_wh - last[i]["battery_wh"]) if i in last else float(p.battery_wh) for i in range(m)
        ]
    result.leader_link = link_totals
    return result
