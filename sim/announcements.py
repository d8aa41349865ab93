"""What an autopilot says while it warms up, apart from the rest of it: ArduPilot's texts as the
GPS, home and EKF come up (and GPS_GLOBAL_ORIGIN / HOME_POSITION once home is set), and its pre-arm
text repeated while disarmed and not ready."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from .flavour import mav
from .telemetry import emit

if TYPE_CHECKING:
    from .autopilot import Autopilot

#: ArduPilot repeats its failing pre-arm check this often while disarmed (vehicle s).
PREARM_TEXT_EVERY_S = 30.0


class Announcements:
    def __init__(self, ap: Autopilot):
        self.ap = ap
        self.milestones = ap.estimator.milestones()
        self.done = 0
        self.next_prearm_text_s = PREARM_TEXT_EVERY_S

    def announce(self, now_s: float) -> float:
        """Say what is due by ``now_s``; returns when the next thing is due."""
        ap, est = self.ap, self.ap.estimator
        while self.done < len(self.milestones) and now_s >= self.milestones[self.done][0]:
            what = self.milestones[self.done][1]
            self.done += 1
            if what == "gps_detected":
                ap.say("gps_detected")
            elif what == "home" and est.home_set(now_s):
                ap.say("origin_set")
                emit(ap, ["GPS_GLOBAL_ORIGIN", "HOME_POSITION"])
            elif what == "ready" and est.position_ok(now_s):
                ap.say("using_gps")
        left = self.milestones[self.done :]
        pending = left[0][0] if left else math.inf
        if "prearm" in ap.flavour.texts and not ap.armed and not est.position_ok(now_s):
            if now_s >= self.next_prearm_text_s:
                self.next_prearm_text_s = now_s + PREARM_TEXT_EVERY_S
                ap.say("prearm" if est.home_set(now_s) else "prearm_no_home", mav.MAV_SEVERITY_CRITICAL)
            pending = min(pending, self.next_prearm_text_s)
        return pending
