"""The bridge's own safety layer: a geofence on every setpoint, vertical separation, preflight
checks beyond readiness, and what the vehicles do on their own (handovers to the pilot in
command, failsafes, warnings) turned into mission events.

The fence sits at the single point where a position leaves the bridge (``Geofence.admit``,
called by every backend's ``goto``), and keeps a log of every setpoint it let through, so tests
check what was really sent, and of every breach it corrected, which the mission reports.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from acr_flight.bridge.authority import Takeover
from acr_flight.bridge.wire import mav
from acr_flight.config import MissionConfig

#: Default altitude ceiling above home: the 120 m AGL limit of EU and US small-drone rules.
MAX_ALT_M = 120.0
#: Higher than this above home is airborne where the vehicle sends no landed state (GPS altitude
#: noise reaches a few metres on the ground).
AIRBORNE_M = 5.0
#: Default floor for any survey setpoint above home.
MIN_ALT_M = 10.0
#: Smallest vertical gap between two agents' survey altitudes (docs/model.md: 5 m per agent index).
MIN_VERTICAL_SEPARATION_M = 3.0
#: A setpoint's altitude may differ this much from the UAV's own survey altitude.
ALT_TOLERANCE_M = 0.5


@dataclass(frozen=True)
class Setpoint:
    uav: int
    x_m: float
    y_m: float
    alt_m: float
    via: str
    wall_s: float
    clamped: bool


@dataclass
class Geofence:
    """The map rectangle (map metres) and an altitude band above home; each agent pinned to its
    own survey altitude, so agents that share a launch point never share a height."""

    width_m: float
    height_m: float
    survey_alt_m: list[float]
    min_alt_m: float = MIN_ALT_M
    max_alt_m: float = MAX_ALT_M
    log: list[Setpoint] = field(default_factory=list)
    breaches: list[tuple[int, str]] = field(default_factory=list)  # (uav, what was corrected), drained by the mission
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    @classmethod
    def from_config(cls, cfg: MissionConfig, **kw) -> Geofence:
        return cls(
            cfg.map.width_m, cfg.map.height_m, [cfg.survey_altitude_of(i) for i in range(cfg.fleet.num_agents)], **kw
        )

    def admit(self, uav: int, x_m: float, y_m: float, alt_m: float, via: str) -> tuple[float, float, float] | None:
        """The setpoint to send: clamped into the map, at the UAV's own survey altitude.
        None (send nothing) for a non-finite position. Every admitted setpoint is logged."""
        if not all(math.isfinite(v) for v in (x_m, y_m, alt_m)):
            self._breach(uav, f"non-finite setpoint ({x_m}, {y_m}, {alt_m}) refused")
            return None
        own = self.survey_alt_m[uav]
        x = min(max(x_m, 0.0), self.width_m)
        y = min(max(y_m, 0.0), self.height_m)
        alt = own if abs(alt_m - own) > ALT_TOLERANCE_M else alt_m
        alt = min(max(alt, self.min_alt_m), self.max_alt_m)
        clamped = (x, y, alt) != (x_m, y_m, alt_m)
        if clamped:
            self._breach(
                uav,
                f"setpoint ({x_m:.1f}, {y_m:.1f}, {alt_m:.1f} m) outside the fence or "
                f"off its survey altitude, sent as ({x:.1f}, {y:.1f}, {alt:.1f} m)",
            )
        with self._lock:
            self.log.append(Setpoint(uav, x, y, alt, via, time.monotonic(), clamped))
        return x, y, alt

    def _breach(self, uav: int, text: str) -> None:
        with self._lock:
            self.breaches.append((uav, text))

    def take_breaches(self) -> list[tuple[int, str]]:
        with self._lock:
            out, self.breaches = self.breaches, []
        return out

    def contains_xy(self, x_m: float, y_m: float, margin_m: float = 0.0) -> bool:
        """Inside the map, or outside it by no more than ``margin_m``."""
        return -margin_m <= x_m <= self.width_m + margin_m and -margin_m <= y_m <= self.height_m + margin_m


def config_problems(cfg: MissionConfig, fence: Geofence) -> list[str]:
    """What makes a config unsafe to fly whatever the vehicles say: survey altitudes outside the
    fence's band or closer than ``MIN_VERTICAL_SEPARATION_M`` to each other."""
    alts = fence.survey_alt_m
    out = [
        f"uav_{i}: survey altitude {a:.1f} m outside the fence's {fence.min_alt_m:.0f}..{fence.max_alt_m:.0f} m"
        for i, a in enumerate(alts)
        if not fence.min_alt_m <= a <= fence.max_alt_m
    ]
    ordered = sorted(alts)
    gaps = [b - a for a, b in zip(ordered, ordered[1:])]
    if gaps and min(gaps) < MIN_VERTICAL_SEPARATION_M:
        out.append(
            f"survey altitudes {ordered} are closer than {MIN_VERTICAL_SEPARATION_M} m apart "
            f"(fleet.altitude_step_m = {cfg.fleet.altitude_step_m})"
        )
    return out


