"""The stacks' own failsafes, on their own parameters, apart from the rest of the autopilot: the
battery's critical level and the geofence (each acts once, as on the real stacks: docs/autopilots.md)
and PX4's offboard-loss failsafe."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from .flavour import Nav, mav

if TYPE_CHECKING:
    from .autopilot import Autopilot

#: PX4's COM_OBL_RC_ACT: the mode it flies when the offboard setpoints stop.
OFFBOARD_FALLBACK = {0: "POSCTL", 1: "ALTCTL", 2: "MANUAL", 3: "RTL", 4: "LAND", 5: "LOITER"}


class FailsafeMonitor:
    def __init__(self, ap: Autopilot):
        self.ap = ap
        self.fired: set[str] = set()  # "battery", "fence"

    def check(self) -> None:
        """The battery's critical level, then the geofence: each, once crossed, sends the vehicle
        into its action's mode (unless it is already coming down) and says so."""
        ap = self.ap
        fs, params = ap.flavour.failsafes, ap.params
        fired = None
        if "battery" not in self.fired:
            level = params[fs.battery_level_param]
            if fs.battery_level_in_mah:
                level /= max(params[ap.flavour.capacity_param], 1.0)
            if level > 0 and ap.fleet.energy_wh[ap.index] <= level * ap.fleet.capacity_wh:
                fired = "battery", fs.battery_actions.get(int(params[fs.battery_action_param]))
        if fired is None and "fence" not in self.fired and self._outside_fence():
            fired = "fence", fs.fence_actions.get(int(params[fs.fence_action_param]))
        if fired is None:
            return
        kind, mode = fired
        self.fired.add(kind)
        ap.events.append(f"{kind} failsafe: {mode or 'warning only'}")
        ap.say(f"{kind}_failsafe", mav.MAV_SEVERITY_CRITICAL)
        if mode is not None and ap.mode.nav not in (Nav.RTL, Nav.LAND):
            ap.set_mode(mode)

    def _outside_fence(self) -> bool:
        ap = self.ap
        fs, params = ap.flavour.failsafes, ap.params
        if fs.fence_enable_param is not None and params[fs.fence_enable_param] <= 0:
            return False
        radius, ceiling = params[fs.fence_radius_param], params[fs.fence_alt_param]
        x, y, z = ap.pos
        return (radius > 0 and math.hypot(x - ap.home[0], y - ap.home[1]) > radius) or (0 < ceiling < z)

    def offboard_lost(self) -> None:
        """PX4's offboard-loss failsafe: the COM_OBL_RC_ACT mode, back to OFFBOARD with the stream."""
        ap = self.ap
        ap.events.append("offboard setpoints lost")
        ap.say("offboard_lost", mav.MAV_SEVERITY_WARNING)
        ap.set_mode(OFFBOARD_FALLBACK.get(int(ap.params["COM_OBL_RC_ACT"]), "POSCTL"))
        ap.offboard_failsafe = True
