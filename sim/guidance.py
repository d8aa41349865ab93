"""A vehicle's guidance, apart from its modes: the target and speed limits it hands the physics
(``physics.Fleet``), the speed of each new leg as each stack picks it, and the last position
target a ground station sent (SET_POSITION_TARGET_*)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from .flavour import Nav, mav

if TYPE_CHECKING:
    from .autopilot import Autopilot


@dataclass
class Setpoint:
    """The last SET_POSITION_TARGET_* (map frame), and when it came (world seconds)."""

    pos: tuple[float, float, float] | None
    vel: tuple[float, float, float] | None
    t_s: float


class Guidance:
    def __init__(self, ap: Autopilot):
        self.ap = ap
        self.setpoint: Setpoint | None = None
        self.commanded_speed_mps: float | None = None  # PX4: DO_CHANGE_SPEED's, kept until changed
        self.wp_speed_mps: float | None = None  # ArduPilot: the GUIDED WP sub-mode's speed; None outside it

    def go(self, x: float, y: float, alt: float, speed_mps: float) -> None:
        ap = self.ap
        f, i = ap.fleet, ap.index
        f.target[i] = (x, y, alt)
        f.vel_mode[i] = False
        f.speed_max[i] = speed_mps
        f.climb_max[i] = ap.param_si("climb_mps")
        f.descent_max[i] = ap.param_si("descent_mps")

    def hold_here(self) -> None:
        x, y, z = self.ap.pos
        self.go(x, y, z, self.ap.param_si("cruise_mps"))

    def leg_speed(self, requested_mps: float | None = None) -> float:
        """The speed of a new leg. ArduPilot: its WP sub-mode's speed, which starts at WPNAV_SPEED
        on the first setpoint after a take-off or mode change and then follows DO_CHANGE_SPEED.
        PX4: the leg's own speed (DO_REPOSITION param1), else DO_CHANGE_SPEED's, else MPC_XY_CRUISE,
        at most MPC_XY_VEL_MAX."""
        ap = self.ap
        if ap.flavour.speed_resets_on_first_setpoint:
            if self.wp_speed_mps is None:
                self.wp_speed_mps = ap.param_si("cruise_mps")
            return self.wp_speed_mps
        if requested_mps is not None and requested_mps > 0:
            return min(requested_mps, ap.param_si("setpoint_mps"))
        return min(self.commanded_speed_mps or ap.param_si("cruise_mps"), ap.param_si("setpoint_mps"))

    def set_speed(self, speed_mps: float) -> int:
        """DO_CHANGE_SPEED's param 2: a speed in m/s, -1 no change, -2 back to the default."""
        ap = self.ap
        if speed_mps == -1:
            return mav.MAV_RESULT_ACCEPTED
        if speed_mps == -2:
            self.commanded_speed_mps = None
            speed_mps = ap.param_si("cruise_mps")
        elif speed_mps <= 0:
            return mav.MAV_RESULT_DENIED
        else:
            self.commanded_speed_mps = float(speed_mps)
        if ap.flavour.speed_resets_on_first_setpoint:
            if self.wp_speed_mps is None and ap.mode.nav is not Nav.MISSION:
                return mav.MAV_RESULT_ACCEPTED  # not in the WP sub-mode: the first setpoint resets it
            self.wp_speed_mps = float(speed_mps)
        ap.fleet.speed_max[ap.index] = speed_mps
        return mav.MAV_RESULT_ACCEPTED

    def setpoint_fresh(self, max_age_s: float) -> bool:
        return self.setpoint is not None and self.ap.now_s - self.setpoint.t_s <= max_age_s

    def apply_setpoint(self) -> None:
        """A position target flies at the WP speed (ArduPilot) or, on PX4, at the velocity given
        with it (a carrot's feed-forward), else at up to MPC_XY_VEL_MAX; a velocity alone is flown."""
        ap, sp = self.ap, self.setpoint
        if sp is None:
            return
        ap.phase = ""
        if sp.pos is not None:
            if ap.flavour.speed_resets_on_first_setpoint:
                speed = self.leg_speed()
            elif sp.vel is not None and math.hypot(sp.vel[0], sp.vel[1]) > 0.1:
                speed = math.hypot(sp.vel[0], sp.vel[1])
            else:
                speed = ap.param_si("setpoint_mps")
            self.go(*sp.pos, speed)
        elif sp.vel is not None:
            ap.fleet.vel_sp[ap.index] = sp.vel
            ap.fleet.vel_mode[ap.index] = True
