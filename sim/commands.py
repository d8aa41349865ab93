"""The command protocol: COMMAND_LONG / COMMAND_INT -> action -> a COMMAND_ACK that tells the truth.

Every handler returns the MAV_RESULT of what the vehicle actually did; the vehicle's state
changes only when the result is ACCEPTED.
"""

from __future__ import annotations

import math

from acr_flight.geo import geodetic_to_map
from acr_sim import camera
from acr_sim.flavour import Nav, mav
from acr_sim.mission import _ABSOLUTE_FRAMES, _RELATIVE_FRAMES

_FORCE_MAGIC = 21196  # param2 of COMPONENT_ARM_DISARM that forces arming/disarming

_CAPABILITIES = (
    mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)


def _int(x: float) -> int:
    """A command parameter as an integer; NaN (MAVSDK's 'unused') counts as 0."""
    return int(x) if math.isfinite(x) else 0


class Cmd:
    """COMMAND_LONG and COMMAND_INT seen alike: params 1-7, frame, lat/lon in degrees."""

    def __init__(self, msg):
        self.command = msg.command
        self.p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if msg.get_type() == "COMMAND_INT":
            self.frame = msg.frame
            self.lat = msg.x / 1e7 if msg.x != 0x7FFFFFFF else math.nan
            self.lon = msg.y / 1e7 if msg.y != 0x7FFFFFFF else math.nan
            self.p += [self.lat, self.lon, msg.z]
        else:
            self.frame = mav.MAV_FRAME_GLOBAL
            self.lat, self.lon = msg.param5, msg.param6
            self.p += [msg.param5, msg.param6, msg.param7]


def autopilot_version(v):
    return v.link.mav.autopilot_version_encode(
        _CAPABILITIES, (1 << 24) | (15 << 16), 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x1209, 0x5741, 1000 + v.sysid
    )


def _reposition(v, c: Cmd) -> int:
    x, y, z = (float(a) for a in v.pos)
    if c.frame not in _ABSOLUTE_FRAMES | _RELATIVE_FRAMES:
        return mav.MAV_RESULT_UNSUPPORTED
    if not (math.isnan(c.lat) or math.isnan(c.lon)):
        x, y = geodetic_to_map(v.world.origin, c.lat, c.lon)
    alt = c.p[6]
    if not math.isnan(alt):
        z = alt - v.home_amsl_m if c.frame in _ABSOLUTE_FRAMES else alt
    speed = c.p[0] if c.p[0] > 0 else None
    change_mode = _int(c.p[1]) & mav.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
    return v.reposition(x, y, z, speed, bool(change_mode))


def _set_mode(v, c: Cmd) -> int:
    """DO_SET_MODE: param1 base mode (CUSTOM_MODE_ENABLED), param2 custom mode; PX4 splits
    main mode (param2) and sub mode (param3)."""
    if not _int(c.p[0]) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return mav.MAV_RESULT_UNSUPPORTED
    if v.flavour.name == "px4":
        custom = (_int(c.p[1]) << 16) | (_int(c.p[2]) << 24)
    else:
        custom = _int(c.p[1])
    return set_custom_mode(v, custom)


def set_custom_mode(v, custom_mode: int) -> int:
    mode = v.flavour.by_custom(custom_mode)
    if mode is None and v.flavour.name == "px4" and custom_mode >> 16 & 0xFF == 4 and custom_mode >> 24 == 0:
        mode = v.flavour.by_name("LOITER")  # AUTO without a sub mode
    return mav.MAV_RESULT_UNSUPPORTED if mode is None else v.set_mode(mode.name)


_REQUESTABLE = {
    mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
    mav.MAVLINK_MSG_ID_CAMERA_INFORMATION: camera.information,
    mav.MAVLINK_MSG_ID_CAMERA_SETTINGS: camera.settings,
    mav.MAVLINK_MSG_ID_VIDEO_STREAM_INFORMATION: camera.video_stream_information,
}


def _request_message(v, msg_id: int) -> int:
    from acr_sim.telemetry import BY_ID, emit

    if msg_id in _REQUESTABLE:
        v.link.send(_REQUESTABLE[msg_id](v))
    elif msg_id in BY_ID:
        emit(v, [BY_ID[msg_id]])
    else:
        return mav.MAV_RESULT_UNSUPPORTED
    return mav.MAV_RESULT_ACCEPTED


