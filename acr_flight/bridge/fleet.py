"""Every vehicle of a mission: one pump over all links, who is still heard, and time.

**Time.** Waits run in the vehicles' own time: ``wait`` ends after ``vehicle_s`` of every
awaited vehicle's clock (a lost one is not awaited). In lockstep (``acr sim --lockstep``) nothing
moves unless the bridge asks, so waits advance the world in ticks (ACR_SIM_CONTROL), and
``sleep`` advances it by exactly the time asked, confirmed by ACR_SIM_TIME on each link.

**Liveness.** Clocks are not comparable across vehicles, so silence is measured by how far the
rest of the fleet moved on: a vehicle is lost when the others' clocks have advanced ``LOST_AFTER_S``
since its autopilot last said anything, and it has been silent for ``LOST_GRACE_WALL_S`` of wall
time (a lockstep advance arrives link by link, one burst after another); running free, also after
``LOST_WALL_S`` of wall time with nobody advancing. A lost vehicle heard again is back.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

from acr_flight.bridge.vehicle import Vehicle
from acr_flight.bridge.wire import LinkError, Refusal

log = logging.getLogger(__name__)

LOST_AFTER_S = 5.0
LOST_GRACE_WALL_S = 1.5
LOST_WALL_S = 20.0
#: In lockstep, ask for the time again this often (wall): a request can be lost like any frame.
LOCKSTEP_ASK_S = 0.25
#: Lockstep: the world's time must show on every heard link within this (wall) once one shows it.
LOCKSTEP_STRAGGLER_S = 1.0
#: How long (wall) to listen for a second HEARTBEAT of every vehicle after the first (a loaded host
#: runs SITL below real time); preflight looks again later.
HEAR_ALL_WALL_S = 5.0


class Liveness:
    def __init__(self, vehicles: list[Vehicle]):
        self.vehicles = vehicles
        self.progress_s = 0.0  # how far the heard part of the fleet has moved on, in vehicle time
        self._clock = [v.state.clock.now_s for v in vehicles]
        self._messages = [v.state.messages for v in vehicles]
        self._heard_at = [0.0] * len(vehicles)
        self._heard_wall = [time.monotonic()] * len(vehicles)
        self.lost = [False] * len(vehicles)

    def update(self, free_running: bool) -> list[tuple[Vehicle, bool]]:
        """Take what was heard since the last call; returns (vehicle, now lost?) for each change."""
        now_wall = time.monotonic()
        advance = 0.0
        for k, v in enumerate(self.vehicles):
            t = v.state.clock.now_s
            if v.state.messages != self._messages[k]:
                advance = max(advance, t - self._clock[k])
            self._clock[k] = t
        self.progress_s += max(advance, 0.0)
        changes = []
        for k, v in enumerate(self.vehicles):
            if v.state.messages != self._messages[k]:
                self._messages[k] = v.state.messages
                self._heard_at[k], self._heard_wall[k] = self.progress_s, now_wall
                if self.lost[k]:
                    self.lost[k] = False
                    changes.append((v, False))
            elif not self.lost[k] and v.state.sysid is not None:
                silent_s, silent_wall = self.progress_s - self._heard_at[k], now_wall - self._heard_wall[k]
                if (silent_s > LOST_AFTER_S and silent_wall > LOST_GRACE_WALL_S) or (
                    free_running and silent_wall > LOST_WALL_S
                ):
                    self.lost[k] = True
                    changes.append((v, True))
        return changes

    def is_lost(self, v: Vehicle) -> bool:
        return self.lost[self.vehicles.index(v)]


class Fleet:
    def __init__(self, agents: list[Vehicle], watched: list[Vehicle], lockstep: bool, on_change=None):
        """``on_change(vehicle, lost)``: told when a vehicle is lost or heard again."""
        self.agents, self.watched, self.lockstep = agents, watched, lockstep
        self.vehicles = agents + watched
        self.mesh: list = []  # mesh links pumped with the vehicles (``add_mesh``)
        self.liveness = Liveness(self.vehicles)
        self.on_change = on_change or (lambda v, lost: None)

    def add_mesh(self, link) -> None:
        """A ``mesh.MeshLink`` pumped with the vehicles."""
        self.mesh.append(link)

    # ------------------------------------------------------------ hearing

    def pump(self) -> int:
        n = 0
        for v in self.vehicles:
            n += v.pump()
        for m in self.mesh:
            n += m.pump()
        for v, lost in self.liveness.update(free_running=not self.lockstep):
            log.info("%s %s", v.name, "silent" if lost else "heard again")
            self.on_change(v, lost)
        return n

    def connect(self, timeout_s: float) -> None:
        """Every vehicle's first HEARTBEAT within ``timeout_s`` of wall time, then the others behind
        its URL (``hear_every_autopilot``); ``Refusal`` (nothing armed) naming those unheard, or a
        URL where several systems answer."""
        end = time.monotonic() + timeout_s
        while True:
            self.pump()
            missing = [v for v in self.vehicles if v.state.sysid is None]
            if not missing:
                break
            if time.monotonic() > end:
                raise Refusal(f"no heartbeat within {timeout_s:.0f} s from: " + ", ".join(v.unheard() for v in missing))
            time.sleep(0.01)
        self.hear_every_autopilot()
        for v in self.vehicles:
            v.refuse_shared_link()

    def request_streams(self) -> None:
        """Every vehicle's streams at the bridge's rates, by REQUEST_DATA_STREAM where refused."""
        self.settle([p for v in self.vehicles for p in v.request_streams()])
        for v in self.vehicles:
            refused = v.fall_back_to_data_streams()
            if refused:
                log.info("%s: intervals refused for %s: asked by REQUEST_DATA_STREAM", v.name, ", ".join(refused))

    def hear_every_autopilot(self, wall_s: float = HEAR_ALL_WALL_S) -> None:
        """Pump until each vehicle behind a URL without ``#SYSID`` has sent a second HEARTBEAT, or
        ``wall_s`` passed: autopilots beat at 1 Hz, so by then every other autopilot on its link has
        beaten too (``Vehicle.link_problems``). Running free only: in lockstep nothing beats unasked."""
        end = time.monotonic() + wall_s
        while not self.lockstep and time.monotonic() < end:
            if all(v.state.heartbeats >= 2 for v in self.vehicles if v.pinned_sysid is None):
                return
            self.pump()
            time.sleep(0.005)

    def lost(self, v: Vehicle) -> bool:
        return self.liveness.is_lost(v)

    def heard(self, vehicles: list[Vehicle] | None = None) -> list[Vehicle]:
        return [v for v in (vehicles if vehicles is not None else self.vehicles) if not self.lost(v)]

    # ------------------------------------------------------------ time

    def world_time_s(self) -> float:
        return max(v.inbox.world_time_s for v in self.vehicles)

    def advance_world(self, seconds: float, timeout_s: float = 30.0) -> None:
        """Lockstep: move the simulated world on by ``seconds`` and wait until each heard link
        has reported it (its telemetry of that moment has then arrived before). The request goes
        to one vehicle (the world is one); if no answer comes, again through the next."""
        target = self.world_time_s() + seconds
        start = time.monotonic()
        asked, ask_via = -1.0, 0
        first_reached = None
        while True:
            if time.monotonic() - asked > LOCKSTEP_ASK_S:  # a request, or its answer, can be lost or cut
                asked = time.monotonic()
                via = (self.heard() or self.vehicles)[ask_via % len(self.heard() or self.vehicles)]
                ask_via += 1
                via.link.mav.acr_sim_control_send(
                    advance_to_us=int(round(target * 1e6)), advance_by_us=0, target_system=0
                )
            self.pump()
            heard = self.heard()
            reached = [v.inbox.world_time_s >= target - 1e-6 for v in heard]
            if any(reached) and first_reached is None:
                first_reached = time.monotonic()
            if heard and all(reached):
                return
            if first_reached is not None and time.monotonic() - first_reached > LOCKSTEP_STRAGGLER_S:
                return  # the stragglers' links are lossy or cut: liveness judges them
            if time.monotonic() - start > timeout_s:
                raise LinkError(f"the simulator did not reach {target:.1f} s (at {self.world_time_s():.1f} s)")
            time.sleep(0.0005)

    def sleep(self, seconds: float, vehicles: list[Vehicle] | None = None) -> None:
        """Let ``seconds`` of vehicle time pass (of each heard vehicle of ``vehicles``, default all agents)."""
        if self.lockstep:
            self.advance_world(seconds)
            return
        self.wait(lambda: False, "time", seconds, vehicles, quiet=True)

    def wait(
        self,
        cond: Callable[[], bool],
        what: str,
        vehicle_s: float,
        vehicles: list[Vehicle] | None = None,
        tick_s: float = 1.0,
        quiet: bool = False,
        on_tick: Callable[[], None] | None = None,
    ) -> bool:
        """Pump until ``cond()``; False (or LinkError unless ``quiet``) once ``vehicle_s`` of each
        heard vehicle's own time has passed. ``on_tick`` runs every round (state machines)."""
        watch = vehicles if vehicles is not None else self.agents
        start = {id(v): v.state.clock.now_s if v.state.clock.started else None for v in watch}
        wall_end = time.monotonic() + 2 * vehicle_s + 30.0
        while True:
            if on_tick is not None:
                on_tick()
            if cond():
                return True
            heard = self.heard(watch)
            for v in heard:  # a clock first heard now starts its count now (a vehicle booted long ago)
                if v.state.clock.started and start[id(v)] is None:
                    start[id(v)] = v.state.clock.now_s
            elapsed = [v.state.clock.now_s - s for v in heard if (s := start[id(v)]) is not None]
            timed_out = (elapsed and min(elapsed) >= vehicle_s) or (not self.lockstep and time.monotonic() > wall_end)
            if timed_out or (self.lockstep and not heard):
                if quiet:
                    return False
                if not heard:
                    raise LinkError(f"no vehicle heard while waiting for {what}")
                raise LinkError(f"timed out after {vehicle_s:.0f} s (vehicle time) waiting for {what}")
            if self.lockstep:
                self.advance_world(tick_s)
            else:
                self.pump()
                time.sleep(0.002)

    def settle(self, requests: list) -> list:
        """Pump until every command (``Pending``) or parameter request has its answer, each re-sent
        as needed and bounded in tries; returns those that did not end well."""
        live = [r for r in requests if r is not None]
        while not all(r.done for r in live):
            self.pump()
            time.sleep(0.0002)
        return [r for r in live if not r.accepted]

    def close(self) -> None:
        for v in self.vehicles:
            v.close()
        for m in self.mesh:
            m.close()
