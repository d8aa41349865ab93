"""Who commands a vehicle: the bridge, until the pilot in command takes it.

The bridge is companion software. Whatever a safety pilot (an RC mode switch), another ground
station or the autopilot's own failsafe does to a vehicle, the bridge never undoes. The first
sign that someone else has the vehicle hands it over for the rest of the mission:

- a mode the bridge did not ask for (``expect`` says which modes each of its commands may leave
  the vehicle in: the flight backend's ``modes_after``, data per autopilot);
- a disarm in the air that no landing of the bridge's explains;
- HEARTBEAT ``system_status`` EMERGENCY or FLIGHT_TERMINATION (the vehicle is failing).

A failsafe of the autopilot's that acts (battery, geofence, link or RC loss) shows as its mode
(RTL, LAND, ...), and so hands the vehicle over. One that only warns (``system_status`` CRITICAL
in the bridge's own mode) does not: nobody else flies the vehicle then, and handing it over would
leave it hovering with nobody in command; the mission reports it (``failsafe.FailsafeWatch``).

From then on ``may_command`` is False: the commander sends that vehicle no flight command at all
(no setpoint, reposition, speed, mode, arm, take-off, RTL or land), and drops any still waiting
for an ACK, on every path: the decision loop, the return home, an error, Ctrl-C. Streams and
parameter reads still go, so it can still be watched. A vehicle the bridge has landed, or one it
never started commanding, cannot be taken over: there is nothing left to hand over.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

from acr_flight.bridge.telemetry import VehicleState
from acr_flight.bridge.wire import mav

log = logging.getLogger(__name__)

#: The commands that fly a vehicle: none of them is sent to a vehicle the pilot has.
FLIGHT_COMMANDS = frozenset(
    {
        mav.MAV_CMD_COMPONENT_ARM_DISARM,
        mav.MAV_CMD_DO_SET_MODE,
        mav.MAV_CMD_NAV_TAKEOFF,
        mav.MAV_CMD_NAV_LAND,
        mav.MAV_CMD_NAV_RETURN_TO_LAUNCH,
        mav.MAV_CMD_DO_REPOSITION,
        mav.MAV_CMD_DO_CHANGE_SPEED,
        mav.MAV_CMD_NAV_LOITER_UNLIM,
        mav.MAV_CMD_MISSION_START,
    }
)
#: Commands after which the vehicle comes down and disarms by itself.
LANDING_COMMANDS = frozenset({mav.MAV_CMD_NAV_LAND, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH})
#: Above this (m over home) a disarm is one in the air, where no landing detector reports one.
AIRBORNE_M = 2.0
_FAILING = {
    mav.MAV_STATE_EMERGENCY: "HEARTBEAT in EMERGENCY",
    mav.MAV_STATE_FLIGHT_TERMINATION: "HEARTBEAT in FLIGHT_TERMINATION",
}


@dataclass(frozen=True)
class Takeover:
    """A vehicle handed over to the pilot in command: why, in which mode, and when (the vehicle's
    own clock, and the bridge's wall clock in Unix seconds, as .tlog timestamps are)."""

    uav: str
    why: str
    mode: str | None
    vehicle_time_s: float
    wall_time_s: float
    failing: bool = False  # EMERGENCY / FLIGHT_TERMINATION: the vehicle itself failing, no pilot's act

    def record(self) -> dict:
        return asdict(self)


class Authority:
    """One vehicle's: ``observe`` each HEARTBEAT, ``expect`` before each flight command sent.

    ``modes_after(command)``: the modes the vehicle may show after one of the bridge's commands
    (its flight backend's table). A command's modes stay allowed until the vehicle shows one of
    the newest command's, so a HEARTBEAT still on its way from before that command is no takeover.
    """

    def __init__(self, name: str, state: VehicleState, modes_after: Callable[[int], frozenset[str]]):
        self.name, self.state, self.modes_after = name, state, modes_after
        self.engaged = False  # the bridge has sent a flight command: from here on a takeover is possible
        self.released = False  # the bridge landed it: nothing left to hand over
        self.allowed: set[str] = set()
        self.newest: frozenset[str] = frozenset()
        self.landing = False  # the newest flight command lands the vehicle (a disarm is expected)
        self.takeover: Takeover | None = None
        self.on_takeover: list[Callable[[Takeover], None]] = []
        self._was_armed = False
        self._was_airborne = False

    @property
    def may_command(self) -> bool:
        return self.takeover is None

    def expect(self, command: int, modes: frozenset[str] | None = None) -> None:
        """The bridge is about to send ``command`` (``modes``: what it leaves the vehicle in, where
        the command names it, as DO_SET_MODE does)."""
        modes = self.modes_after(command) if modes is None else modes
        if not self.engaged:
            self.engaged = True
            self.allowed = {self.state.mode} if self.state.mode else set()
            self._was_armed = self.state.armed
        if modes:
            self.allowed |= modes
            self.newest = modes
        self.landing = command in LANDING_COMMANDS or (self.landing and command == mav.MAV_CMD_COMPONENT_ARM_DISARM)

    def release(self) -> None:
        """The bridge has landed it: what happens to it on the ground is the ground crew's."""
        self.released = True

    def observe(self) -> Takeover | None:
        """Look at the HEARTBEAT just decoded; returns the takeover if this one is it."""
        st = self.state
        if self.landing and self._was_armed and not st.armed:
            self.released = True  # down where the bridge sent it (PX4 then shows LOITER on the ground)
        if not self.engaged or self.released or self.takeover is not None:
            self._track(st)
            return None
        why = None
        if st.system_status in _FAILING:
            why = _FAILING[st.system_status]
        elif st.mode is not None and st.mode not in self.allowed:
            why = f"mode {st.mode}, which the bridge did not ask for"
        elif self._was_armed and not st.armed and self._was_airborne and not self.landing:
            why = "disarmed in the air"
        self._track(st)
        if why is None:
            if st.mode in self.newest:
                self.allowed = set(self.newest)
            return None
        failing = st.system_status in _FAILING
        self.takeover = Takeover(self.name, why, st.mode, round(st.clock.now_s, 2), time.time(), failing)
        log.warning("%s: handed over to the pilot in command: %s", self.name, why)
        for listener in self.on_takeover:
            listener(self.takeover)
        return self.takeover

    def _track(self, st: VehicleState) -> None:
        self._was_armed = st.armed
        self._was_airborne = (st.rel_alt_m or 0.0) > AIRBORNE_M or st.landed_state == mav.MAV_LANDED_STATE_IN_AIR