def vehicle_problems(agents) -> list[str]:
    """Agents already armed or off the ground (another pilot or mode has them: never take over),
    or whose launch point lies outside the map (the mission would fence them in from outside)."""
    out = []
    for v in agents:
        st = v.state
        alt = st.rel_alt_m or 0.0
        if st.landed_state in (None, mav.MAV_LANDED_STATE_UNDEFINED):
            airborne = alt > AIRBORNE_M
        else:  # the autopilot's own landing detector (EXTENDED_SYS_STATE) beats a noisy altitude
            airborne = st.landed_state != mav.MAV_LANDED_STATE_ON_GROUND
        if st.armed or airborne:
            out.append(
                f"{v.name}: already {'armed' if st.armed else 'airborne'} (mode {st.mode}, {alt:.1f} m): "
                "land and disarm it first"
            )
    return out


def outside_problems(agents, fence: Geofence, margins_m: dict[str, float] | None = None) -> list[str]:
    """Agents whose launch point lies outside the map by more than their fence margin (by name,
    ``tolerance.Tolerances.fence_margin_m``; 0 where not given): one reported just outside may
    stand inside, within its own GPS error."""
    out = []
    for v in agents:
        xy = v.position_xy()
        margin = (margins_m or {}).get(v.name, 0.0)
        if xy is not None and not fence.contains_xy(float(xy[0]), float(xy[1]), margin):
            out.append(
                f"{v.name}: at ({xy[0]:.0f}, {xy[1]:.0f}) m, outside the {fence.width_m:.0f} x {fence.height_m:.0f} m "
                "mission area: take off from inside it"
            )
    return out


def non_agent_failures(events, world, known: set[int], wall_s: float | None = None) -> None:
    """Each non-agent UAV the mission knew (watched or briefed: ``known``) and that is out at the
    end of step ``world.t`` (B = 1): ``non_agent_failed``, once per vehicle."""
    for k in np.flatnonzero(~world.non_agent_alive[0]):
        if int(k) in known:
            text = "failed (heartbeat lost)"
            events.add("non_agent_failed", text, int(world.t[0]), f"non_agent_{k}", once=True, wall_s=wall_s)


class FailsafeWatch:
    """Turns what the agents report on their own into mission events: each handover to the pilot
    in command (``authority``) the moment it happens, a failsafe that only warns (HEARTBEAT in
    CRITICAL in the bridge's own mode), and STATUSTEXT of warning severity or worse heard once the
    mission has begun (boot chatter is only logged). ``step``: the decision step events are put at."""

    def __init__(self, agents, events):
        self.agents, self.events = agents, events
        self.step: int | None = None
        self.takeovers: list[Takeover] = []
        self.texts_seen = [len(v.state.texts) for v in agents]
        for v in agents:
            v.authority.on_takeover.append(self._taken_over)

    def _taken_over(self, takeover: Takeover) -> None:
        self.takeovers.append(takeover)
        when = f"at {takeover.vehicle_time_s:.1f} s of its time"
        if takeover.failing:
            text = f"vehicle failure ({takeover.why}, {when}): masked, the bridge sends it nothing more"
            self.events.add("vehicle_failure", text, self.step, takeover.uav)
        else:
            text = f"the pilot in command has it ({takeover.why}, {when}): the bridge sends it nothing more"
            self.events.add("taken_over", text, self.step, takeover.uav)

    @property
    def piloted(self) -> list[Takeover]:
        """The handovers to a pilot in command (a failing vehicle is out too, but nobody has it)."""
        return [k for k in self.takeovers if not k.failing]

    def observe(self, step: int) -> None:
        self.step = step
        for i, v in enumerate(self.agents):
            st = v.state
            if st.system_status == mav.MAV_STATE_CRITICAL and not v.taken_over and st.armed:
                self.events.add(
                    "failsafe_warning", f"the autopilot reports a failsafe (CRITICAL) in mode {st.mode}", step,
                    v.name, once=True,
                )  # fmt: skip
            for t in st.texts[self.texts_seen[i] :]:
                if t.severity <= mav.MAV_SEVERITY_WARNING:
                    self.events.add("vehicle_says", t.text, step, v.name)
            self.texts_seen[i] = len(st.texts)
