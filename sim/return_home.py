"""RTL and LAND as the two stacks fly them, apart from the rest of the autopilot.

RTL climbs to the return altitude (or stays higher; PX4's return cone lowers it near home), flies
home, then ArduPilot loiters RTL_LOIT_TIME and lands or holds at RTL_ALT_FINAL, and PX4 lands at
once or first descends to RTL_DESCEND_ALT and waits RTL_LAND_DELAY. A descent aims below the
ground, slows to the landing speed near it, and the vehicle disarms at touchdown (ArduPilot) or
COM_DISARM_LAND later (PX4).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .autopilot import Autopilot

#: Below this height a landing slows from the descent speed to the landing speed (ArduPilot's
#: LAND_ALT_LOW and PX4's MPC_LAND_ALT1 both default to 10 m).
SLOW_LANDING_BELOW_M = 10.0


class ReturnHome:
    """One vehicle's RTL and landing; its phases live in the autopilot's ``phase``."""

    def __init__(self, ap: Autopilot):
        self.ap = ap
        self.rtl_alt_m = 0.0

    def start_rtl(self) -> None:
        ap = self.ap
        x, y, z = ap.pos
        alt = max(ap.param_si("rtl_alt_m"), 0.0)
        cone = ap.param_si("rtl_cone_deg")
        if 0 < cone < 90:
            d = math.hypot(ap.home[0] - x, ap.home[1] - y)
            alt = min(alt, max(ap.param_si("rtl_descend_alt_m"), d / math.tan(math.radians(cone))))
        self.rtl_alt_m = max(float(z), alt)
        ap.phase = "climb"
        ap.say("rtl")

    def step_rtl(self, x: float, y: float, z: float) -> None:
        ap = self.ap
        hx, hy = ap.home
        cruise = ap.param_si("cruise_mps")
        if ap.phase == "climb":
            ap.guidance.go(x, y, self.rtl_alt_m, cruise)
            if z >= self.rtl_alt_m - 0.5 or math.hypot(hx - x, hy - y) < 1.0:
                ap.phase = "return"
                ap.guidance.go(hx, hy, self.rtl_alt_m, cruise)
        elif ap.phase == "return" and math.hypot(hx - x, hy - y) < 1.0:
            self._at_home()
        elif ap.phase == "loiter_home" and ap.now_s >= ap.phase_until_s:
            final = ap.param_si("rtl_final_alt_m")
            if final > 0:  # ArduPilot's RTL_ALT_FINAL: stay up there
                ap.phase = "descend_to"
                ap.guidance.go(hx, hy, final, cruise)
            else:
                self.start_descent(hx, hy)
        elif ap.phase == "descend_to" and z <= ap.fleet.target[ap.index, 2] + 0.3:
            delay = ap.param_si("rtl_land_delay_s", -1.0)
            ap.phase = "hover" if delay < 0 else "loiter_home"
            ap.phase_until_s = ap.now_s + max(delay, 0.0)

    def _at_home(self) -> None:
        ap = self.ap
        hx, hy = ap.home
        if "rtl_loiter_s" in ap.flavour.param_names:
            ap.phase = "loiter_home"
            ap.phase_until_s = ap.now_s + ap.param_si("rtl_loiter_s")
        elif ap.param_si("rtl_land_delay_s") == 0:
            self.start_descent(hx, hy)
        else:
            ap.phase = "descend_to"
            ap.guidance.go(hx, hy, min(ap.param_si("rtl_descend_alt_m"), float(ap.pos[2])), ap.param_si("cruise_mps"))

    def start_descent(self, x: float, y: float) -> None:
        self.ap.phase = "descend"
        self.ap.guidance.go(x, y, -1.0, self.ap.param_si("cruise_mps"))  # aim below ground: touchdown at landing speed

    def step_landing(self, now_s: float, z: float) -> None:
        """A descent's speed near the ground, its touchdown, and the disarm after it."""
        ap = self.ap
        if ap.phase == "descend":
            slow = z < SLOW_LANDING_BELOW_M
            ap.fleet.descent_max[ap.index] = ap.param_si("land_mps" if slow else "descent_mps")
            if not ap.airborne:
                self._touchdown()
        elif ap.phase == "landed" and now_s >= ap.phase_until_s:
            self._landing_disarm()

    def _touchdown(self) -> None:
        ap = self.ap
        ap.was_airborne = False
        ap.say("landed")
        ap.events.append("landed")
        ap.phase = "landed"
        ap.phase_until_s = ap.now_s + ap.param_si("landing_disarm_s")
        if ap.now_s >= ap.phase_until_s:
            self._landing_disarm()

    def _landing_disarm(self) -> None:
        ap = self.ap
        ap.disarm(why="landing_disarmed")
        if ap.flavour.mode_after_landing is not None:
            ap.enter(ap.flavour.mode_after_landing)
