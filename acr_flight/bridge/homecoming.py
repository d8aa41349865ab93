"""Bringing every agent home and down, keeping vertical separation, and saying who is unaccounted for.

Each agent flies over its own home at its own survey altitude (agents' altitudes differ by
``fleet.altitude_step_m``), then lands. Agents whose homes lie closer than ``PAD_SEPARATION_M``
share a landing column (the simulator's agents all launch from the map centre): they land one
at a time, lowest first, once the whole group is over home, so nobody descends through another's
level. Agents on separate pads land together (docs/autopilots.md 2.4: pads 10 m apart kept >= 5 m).

An agent the pilot in command has taken over (``authority``) is left to the pilot: nothing is
sent to it, and it is not unaccounted for. An agent the bridge cannot hear is sent RTL again and
again (its own RTL altitude parameter, set before take-off, keeps its height on the way) and is
never assumed landed: unless it is heard disarmed on the ground, it is unaccounted for, and the
mission says so.
"""

from __future__ import annotations

import logging
import math
import time

from acr_flight.bridge.commander import Pending
from acr_flight.bridge.takeoff import AIRBORNE_M
from acr_flight.bridge.waits import LOST_GRACE_S

log = logging.getLogger(__name__)

PAD_SEPARATION_M = 8.0
#: Within this of home horizontally (and of its altitude) an agent is over its landing point.
OVER_HOME_M = 3.0
#: The whole return and landing, in each agent's own time.
HOME_TIMEOUT_S = 900.0
#: Seconds (wall, or the vehicle's own) before a refused or unanswered command (a lost agent's RTL) is sent again.
RETRY_S = 5.0
#: Modes in which a vehicle brings itself down.
SELF_LANDING_MODES = frozenset({"RTL", "LAND", "SMART_RTL", "AUTO_RTL"})


class _Agent:
    def __init__(self, v, alt_m: float):
        self.v, self.alt_m = v, alt_m
        self.phase = "to_home"  # -> over_home -> landing -> down; or self (landing on its own), lost, pilot
        self.pending: Pending | None = None
        self.sent_wall = self.sent_clock_s = -math.inf

    @property
    def home_xy(self):
        return self.v.state.home.xy

    def over_home(self, tolerance_m: float) -> bool:
        xy, st = self.v.position_xy(), self.v.state
        return (
            xy is not None
            and math.dist(xy, self.home_xy) < OVER_HOME_M
            and abs((st.rel_alt_m or 0.0) - self.alt_m) < tolerance_m
        )

    def on_ground(self) -> bool:
        st = self.v.state
        return not st.armed and ((st.rel_alt_m or 0.0) < AIRBORNE_M or st.emergency)

    def due(self, even_if_accepted: bool = False) -> bool:
        """Nothing sent yet, or the last command was refused or went unanswered RETRY_S ago, of
        wall time (a silent vehicle's clock stands still) or of its own (in lockstep the world
        moves on faster than the wall). ``even_if_accepted``: an accepted one too, for a leg home,
        whose ACK answers the mode change while the setpoint after it may have been lost."""
        if self.pending is None:
            return True
        waited = max(time.monotonic() - self.sent_wall, self.v.state.clock.now_s - self.sent_clock_s)
        return self.pending.done and (even_if_accepted or not self.pending.accepted) and waited >= RETRY_S

    def send(self, pending: Pending | None) -> None:
        """The agent's newest command; one still unanswered before it is dropped, since its re-sends
        would undo this one (a leg home arriving after LAND sends the agent back up)."""
        self.v.commander.cancel(self.pending)
        self.pending, self.sent_wall, self.sent_clock_s = pending, time.monotonic(), self.v.state.clock.now_s


def say_down(events, missing: list[str], piloted: list[str], step: int | None, wall_s: float | None = None) -> None:
    """How the homecoming ended, as events: each agent not seen landed (``missing``), or that every
    agent the bridge still commands landed (``piloted``: those the pilot in command has)."""
    for name in missing:
        events.add("unaccounted", "not seen landed: unaccounted for", step, name, wall_s=wall_s)
    if not missing:
        text = f"every agent it still commands landed; the pilot in command has {', '.join(piloted)}"
        events.add("landed", text if piloted else "all agents landed", step, wall_s=wall_s)


