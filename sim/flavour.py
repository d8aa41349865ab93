"""What differs between a PX4 and an ArduCopter vehicle, as measured against the real stacks
(ArduCopter 4.7.0-dev SITL and PX4 1.16.2 SITL-SIH, docs/autopilots.md and the conformance
test in tests/autopilot): modes, heartbeat identity, parameters and their units, warm-up times,
which streams are sent unasked and which requests are refused with which MAV_RESULT, the
STATUSTEXTs, and how each reads altitudes and speeds in its commands.

The simulated autopilot has one set of behaviours (``Nav``); each flavour names them with its
own modes so that MAVSDK, MAVProxy and pymavlink show the mode names they know. Everything else
a flavour changes is data in ``Flavour``; the autopilot logic itself is in ``autopilot.py``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as apm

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
class Warmup:
    """Vehicle seconds from the world's start to a 3D GPS fix, to home (ArduPilot: the EKF origin),
    and to a position estimate good enough to arm in a position mode."""

    gps_fix_s: float
    home_s: float
    ready_s: float


@dataclass(frozen=True)
class Failsafes:
    """The stack's own failsafes, set by its own parameters (in ``param_defaults``, so a ground
    station reads and sets them as on the real stack): the battery's critical level, a fraction
    of the pack or the mAh left, and the geofence, a radius and a ceiling around home. Each
    action parameter holds the stack's code; ``*_actions`` maps a code to the mode it enters (a
    code not there only warns)."""

    battery_level_param: str
    battery_level_in_mah: bool
    battery_action_param: str
    battery_actions: dict[int, str]
    fence_enable_param: str | None  # ArduPilot's FENCE_ENABLE; PX4's fence is on where a distance is set
    fence_radius_param: str
    fence_alt_param: str
    fence_action_param: str
    fence_actions: dict[int, str]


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
    #: the parameters' real defaults (the pack capacity and system id come from the config)
    param_defaults: dict[str, float]
    #: parameters PX4 sends as INT32, bytewise in PARAM_VALUE's float
    int_params: frozenset[str]
    sysid_param: str
    #: DO_SET_MODE carries PX4's main mode in param2 and its sub mode in param3 (ArduPilot: param2 only)
    split_custom_mode: bool
    capacity_param: str  # the pack capacity in mAh
    battery_volts: float  # the simulated analog monitor's (constant) pack voltage
    #: modes arming is allowed in (ArduCopter refuses AUTO, RTL and LAND)
    arm_modes: frozenset[str]
    mission_skips_home: bool  # ArduPilot's mission item 0 is home
    warmup: Warmup
    gps_fix_type: int  # GPS_RAW_INT fix_type once fixed (ArduPilot's SITL GPS reports RTK fixed)
    #: ArduPilot's SITL receiver reports fix_type 1 with a wrong position before its fix
    fixless_gps_position: bool
    #: GLOBAL_POSITION_INT before home: ArduPilot sends zeros until its EKF origin; PX4 none until the fix
    zero_position_until_home: bool
    #: ArduPilot's SYS_STATUS pre-arm bit reflects STABILIZE's checks: healthy once home is set
    prearm_bit_from_home: bool
    #: streams sent without any request (name -> Hz); ArduPilot sends HEARTBEAT and TIMESYNC only
    unasked_hz: dict[str, float]
    #: the simulator's own messages (camera status, detections, ACR_SIM_TIME) sent unasked too;
    #: else only once asked (SET_MESSAGE_INTERVAL, and ACR_SIM_CONTROL for the time)
    sim_messages_unasked: bool
    #: stream names SET_MESSAGE_INTERVAL accepts; the rest get ``interval_refusal``
    streamable: frozenset[str]
    interval_refusal: int
    #: message ids both requests accept although nothing is ever sent (ArduPilot: CAMERA_INFORMATION)
    accepted_silent_ids: frozenset[int]
    request_refusal: int  # REQUEST_MESSAGE of an id it cannot send
    #: REQUEST_DATA_STREAM groups -> stream names (ArduPilot only; PX4 ignores the message)
    data_stream_groups: dict[int, tuple[str, ...]]
    arm_refusal: int  # MAV_RESULT of an arming refused by a pre-arm check
    statustext_needs_gcs: bool  # PX4 sends STATUSTEXT only to a link that hears a GCS heartbeat
    text_suffix: str  # PX4 ends its texts with a tab (the text is also sent as an event)
    texts: dict[str, str]
    #: COMMAND_LONG DO_REPOSITION handled (PX4) or UNSUPPORTED (ArduPilot: COMMAND_INT only)
    reposition_by_command_long: bool
    reposition_speed_honoured: bool  # DO_REPOSITION param1 (ArduPilot ignores it)
    #: NAV_TAKEOFF param7 and DO_REPOSITION z are AMSL whatever the frame (PX4, as measured)
    amsl_command_altitudes: bool
    #: ArduPilot's GUIDED WP sub-mode starts every new leg series at WPNAV_SPEED: a DO_CHANGE_SPEED
    #: before the first setpoint after take-off is lost, one after it holds for later setpoints
    speed_resets_on_first_setpoint: bool
    acks_camera_commands: bool  # ArduPilot answers SET_CAMERA_ZOOM UNSUPPORTED; PX4 sends no ACK
    takeoff_when_disarmed: bool  # PX4 ACKs NAV_TAKEOFF disarmed and enters TAKEOFF; nothing flies
    #: PX4 ACKs OFFBOARD without a setpoint stream; on the ground it enters it (and refuses to arm)
    offboard_without_stream_accepted: bool
    setpoints_on_ground: bool  # PX4 OFFBOARD takes off towards a setpoint; ArduPilot GUIDED ignores it
    mode_after_landing: str | None  # PX4 shows LOITER once disarmed after RTL/LAND; ArduPilot keeps it
    failsafes: Failsafes

    def by_name(self, name: str) -> Mode | None:
        return next((m for m in self.modes if m.name == name.upper()), None)

    def mode(self, name: str) -> Mode:
        """One of this flavour's own modes, by the name its tables use (a typo is a bug here)."""
        found = self.by_name(name)
        if found is None:
            raise KeyError(f"{self.name} has no mode {name!r}")
        return found

    def by_custom(self, custom_mode: int) -> Mode | None:
        return next((m for m in self.modes if m.custom_mode == custom_mode), None)


