"""How each autopilot is flown: one ``FlightBackend`` per autopilot, chosen per vehicle from the
``autopilot`` of its HEARTBEAT (``BACKENDS``, keyed by MAV_AUTOPILOT), so one mission flies a mixed fleet.

Both are plain pymavlink on the vehicle's one link (docs/autopilots.md 4: one socket, one URL, signing,
the project's dialect), and every position leaves through the mission's geofence here.

- ``ArduPilotGuided``: take off and fly in GUIDED. NAV_TAKEOFF's altitude is relative to home.
  Moves are SET_POSITION_TARGET_GLOBAL_INT (relative altitude), each followed by DO_CHANGE_SPEED:
  ArduPilot resets the speed to WPNAV_SPEED when the first setpoint after take-off starts its WP
  sub-mode, and ignores DO_REPOSITION's speed (docs/autopilots.md 2.3). The ACKed DO_CHANGE_SPEED is also
  the setpoint's receipt: the vehicle handles both in order, and a copy re-sent for a lost ACK
  carries the setpoint again.
- ``Px4Reposition``: take off and fly in LOITER (PX4's Hold). NAV_TAKEOFF's and DO_REPOSITION's
  altitudes are AMSL whatever the frame (docs/autopilots.md 0.2), so they are home AMSL + relative.
  DO_REPOSITION (COMMAND_INT, its speed honoured) is ACKed per move and needs no setpoint stream,
  so no offboard-loss failsafe can fire under load. OFFBOARD is not used: streamed from a loaded
  2-core host it lost its stream on 3 of 4 vehicles and flew legs at 2.9-9.7 m/s (docs/autopilots.md 3.6).

The parameters each needs before take-off (``settings``): the return altitude per vehicle
(RTL_ALT in cm on ArduPilot, RTL_RETURN_ALT in m on PX4), so that a vehicle sent home on its
own keeps its own height, and the cruise speed where the vehicle takes it as a parameter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from acr_flight import geo
from acr_flight.bridge.commander import Pending
from acr_flight.bridge.failsafe import Geofence
from acr_flight.bridge.wire import mav

_POSITION_ONLY = 0b110111111000


@dataclass(frozen=True)
class Orders:
    """What an agent's vehicle is flown under: its agent index (its survey altitude, its name in
    events) and the geofence every setpoint passes first. A watched vehicle has none."""

    uav: int
    fence: Geofence


class FlightBackend:
    """``flight_mode``: the mode the survey is flown in; ``arm_mode``: the mode to arm in;
    ``modes_after``: the modes each of the bridge's commands may leave the vehicle in, as the
    autopilot names them (any other mode means the pilot in command has it, ``authority``)."""

    autopilot: int
    flight_mode: str
    arm_mode: str
    modes_after: dict[int, frozenset[str]]

    def __init__(self, vehicle, orders: Orders):
        self.v, self.fence, self.uav = vehicle, orders.fence, orders.uav

    # ------------------------------------------------------------ what differs per autopilot

    def settings(self, alt_m: float, speed_mps: float) -> list[tuple[str, float, bool]]:
        """(parameter, value, required) to set before take-off."""
        raise NotImplementedError

    def take_off(self, alt_m: float) -> Pending:
        raise NotImplementedError

    def _move(self, lat: float, lon: float, alt_m: float, speed_mps: float) -> Pending:
        raise NotImplementedError

    # ------------------------------------------------------------ common

    def goto(self, x_m: float, y_m: float, alt_m: float, speed_mps: float, via: str = "goto") -> Pending | None:
        """Fly to a map point at ``alt_m`` above home, through the geofence (None: refused there)."""
        fenced = self.fence.admit(self.uav, x_m, y_m, alt_m, f"{self.name}: {via}")
        if fenced is None:
            return None
        x, y, alt = fenced
        lat, lon = geo.map_to_geodetic(self.v.cfg.map.origin, x, y)
        return self._move(float(lat), float(lon), alt, speed_mps)

    def hold(self, speed_mps: float) -> Pending | None:
        """Stop where it is, at its own survey altitude (None: no position to hold at)."""
        xy = self.v.position_xy()
        if xy is None:
            return None
        return self.goto(float(xy[0]), float(xy[1]), self.fence.survey_alt_m[self.uav], speed_mps, via="hold")

    def arm(self) -> Pending:
        return self.v.commander.command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, what="arm")

    def rtl(self) -> Pending:
        return self.v.commander.command_long(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, what="RTL")

    def land(self) -> Pending:
        nan = float("nan")
        return self.v.commander.command_long(mav.MAV_CMD_NAV_LAND, 0, 0, 0, nan, *self._here(), nan, what="land")

    def _here(self) -> tuple[float, float]:
        """NAV_LAND's latitude and longitude for 'where it is'."""
        return 0.0, 0.0

    @property
    def name(self) -> str:
        return type(self).__name__


