"""The GPS receiver and the position estimator of one vehicle, warming up in vehicle time.

The real stacks need time before they can fly in a position mode (docs/autopilots.md):
ArduCopter's GPS has a 3D fix at ~10 s, its EKF sets its origin (home) at ~20 s and uses GPS at
~40 s; PX4 has a fix at ~2 s, home at ~3 s and passes its pre-arm checks at ~5 s. Before the fix
the receiver reports fix_type 0-1 (ArduPilot's SITL even a wrong position), and a fix lost later
never comes back (a ``gps_fix_losses`` fault). Times count from the world's start.
"""

from __future__ import annotations

from .flavour import Warmup, apm

#: EKF_STATUS_REPORT flags: what ArduPilot's EKF3 reports while it can fly GUIDED, and while it
#: holds a constant position (attitude and vertical only), as measured.
EKF_USABLE = (
    apm.EKF_ATTITUDE
    | apm.EKF_VELOCITY_HORIZ
    | apm.EKF_VELOCITY_VERT
    | apm.EKF_POS_HORIZ_REL
    | apm.EKF_POS_HORIZ_ABS
    | apm.EKF_POS_VERT_ABS
    | apm.EKF_PRED_POS_HORIZ_REL
    | apm.EKF_PRED_POS_HORIZ_ABS
)
EKF_CONST_POS = (
    apm.EKF_ATTITUDE | apm.EKF_VELOCITY_HORIZ | apm.EKF_VELOCITY_VERT | apm.EKF_POS_VERT_ABS | apm.EKF_CONST_POS_MODE
)


class Estimator:
    def __init__(self, warmup: Warmup):
        self.warmup = warmup
        self.fix_lost_s: float | None = None

    def lose_fix(self, now_s: float) -> None:
        if self.fix_lost_s is None:
            self.fix_lost_s = now_s

    def gps_detected(self, t: float) -> bool:
        """The receiver answers (fix_type 1, a few satellites) a while before its fix."""
        return t >= self.warmup.gps_fix_s / 4

    def has_fix(self, t: float) -> bool:
        return t >= self.warmup.gps_fix_s and (self.fix_lost_s is None or t < self.fix_lost_s)

    def home_set(self, t: float) -> bool:
        """Home (ArduPilot's EKF origin) is set once, at ``home_s``, if the GPS had a fix then."""
        home_s = self.warmup.home_s
        return t >= home_s and self.has_fix(home_s)

    def position_ok(self, t: float) -> bool:
        """Good enough to arm and fly in a position mode: warmed up and the fix still there."""
        return t >= self.warmup.ready_s and self.home_set(t) and self.has_fix(t)

    def ekf_flags(self, t: float) -> int:
        if t < self.warmup.gps_fix_s / 2:
            return apm.EKF_UNINITIALIZED
        return EKF_USABLE if self.position_ok(t) else EKF_CONST_POS

    def milestones(self) -> list[tuple[float, str]]:
        """(time, what) at which something an autopilot announces changes, in time order."""
        w = self.warmup
        return sorted(
            [(w.gps_fix_s / 4, "gps_detected"), (w.gps_fix_s, "fix"), (w.home_s, "home"), (w.ready_s, "ready")],
            key=lambda m: m[0],
        )