#: Streams the simulator can send (telemetry.ENCODERS' names), with their MAVLink ids.
STREAM_IDS = {
    "HEARTBEAT": mav.MAVLINK_MSG_ID_HEARTBEAT,
    "SYS_STATUS": mav.MAVLINK_MSG_ID_SYS_STATUS,
    "SYSTEM_TIME": mav.MAVLINK_MSG_ID_SYSTEM_TIME,
    "GPS_RAW_INT": mav.MAVLINK_MSG_ID_GPS_RAW_INT,
    "ATTITUDE": mav.MAVLINK_MSG_ID_ATTITUDE,
    "LOCAL_POSITION_NED": mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    "GLOBAL_POSITION_INT": mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    "MISSION_CURRENT": mav.MAVLINK_MSG_ID_MISSION_CURRENT,
    "VFR_HUD": mav.MAVLINK_MSG_ID_VFR_HUD,
    "TIMESYNC": mav.MAVLINK_MSG_ID_TIMESYNC,
    "BATTERY_STATUS": mav.MAVLINK_MSG_ID_BATTERY_STATUS,
    "AUTOPILOT_VERSION": mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    "EKF_STATUS_REPORT": apm.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
    "HOME_POSITION": mav.MAVLINK_MSG_ID_HOME_POSITION,
    "GPS_GLOBAL_ORIGIN": mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
    "EXTENDED_SYS_STATE": mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    "STATUSTEXT": mav.MAVLINK_MSG_ID_STATUSTEXT,
    "ACR_SIM_TIME": mav.MAVLINK_MSG_ID_ACR_SIM_TIME,  # the simulator's own clock, no real stack's
}
STREAM_BY_ID = {i: name for name, i in STREAM_IDS.items()}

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