class Homecoming:
    def __init__(
        self,
        fleet,
        agents,
        events,
        cfg,
        speed_mps: float,
        tolerance_m: float,
        step: int | None,
        lost_grace_s: float = LOST_GRACE_S,
    ):
        self.fleet, self.events, self.step, self.lost_grace_s = fleet, events, step, lost_grace_s
        self.speed_mps, self.tolerance_m = speed_mps, tolerance_m
        self.agents = [_Agent(v, cfg.survey_altitude_of(i)) for i, v in enumerate(agents)]
        self.groups = _groups(self.agents)
        self._rest_down_s: float | None = None  # when every agent but the lost ones was down

    def run(self) -> list:
        """Bring them down; returns the vehicles unaccounted for (never heard disarmed on the ground)."""
        self.fleet.wait(self._done, "the fleet to land", HOME_TIMEOUT_S, quiet=True, tick_s=2.0, on_tick=self._tick)
        missing = [a.v for a in self.agents if a.phase not in ("down", "pilot")]
        piloted = [a.v.name for a in self.agents if a.phase == "pilot"]
        say_down(self.events, [v.name for v in missing], piloted, self.step)
        return missing

    def _done(self) -> bool:
        if all(a.phase in ("down", "pilot") for a in self.agents):
            return True
        down = [a for a in self.agents if a.phase == "down"]
        if not down or any(a.phase not in ("down", "lost", "pilot") for a in self.agents):
            self._rest_down_s = None
            return False
        now = max(a.v.state.clock.now_s for a in down)
        if self._rest_down_s is None:
            self._rest_down_s = now
        return now - self._rest_down_s >= self.lost_grace_s

    def _tick(self) -> None:
        for a in self.agents:
            self._advance(a)
        for group in self.groups:
            self._land_next(group)

    def _advance(self, a: _Agent) -> None:
        v = a.v
        if a.phase in ("down", "pilot"):
            return
        if v.taken_over:
            a.phase = "pilot"
            return
        if a.on_ground():
            a.phase = "down"
            v.authority.release()
            log.info("%s on the ground", v.name)
            return
        if self.fleet.lost(v):
            if a.phase != "lost":
                a.phase = "lost"
                self.events.add("lost", "not heard while coming home: RTL sent until it answers", self.step, v.name)
            if a.due():
                a.send(v.flight.rtl())
            return
        if a.phase == "lost":  # heard again: flying home on its own RTL, or back where it was
            a.phase = "self" if v.state.mode in SELF_LANDING_MODES else "to_home"
            a.pending = None
        if a.phase in ("to_home", "over_home") and v.state.mode in SELF_LANDING_MODES and a.pending is None:
            a.phase = "self"  # its own failsafe (battery, link) has it
        if a.phase == "to_home":
            if a.over_home(self.tolerance_m):
                a.phase = "over_home"
            elif a.due(even_if_accepted=v.state.mode not in SELF_LANDING_MODES):  # never over its own failsafe
                a.send(v.flight.goto(*a.home_xy, a.alt_m, self.speed_mps, via="home"))
        elif a.phase == "landing" and a.due():
            a.send(v.flight.land())

    def _land_next(self, group: list[_Agent]) -> None:
        """One at a time per landing column, lowest first, once every member is over home or down."""
        busy = any(a.phase in ("landing", "self") for a in group)
        waiting = [a for a in group if a.phase == "over_home"]
        if busy or not waiting or any(a.phase == "to_home" for a in group):
            return
        a = min(waiting, key=lambda a: a.alt_m)
        a.phase = "landing"
        a.send(a.v.flight.land())
        log.info("%s landing from %.0f m", a.v.name, a.alt_m)


def _groups(agents: list[_Agent]) -> list[list[_Agent]]:
    """Agents whose homes lie within PAD_SEPARATION_M of each other (transitively) share a column."""
    groups: list[list[_Agent]] = []
    for a in agents:
        if a.v.state.home is None:
            groups.append([a])
            continue
        near = [
            g for g in groups if any(b.v.state.home and math.dist(a.home_xy, b.home_xy) < PAD_SEPARATION_M for b in g)
        ]
        merged = [a] + [b for g in near for b in g]
        groups = [g for g in groups if g not in near] + [merged]
    return groups
