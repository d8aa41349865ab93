"""What differs between a PX4 and an ArduCopter vehicle: mode numbers, heartbeat identity, params.

The simulated autopilot has one set of behaviours (``Nav``); each flavour names them with its
own modes so that MAVSDK, MAVProxy and pymavlink show the mode names they know.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from acr_flight.dialect import mavlink_module

mav = mavlink_module()


class Nav(enum.Enum):
    """What the simulated autopilot does in a mode."""

    HOLD = "hold"  # keep the current position target (loiter, position and manual modes)
    TAKEOFF = "takeoff"  # PX4 AUTO.TAKEOFF: climb, then switch to hold
    GUIDED = "guided"  # ArduPilot GUIDED: follow setpoints and repositions
    OFFBOARD = "offboard"  # PX4 OFFBOARD: follow a setpoint stream, with its loss failsafe
    MISSION = "mission"  # run the uploaded mission
    RTL = "rtl"  # climb, return home, land, disarm
    LAND = "land"  # descend where it is, disarm


@dataclass(frozen=True)
class Mode:
    name: str
    custom_mode: int
    nav: Nav


def _px4(main: int, sub: int = 0) -> int:
    """PX4 packs its main mode in bits 16-23 and its sub mode in bits 24-31 of custom_mode."""
    return (main << 16) | (sub << 24)


@dataclass(frozen=True)
class Flavour:
    name: str
    autopilot: int  # MAV_AUTOPILOT
    modes: tuple[Mode, ...]
    boot_mode: str  # mode on the ground at start-up
    hold_mode: str  # where a vehicle goes after takeoff, a reposition or a finished mission
    takeoff_mode: str | None  # PX4 changes mode for takeoff; ArduPilot takes off in GUIDED
    setpoint_mode: str  # the mode that accepts SET_POSITION_TARGET_*
    #: behaviour -> (parameter name, SI units per parameter unit)
    param_names: dict[str, tuple[str, float]]
    #: armable modes; ArduCopter refuses to arm in AUTO, RTL and LAND
    arm_modes: frozenset[str]
    mission_skips_home: bool  # ArduPilot's mission item 0 is home

    def by_name(self, name: str) -> Mode | None:
        return next((m for m in self.modes if m.name == name.upper()), None)

    def by_custom(self, custom_mode: int) -> Mode | None:
        return next((m for m in self.modes if m.custom_mode == custom_mode), None)


_PX4_MODES = (
    Mode("MANUAL", _px4(1), Nav.HOLD),
    Mode("ALTCTL", _px4(2), Nav.HOLD),
    Mode("POSCTL", _px4(3), Nav.HOLD),
    Mode("READY", _px4(4, 1), Nav.HOLD),
    Mode("TAKEOFF", _px4(4, 2), Nav.TAKEOFF),
    Mode("LOITER", _px4(4, 3), Nav.HOLD),
    Mode("MISSION", _px4(4, 4), Nav.MISSION),
    Mode("RTL", _px4(4, 5), Nav.RTL),
    Mode("LAND", _px4(4, 6), Nav.LAND),
    Mode("OFFBOARD", _px4(6), Nav.OFFBOARD),
    Mode("STABILIZED", _px4(7), Nav.HOLD),
)

PX4 = Flavour(
    name="px4",
    autopilot=mav.MAV_AUTOPILOT_PX4,
    modes=_PX4_MODES,
    boot_mode="LOITER",
    hold_mode="LOITER",
    takeoff_mode="TAKEOFF",
    setpoint_mode="OFFBOARD",
    param_names={
        "takeoff_alt_m": ("MIS_TAKEOFF_ALT", 1.0),
        "cruise_mps": ("MPC_XY_CRUISE", 1.0),
        "climb_mps": ("MPC_Z_VEL_MAX_UP", 1.0),
        "land_mps": ("MPC_LAND_SPEED", 1.0),
        "rtl_alt_m": ("RTL_RETURN_ALT", 1.0),
        "acceptance_m": ("NAV_ACC_RAD", 1.0),
    },
    arm_modes=frozenset(m.name for m in _PX4_MODES if m.nav not in (Nav.RTL, Nav.LAND)),
    mission_skips_home=False,
)

_APM_MODES = (
    Mode("STABILIZE", 0, Nav.HOLD),
    Mode("ALT_HOLD", 2, Nav.HOLD),
    Mode("AUTO", 3, Nav.MISSION),
    Mode("GUIDED", 4, Nav.GUIDED),
    Mode("LOITER", 5, Nav.HOLD),
    Mode("RTL", 6, Nav.RTL),
    Mode("LAND", 9, Nav.LAND),
    Mode("POSHOLD", 16, Nav.HOLD),
    Mode("BRAKE", 17, Nav.HOLD),
)

ARDUPILOT = Flavour(
    name="ardupilot",
    autopilot=mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
    modes=_APM_MODES,
    boot_mode="STABILIZE",
    hold_mode="GUIDED",
    takeoff_mode=None,
    setpoint_mode="GUIDED",
    param_names={
        "takeoff_alt_m": ("PILOT_TKOFF_ALT", 0.01),
        "cruise_mps": ("WPNAV_SPEED", 0.01),
        "climb_mps": ("WPNAV_SPEED_UP", 0.01),
        "land_mps": ("LAND_SPEED", 0.01),
        "rtl_alt_m": ("RTL_ALT", 0.01),
        "acceptance_m": ("WPNAV_RADIUS", 0.01),
    },
    arm_modes=frozenset({"STABILIZE", "ALT_HOLD", "GUIDED", "LOITER", "POSHOLD", "BRAKE"}),
    mission_skips_home=True,
)

FLAVOURS = {f.name: f for f in (PX4, ARDUPILOT)}