class ArduPilotGuided(FlightBackend):
    autopilot = mav.MAV_AUTOPILOT_ARDUPILOTMEGA
    flight_mode = "GUIDED"
    arm_mode = "GUIDED"
    modes_after = {
        mav.MAV_CMD_NAV_TAKEOFF: frozenset({"GUIDED"}),
        mav.MAV_CMD_DO_CHANGE_SPEED: frozenset({"GUIDED"}),  # with its setpoint
        mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: frozenset({"RTL", "LAND"}),
        mav.MAV_CMD_NAV_LAND: frozenset({"LAND"}),
    }

    def settings(self, alt_m: float, speed_mps: float) -> list[tuple[str, float, bool]]:
        return [("RTL_ALT", round(alt_m * 100), True), ("WPNAV_SPEED", round(speed_mps * 100), False)]

    def take_off(self, alt_m: float) -> Pending:
        nan = float("nan")
        return self.v.commander.command_long(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, alt_m, what="take-off")

    def _move(self, lat: float, lon: float, alt_m: float, speed_mps: float) -> Pending:
        commander = self.v.commander
        target = commander.target
        lat_e7, lon_e7 = int(round(lat * 1e7)), int(round(lon * 1e7))

        def setpoint() -> None:
            self.v.link.mav.set_position_target_global_int_send(
                0, target, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, _POSITION_ONLY, lat_e7, lon_e7, alt_m,
                0, 0, 0, 0, 0, 0, 0, 0,
            )  # fmt: skip

        return commander.command_long(
            mav.MAV_CMD_DO_CHANGE_SPEED, 1, speed_mps, -1, what="setpoint + speed", prelude=setpoint
        )


class Px4Reposition(FlightBackend):
    autopilot = mav.MAV_AUTOPILOT_PX4
    flight_mode = "LOITER"
    arm_mode = "LOITER"
    modes_after = {
        mav.MAV_CMD_NAV_TAKEOFF: frozenset({"TAKEOFF", "LOITER"}),  # Hold once at altitude
        mav.MAV_CMD_DO_REPOSITION: frozenset({"LOITER"}),
        mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: frozenset({"RTL", "LAND"}),
        mav.MAV_CMD_NAV_LAND: frozenset({"LAND"}),
    }

    def settings(self, alt_m: float, speed_mps: float) -> list[tuple[str, float, bool]]:
        return [("RTL_RETURN_ALT", alt_m, True), ("RTL_CONE_ANG", 0, False)]

    def _home_amsl_m(self) -> float:
        home = self.v.state.home
        if home is None:
            raise RuntimeError(f"{self.v.name}: no home position, so no AMSL altitude for PX4")
        return home.amsl_m

    def take_off(self, alt_m: float) -> Pending:
        nan = float("nan")
        amsl = self._home_amsl_m() + alt_m
        return self.v.commander.command_long(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, amsl, what="take-off")

    def _move(self, lat: float, lon: float, alt_m: float, speed_mps: float) -> Pending:
        return self.v.commander.command_int(
            mav.MAV_CMD_DO_REPOSITION,
            mav.MAV_FRAME_GLOBAL_INT,
            (speed_mps, float(mav.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE), 0.0, math.nan),
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            self._home_amsl_m() + alt_m,
            what="reposition",
        )

    def _here(self) -> tuple[float, float]:
        return math.nan, math.nan


#: The backend of each autopilot the bridge flies, by the HEARTBEAT's MAV_AUTOPILOT value.
BACKENDS: dict[int, type[FlightBackend]] = {b.autopilot: b for b in (ArduPilotGuided, Px4Reposition)}
#: ``--autopilot``'s names, by MAV_AUTOPILOT value.
AUTOPILOT_NAMES = {mav.MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot", mav.MAV_AUTOPILOT_PX4: "px4"}
AUTOPILOT_BY_NAME = {name: value for value, name in AUTOPILOT_NAMES.items()}


def describe_autopilot(value: int | None) -> str:
    """A HEARTBEAT's autopilot as an operator reads it: ``MAV_AUTOPILOT_PX4 (px4)``."""
    if value is None:
        return "no autopilot"
    entry = mav.enums["MAV_AUTOPILOT"].get(value)
    name = entry.name if entry is not None else f"MAV_AUTOPILOT {value}"
    return f"{name} ({AUTOPILOT_NAMES[value]})" if value in AUTOPILOT_NAMES else name