#: PX4's onboard link streams everything from the start; the simulator keeps the rates modest.
_PX4_RATES_HZ = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "BATTERY_STATUS": 1.0,
    "GLOBAL_POSITION_INT": 10.0,
    "LOCAL_POSITION_NED": 10.0,
    "ATTITUDE": 10.0,
    "EXTENDED_SYS_STATE": 1.0,
    "HOME_POSITION": 0.5,
    "GPS_RAW_INT": 1.0,
    "SYSTEM_TIME": 1.0,
    "VFR_HUD": 1.0,
    "MISSION_CURRENT": 1.0,
}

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
        "takeoff_climb_mps": ("MPC_TKO_SPEED", 1.0),
        "cruise_mps": ("MPC_XY_CRUISE", 1.0),
        "setpoint_mps": ("MPC_XY_VEL_MAX", 1.0),
        "climb_mps": ("MPC_Z_VEL_MAX_UP", 1.0),
        "descent_mps": ("MPC_Z_V_AUTO_DN", 1.0),
        "land_mps": ("MPC_LAND_SPEED", 1.0),
        "rtl_alt_m": ("RTL_RETURN_ALT", 1.0),
        "rtl_descend_alt_m": ("RTL_DESCEND_ALT", 1.0),
        "rtl_land_delay_s": ("RTL_LAND_DELAY", 1.0),
        "rtl_cone_deg": ("RTL_CONE_ANG", 1.0),
        "acceptance_m": ("NAV_ACC_RAD", 1.0),
        "auto_disarm_s": ("COM_DISARM_PRFLT", 1.0),
        "landing_disarm_s": ("COM_DISARM_LAND", 1.0),
        "offboard_loss_s": ("COM_OF_LOSS_T", 1.0),
    },
    param_defaults={
        "MIS_TAKEOFF_ALT": 2.5,
        "MPC_TKO_SPEED": 1.5,
        "MPC_XY_CRUISE": 5.0,
        "MPC_XY_VEL_MAX": 12.0,
        "MPC_Z_VEL_MAX_UP": 3.0,
        "MPC_Z_V_AUTO_DN": 1.5,
        "MPC_LAND_SPEED": 0.7,
        "RTL_RETURN_ALT": 30.0,
        "RTL_DESCEND_ALT": 10.0,
        "RTL_LAND_DELAY": 0.0,
        "RTL_CONE_ANG": 45.0,
        "NAV_ACC_RAD": 10.0,
        "COM_DISARM_PRFLT": 10.0,
        "COM_DISARM_LAND": 2.0,
        "COM_OF_LOSS_T": 1.0,
        "COM_OBL_RC_ACT": 0.0,
        # failsafes, as PX4 1.16.2 SITL reports them: return at 7 %, geofence off (no distance), hold
        "BAT_CRIT_THR": 0.07,
        "COM_LOW_BAT_ACT": 3.0,
        "GF_MAX_HOR_DIST": 0.0,
        "GF_MAX_VER_DIST": 0.0,
        "GF_ACTION": 2.0,
    },
    int_params=frozenset({"MAV_SYS_ID", "RTL_CONE_ANG", "COM_OBL_RC_ACT", "COM_LOW_BAT_ACT", "GF_ACTION"}),
    sysid_param="MAV_SYS_ID",
    split_custom_mode=True,
    capacity_param="BAT1_CAPACITY",
    battery_volts=16.2,
    arm_modes=frozenset(m.name for m in _PX4_MODES if m.nav not in (Nav.RTL, Nav.LAND)),
    mission_skips_home=False,
    warmup=Warmup(gps_fix_s=2.0, home_s=3.0, ready_s=5.0),
    gps_fix_type=mav.GPS_FIX_TYPE_3D_FIX,
    fixless_gps_position=False,
    zero_position_until_home=False,
    prearm_bit_from_home=False,
    unasked_hz=_PX4_RATES_HZ,
    sim_messages_unasked=True,
    streamable=frozenset(
        set(_PX4_RATES_HZ) - {"HEARTBEAT"} | {"TIMESYNC", "GPS_GLOBAL_ORIGIN", "STATUSTEXT", "ACR_SIM_TIME"}
    ),
    interval_refusal=mav.MAV_RESULT_FAILED,
    accepted_silent_ids=frozenset(),
    request_refusal=mav.MAV_RESULT_DENIED,
    data_stream_groups={},
    arm_refusal=mav.MAV_RESULT_TEMPORARILY_REJECTED,
    statustext_needs_gcs=True,
    text_suffix="\t",
    texts={
        "not_ready": "Arming denied: Resolve system health failures first",
        "no_home": "Arming denied: Resolve system health failures first",
        "mode_not_armable": "Arming denied: Resolve system health failures first",
        "battery": "Arming denied: Resolve system health failures first",
        "armed": "Armed by external command",
        "disarmed": "Disarmed by external command",
        "auto_disarmed": "Disarmed by auto preflight disarming",
        "took_off": "Takeoff detected",
        "rtl": "Returning to launch",
        "landed": "Landing detected",
        "landing_disarmed": "Disarmed by landing",
        "offboard_lost": "Failsafe activated",
        "battery_failsafe": "Failsafe activated: critical battery level",
        "fence_failsafe": "Failsafe activated: geofence violation",
    },
    reposition_by_command_long=True,
    reposition_speed_honoured=True,
    amsl_command_altitudes=True,
    speed_resets_on_first_setpoint=False,
    acks_camera_commands=False,
    takeoff_when_disarmed=True,
    offboard_without_stream_accepted=True,
    setpoints_on_ground=True,
    mode_after_landing="LOITER",
    failsafes=Failsafes(
        battery_level_param="BAT_CRIT_THR",
        battery_level_in_mah=False,
        battery_action_param="COM_LOW_BAT_ACT",
        battery_actions={2: "LAND", 3: "RTL"},
        fence_enable_param=None,
        fence_radius_param="GF_MAX_HOR_DIST",
        fence_alt_param="GF_MAX_VER_DIST",
        fence_action_param="GF_ACTION",
        fence_actions={2: "LOITER", 3: "RTL", 5: "LAND"},
    ),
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