def _message_interval(v, c: Cmd, set_it: bool) -> int:
    from acr_sim.telemetry import BY_ID

    name = BY_ID.get(_int(c.p[0]))
    if name is None:
        return mav.MAV_RESULT_UNSUPPORTED
    if set_it:
        v.streams.set_interval(name, c.p[1], v.now_s)
    v.link.send(v.link.mav.message_interval_encode(_int(c.p[0]), v.streams.interval_us(name)))
    return mav.MAV_RESULT_ACCEPTED


def _mission_start(v, c: Cmd) -> int:
    if 0 < _int(c.p[0]) < len(v.mission.items):
        v.mission.current = _int(c.p[0])
    return v.set_mode(next(m.name for m in v.flavour.modes if m.nav is Nav.MISSION))


HANDLERS = {
    mav.MAV_CMD_COMPONENT_ARM_DISARM: lambda v, c: (
        v.arm(_int(c.p[1]) == _FORCE_MAGIC) if c.p[0] >= 0.5 else v.disarm(_int(c.p[1]) == _FORCE_MAGIC)
    ),
    mav.MAV_CMD_NAV_TAKEOFF: lambda v, c: v.takeoff(
        c.p[6] - v.home_amsl_m if v.flavour.name == "px4" and not math.isnan(c.p[6]) else c.p[6]
    ),
    mav.MAV_CMD_NAV_LAND: lambda v, c: v.land(),
    mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda v, c: v.rtl(),
    mav.MAV_CMD_DO_SET_MODE: _set_mode,
    mav.MAV_CMD_DO_REPOSITION: _reposition,
    mav.MAV_CMD_DO_CHANGE_SPEED: lambda v, c: v.set_speed(c.p[1]),
    mav.MAV_CMD_REQUEST_MESSAGE: lambda v, c: _request_message(v, _int(c.p[0])),
    mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda v, c: _request_message(v, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
    mav.MAV_CMD_REQUEST_CAMERA_INFORMATION: lambda v, c: _request_message(v, mav.MAVLINK_MSG_ID_CAMERA_INFORMATION),
    mav.MAV_CMD_REQUEST_CAMERA_SETTINGS: lambda v, c: _request_message(v, mav.MAVLINK_MSG_ID_CAMERA_SETTINGS),
    mav.MAV_CMD_SET_MESSAGE_INTERVAL: lambda v, c: _message_interval(v, c, True),
    mav.MAV_CMD_GET_MESSAGE_INTERVAL: lambda v, c: _message_interval(v, c, False),
    mav.MAV_CMD_SET_CAMERA_ZOOM: lambda v, c: camera.zoom(v, _int(c.p[0]), c.p[1]),
    mav.MAV_CMD_MISSION_START: _mission_start,
    mav.MAV_CMD_DO_SET_MISSION_CURRENT: lambda v, c: v.mission.set_current(v, _int(c.p[0])),
}

#: Commands a camera component (MAV_COMP_ID_CAMERA) answers besides the autopilot.
_CAMERA_COMMANDS = {
    mav.MAV_CMD_REQUEST_CAMERA_INFORMATION,
    mav.MAV_CMD_REQUEST_CAMERA_SETTINGS,
    mav.MAV_CMD_SET_CAMERA_ZOOM,
    mav.MAV_CMD_REQUEST_MESSAGE,
}


def handle(v, msg) -> None:
    """Run a command addressed to this vehicle and acknowledge it to the sender."""
    if msg.target_system not in (0, v.sysid):
        return
    if msg.target_component not in (0, 1) and not (
        msg.target_component == mav.MAV_COMP_ID_CAMERA and msg.command in _CAMERA_COMMANDS
    ):
        return
    c = Cmd(msg)
    handler = HANDLERS.get(c.command)
    try:
        result = mav.MAV_RESULT_UNSUPPORTED if handler is None else handler(v, c)
    except (ValueError, OverflowError):
        result = mav.MAV_RESULT_DENIED  # NaN or out-of-range parameters
    v.link.send(v.link.mav.command_ack_encode(c.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
