"""One agent's way from the ground to its survey altitude, stepped by the fleet's loop so every
agent takes off at once, each on its own clock.

Mode, then arm, retried every ``ARM_RETRY_S`` of the vehicle's time for at most
``ARM_TIMEOUT_S`` (both stacks refuse until their estimators are ready); take-off is sent the
moment the arm is accepted, because an armed vehicle left on the ground disarms itself after
about 10 s of its time (docs/autopilots.md 1.4, 3.5), and a vehicle that disarms before it climbs is armed
again, a bounded number of times. A refusal quotes the vehicle's STATUSTEXT.

Each vehicle climbs over its own launch pad; with ``start_xy`` it then flies, at its own survey
altitude, to the MDP's start point (every agent starts at the map centre, ``VectorEnv.reset``), so
the first decision step begins where the model's does.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import numpy as np

from acr_flight.bridge.commander import Pending, result_name

log = logging.getLogger(__name__)

ARM_RETRY_S = 1.0
ARM_TIMEOUT_S = 120.0
CLIMB_TIMEOUT_S = 240.0
#: Re-arms after a vehicle disarmed on the pad waiting for its take-off command: with 10 % of packets
#: lost both ways, ArduPilot disarmed four times in a row once while the command was retried.
MAX_REARMS = 6
#: Higher than this above home is off the ground (GPS altitude noise reaches a few metres).
AIRBORNE_M = 2.0


def say_airborne(events, wall_s: float | None = None) -> None:
    """Every agent climbed and reached the start point: the mission's ``airborne`` event."""
    events.add("airborne", "all agents at survey altitude, over the start point", wall_s=wall_s)


class TakeOff:
    def __init__(
        self,
        vehicle,
        alt_m: float,
        tolerance_m: float,
        start_xy: Sequence[float] | np.ndarray | None = None,
        speed_mps: float = 0.0,
        arrive_m: float = AIRBORNE_M,
    ):
        """``start_xy``: the map point to fly to at ``alt_m`` once there, at ``speed_mps``, arriving
        within ``arrive_m``."""
        self.v, self.alt_m, self.tolerance_m = vehicle, alt_m, tolerance_m
        self.start_xy = None if start_xy is None else (float(start_xy[0]), float(start_xy[1]))
        self.speed_mps, self.arrive_m = speed_mps, arrive_m
        self.backend = vehicle.flight
        self.phase = "mode"
        self.error: str | None = None
        self.pending: Pending | None = None
        self.refusals = 0
        self.rearms = 0
        self.start_s = self.v.state.clock.now_s
        self.phase_s = self.start_s
        self.texts_from_s = self.start_s
        self.next_try_s = self.start_s

    @property
    def done(self) -> bool:
        """Up and over the start, failed, or ``taken_over`` (the pilot in command has it)."""
        return self.phase in ("done", "failed", "taken_over")

    def _enter(self, phase: str) -> None:
        self.phase, self.phase_s, self.pending = phase, self.v.state.clock.now_s, None

    def _fail(self, why: str) -> None:
        texts = self.v.state.last_texts(3, since_s=self.texts_from_s)
        self.error = f"{self.v.name}: {why}" + (f"; it says: {' | '.join(texts)}" if texts else "")
        self.phase = "failed"

    def step(self) -> None:
        if self.done:
            return
        if self.v.taken_over:
            self.phase = "taken_over"
            return
        st, now = self.v.state, self.v.state.clock.now_s
        if self.phase == "mode":
            if st.mode == self.backend.arm_mode:
                self.v.commander.cancel(self.pending)
                self._enter("arm")
            elif self._may_try(now):
                if self.pending is not None and now - self.phase_s > ARM_TIMEOUT_S:
                    self._fail(f"mode {self.backend.arm_mode} refused ({self.pending.outcome()})")
                    return
                self.pending = self.v.commander.set_mode(self.backend.arm_mode)
        if self.phase == "arm":
            if st.armed or (self.pending is not None and self.pending.accepted):
                self.v.commander.cancel(self.pending)
                self._enter("climb")
                self.pending = self.backend.take_off(self.alt_m)
                return
            if self._may_try(now):
                if self.pending is not None:
                    self.refusals += 1
                    if now - self.phase_s > ARM_TIMEOUT_S:
                        self._fail(
                            f"arming refused {self.refusals} times in {now - self.phase_s:.0f} s of its time "
                            f"(last: {result_name(self.pending.result)})"
                        )
                        return
                self.pending = self.backend.arm()
        if self.phase == "climb":
            self._climb(st, now)
        if self.phase == "to_start":
            self._to_start(now)

    def _may_try(self, now: float) -> bool:
        """No command on its way, and (after a refusal) ARM_RETRY_S of the vehicle's time since the last."""
        if self.pending is None:
            self.next_try_s = now + ARM_RETRY_S
            return True
        if self.pending.done and now >= self.next_try_s:
            self.next_try_s = now + ARM_RETRY_S
            return True
        return False

    def _climb(self, st, now: float) -> None:
        alt = st.rel_alt_m or 0.0
        if alt > AIRBORNE_M:
            self.v.commander.cancel(self.pending)  # climbing is the answer
        if abs(alt - self.alt_m) < self.tolerance_m and st.mode == self.backend.flight_mode:
            log.info("%s at %.1f m after %.1f s of its time", self.v.name, alt, now - self.start_s)
            self._enter("done" if self.start_xy is None else "to_start")
            return
        p = self.pending
        refused = p is not None and p.done and not p.accepted and not p.cancelled
        if (not st.armed and alt < AIRBORNE_M and now - self.phase_s > 2.0) or (refused and alt < AIRBORNE_M):
            self.rearms += 1
            if self.rearms > MAX_REARMS:
                self._fail(f"disarmed on the ground {self.rearms} times before climbing")
                return
            log.warning("%s: not climbing (%s): arming again", self.v.name, p.outcome() if p else "disarmed")
            self._enter("mode")
            return
        if now - self.phase_s > CLIMB_TIMEOUT_S:
            self._fail(f"at {alt:.1f} m, not {self.alt_m:.0f} m, {CLIMB_TIMEOUT_S:.0f} s of its time after take-off")

    def _to_start(self, now: float) -> None:
        assert self.start_xy is not None  # the phase is entered only with a start point
        xy = self.v.position_xy()
        if xy is not None and math.dist(xy, self.start_xy) < self.arrive_m:
            self.v.commander.cancel(self.pending)
            self._enter("done")
            return
        if now - self.phase_s > CLIMB_TIMEOUT_S:
            self._fail(f"not at the start point {self.start_xy} {CLIMB_TIMEOUT_S:.0f} s of its time after climbing")
            return
        p = self.pending
        # sent again every ARM_RETRY_S while not there, accepted or not: an ACK can outlive a lost
        # setpoint (ArduPilot's receipt is the DO_CHANGE_SPEED after it), and a repeat is harmless
        if p is None or (p.done and now >= self.next_try_s):
            self.next_try_s = now + ARM_RETRY_S
            self.pending = self.backend.goto(*self.start_xy, self.alt_m, self.speed_mps, via="start point")
            if self.pending is None:
                self._fail(f"the start point {self.start_xy} is outside the geofence")