#: ArduCopter's REQUEST_DATA_STREAM groups, as far as the simulator has their messages.
_APM_GROUPS = {
    mav.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS", "GPS_RAW_INT", "MISSION_CURRENT"),
    mav.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),
    mav.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE",),
    mav.MAV_DATA_STREAM_EXTRA2: ("VFR_HUD",),
    mav.MAV_DATA_STREAM_EXTRA3: ("BATTERY_STATUS", "EKF_STATUS_REPORT", "SYSTEM_TIME"),
}
_APM_GROUPS[mav.MAV_DATA_STREAM_ALL] = tuple(n for names in _APM_GROUPS.values() for n in names)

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
        "takeoff_climb_mps": ("WPNAV_SPEED_UP", 0.01),
        "cruise_mps": ("WPNAV_SPEED", 0.01),
        "setpoint_mps": ("WPNAV_SPEED", 0.01),
        "climb_mps": ("WPNAV_SPEED_UP", 0.01),
        "descent_mps": ("WPNAV_SPEED_DN", 0.01),
        "land_mps": ("LAND_SPEED", 0.01),
        "rtl_alt_m": ("RTL_ALT", 0.01),
        "rtl_final_alt_m": ("RTL_ALT_FINAL", 0.01),
        "rtl_loiter_s": ("RTL_LOIT_TIME", 0.001),
        "acceptance_m": ("WPNAV_RADIUS", 0.01),
        "auto_disarm_s": ("DISARM_DELAY", 1.0),
    },
    param_defaults={
        "PILOT_TKOFF_ALT": 0.0,
        "WPNAV_SPEED": 1000.0,
        "WPNAV_SPEED_UP": 250.0,
        "WPNAV_SPEED_DN": 150.0,
        "LAND_SPEED": 50.0,
        "RTL_ALT": 1500.0,
        "RTL_ALT_FINAL": 0.0,
        "RTL_LOIT_TIME": 5000.0,
        "WPNAV_RADIUS": 200.0,
        "DISARM_DELAY": 10.0,
        # failsafes, ArduCopter's defaults: the battery's off (no level), the fence disabled
        "BATT_CRT_MAH": 0.0,
        "BATT_FS_CRT_ACT": 0.0,
        "FENCE_ENABLE": 0.0,
        "FENCE_RADIUS": 300.0,
        "FENCE_ALT_MAX": 100.0,
        "FENCE_ACTION": 1.0,
    },
    int_params=frozenset(),
    sysid_param="SYSID_THISMAV",
    split_custom_mode=False,
    capacity_param="BATT_CAPACITY",
    battery_volts=12.6,
    arm_modes=frozenset({"STABILIZE", "ALT_HOLD", "GUIDED", "LOITER", "POSHOLD", "BRAKE"}),
    mission_skips_home=True,
    warmup=Warmup(gps_fix_s=10.0, home_s=20.0, ready_s=40.0),
    gps_fix_type=mav.GPS_FIX_TYPE_RTK_FIXED,
    fixless_gps_position=True,
    zero_position_until_home=True,
    prearm_bit_from_home=True,
    unasked_hz={"HEARTBEAT": 1.0, "TIMESYNC": 0.1},
    sim_messages_unasked=False,
    streamable=frozenset(set(STREAM_IDS) - {"STATUSTEXT"}),
    interval_refusal=mav.MAV_RESULT_DENIED,
    accepted_silent_ids=frozenset({mav.MAVLINK_MSG_ID_CAMERA_INFORMATION}),
    request_refusal=mav.MAV_RESULT_FAILED,
    data_stream_groups=_APM_GROUPS,
    arm_refusal=mav.MAV_RESULT_FAILED,
    statustext_needs_gcs=False,
    text_suffix="",
    texts={
        "not_ready": "Arm: Need Position Estimate",
        "no_home": "Arm: AHRS: waiting for home",
        "mode_not_armable": "Arm: Mode not armable",
        "battery": "Arm: Battery 1 below minimum",
        "armed": "Arming motors",
        "disarmed": "Disarming motors",
        "auto_disarmed": "Disarming motors",
        "landing_disarmed": "Disarming motors",
        "prearm": "PreArm: Need Position Estimate",
        "prearm_no_home": "PreArm: AHRS: waiting for home",
        "gps_detected": "GPS 1: detected u-blox",
        "origin_set": "EKF3 IMU0 origin set",
        "using_gps": "EKF3 IMU0 is using GPS",
        "no_message": "No ap_message for mavlink id ({})",
        "battery_failsafe": "Battery 1 is critical",
        "fence_failsafe": "Fence Breached",
    },
    reposition_by_command_long=False,
    reposition_speed_honoured=False,
    amsl_command_altitudes=False,
    speed_resets_on_first_setpoint=True,
    acks_camera_commands=True,
    takeoff_when_disarmed=False,
    offboard_without_stream_accepted=False,
    setpoints_on_ground=False,
    mode_after_landing=None,
    failsafes=Failsafes(
        battery_level_param="BATT_CRT_MAH",
        battery_level_in_mah=True,
        battery_action_param="BATT_FS_CRT_ACT",
        battery_actions={1: "LAND", 2: "RTL"},
        fence_enable_param="FENCE_ENABLE",
        fence_radius_param="FENCE_RADIUS",
        fence_alt_param="FENCE_ALT_MAX",
        fence_action_param="FENCE_ACTION",
        fence_actions={1: "RTL", 2: "LAND", 4: "BRAKE"},
    ),
)

FLAVOURS = {f.name: f for f in (PX4, ARDUPILOT)}
