"""The autopilot's command protocol: COMMAND_LONG / COMMAND_INT -> action -> a COMMAND_ACK with the
MAV_RESULT the real stack gives (UNSUPPORTED for what it does not handle), and REQUEST_DATA_STREAM.

Every handler returns a MAV_RESULT, or None where the real stack sends no ACK at all (PX4's
autopilot leaves camera commands to a camera); the vehicle's state changes only when the result
is ACCEPTED. The camera component has its own commands (``camera.Camera``).
"""

from __future__ import annotations

import math

from acr_flight.geo import geodetic_to_map

from .flavour import STREAM_BY_ID, Nav, mav
from .mission import ABSOLUTE_FRAMES, RELATIVE_FRAMES
from .telemetry import ENCODERS, emit, statustext

_FORCE_MAGIC = 21196  # param2 of COMPONENT_ARM_DISARM that forces arming/disarming

#: Camera-protocol commands: ArduPilot's autopilot answers them UNSUPPORTED, PX4's not at all.
CAMERA_COMMANDS = frozenset(
    {
        mav.MAV_CMD_SET_CAMERA_ZOOM,
        mav.MAV_CMD_SET_CAMERA_FOCUS,
        mav.MAV_CMD_REQUEST_CAMERA_INFORMATION,
        mav.MAV_CMD_REQUEST_CAMERA_SETTINGS,
        mav.MAV_CMD_IMAGE_START_CAPTURE,
        mav.MAV_CMD_VIDEO_START_CAPTURE,
    }
)


def _int(x: float) -> int:
    """A command parameter as an integer; NaN (MAVSDK's 'unused') counts as 0."""
    return int(x) if math.isfinite(x) else 0


class Cmd:
    """COMMAND_LONG and COMMAND_INT seen alike: params 1-7, frame, lat/lon in degrees."""

    def __init__(self, msg):
        self.command = msg.command
        self.is_int = msg.get_type() == "COMMAND_INT"
        self.p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if self.is_int:
            self.frame = msg.frame
            self.lat = msg.x / 1e7 if msg.x != 0x7FFFFFFF else math.nan
            self.lon = msg.y / 1e7 if msg.y != 0x7FFFFFFF else math.nan
            self.p += [self.lat, self.lon, msg.z]
        else:
            self.frame = mav.MAV_FRAME_GLOBAL
            self.lat, self.lon = msg.param5, msg.param6
            self.p += [msg.param5, msg.param6, msg.param7]


def _reposition(v, c: Cmd) -> int:
    """DO_REPOSITION. ArduPilot: COMMAND_INT only, its frame honoured, its speed ignored. PX4: both
    forms, z AMSL whatever the frame, param1 the leg's speed."""
    if not c.is_int and not v.flavour.reposition_by_command_long:
        return mav.MAV_RESULT_UNSUPPORTED
    if c.frame not in ABSOLUTE_FRAMES | RELATIVE_FRAMES:
        return mav.MAV_RESULT_UNSUPPORTED
    x, y, z = (float(a) for a in v.pos)
    if not (math.isnan(c.lat) or math.isnan(c.lon)):
        if not (-90.0 <= c.lat <= 90.0 and -180.0 <= c.lon <= 180.0):
            return mav.MAV_RESULT_DENIED  # both stacks check the coordinates before they fly there
        x, y = geodetic_to_map(v.world.origin, c.lat, c.lon)
    if not math.isnan(c.p[6]):
        z = v.command_alt_to_rel(c.p[6], c.frame in ABSOLUTE_FRAMES)
    speed = c.p[0] if c.p[0] > 0 else None
    change_mode = _int(c.p[1]) & mav.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
    return v.reposition(x, y, z, speed, bool(change_mode))


def _takeoff(v, c: Cmd) -> int:
    alt = c.p[6]
    return v.takeoff(alt if math.isnan(alt) else v.command_alt_to_rel(alt, False))


def _set_mode(v, c: Cmd) -> int:
    """DO_SET_MODE: param1 base mode (CUSTOM_MODE_ENABLED), param2 custom mode; PX4 splits
    main mode (param2) and sub mode (param3)."""
    if not _int(c.p[0]) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return mav.MAV_RESULT_UNSUPPORTED
    if v.flavour.split_custom_mode:
        custom = (_int(c.p[1]) << 16) | (_int(c.p[2]) << 24)
    else:
        custom = _int(c.p[1])
    return set_custom_mode(v, custom)


def set_custom_mode(v, custom_mode: int) -> int:
    mode = v.flavour.by_custom(custom_mode)
    if mode is None and v.flavour.split_custom_mode and custom_mode >> 16 & 0xFF == 4 and custom_mode >> 24 == 0:
        mode = v.flavour.by_name("LOITER")  # AUTO without a sub mode
    return mav.MAV_RESULT_UNSUPPORTED if mode is None else v.set_mode(mode.name)


def _request_message(v, msg_id: int) -> int:
    """REQUEST_MESSAGE: ACCEPTED and sent where the stack has the message (possibly nothing, e.g.
    HOME_POSITION before home is set); ArduPilot also ACKs CAMERA_INFORMATION and sends nothing."""
    name = STREAM_BY_ID.get(msg_id)
    if name in ENCODERS:
        emit(v, [name])
        return mav.MAV_RESULT_ACCEPTED
    if msg_id in v.flavour.accepted_silent_ids:
        return mav.MAV_RESULT_ACCEPTED
    return v.flavour.request_refusal


def _message_interval(v, c: Cmd, set_it: bool) -> int:
    """SET/GET_MESSAGE_INTERVAL for the streams the flavour has; ArduPilot refuses the rest with a
    STATUSTEXT naming the id (STATUSTEXT itself included), PX4 with FAILED."""
    msg_id = _int(c.p[0])
    name = STREAM_BY_ID.get(msg_id)
    f = v.flavour
    if name not in f.streamable:
        if msg_id in f.accepted_silent_ids:
            return mav.MAV_RESULT_ACCEPTED
        if "no_message" in f.texts:
            statustext(v, mav.MAV_SEVERITY_INFO, f.texts["no_message"].format(msg_id))
        return f.interval_refusal
    if name not in ENCODERS:  # PX4 accepts STATUSTEXT, which goes out as it happens anyway
        return mav.MAV_RESULT_ACCEPTED
    if set_it:
        v.streams.set_interval(name, c.p[1], v.now_s)
        if name == "ACR_SIM_TIME":
            v.link.asked_sim_time = True  # and after every lockstep advance
    else:
        v.link.send(v.link.mav.message_interval_encode(msg_id, v.streams.interval_us(name)))
    return mav.MAV_RESULT_ACCEPTED


def _mission_start(v, c: Cmd) -> int:
    if 0 < _int(c.p[0]) < len(v.mission.items):
        v.mission.current = _int(c.p[0])
    return v.set_mode(next(m.name for m in v.flavour.modes if m.nav is Nav.MISSION))


HANDLERS = {
    mav.MAV_CMD_COMPONENT_ARM_DISARM: lambda v, c: (
        v.arm(_int(c.p[1]) == _FORCE_MAGIC) if c.p[0] >= 0.5 else v.disarm(_int(c.p[1]) == _FORCE_MAGIC)
    ),
    mav.MAV_CMD_NAV_TAKEOFF: _takeoff,
    mav.MAV_CMD_NAV_LAND: lambda v, c: v.land(),
    mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda v, c: v.rtl(),
    mav.MAV_CMD_DO_SET_MODE: _set_mode,
    mav.MAV_CMD_DO_REPOSITION: _reposition,
    mav.MAV_CMD_DO_CHANGE_SPEED: lambda v, c: v.guidance.set_speed(c.p[1]),
    mav.MAV_CMD_REQUEST_MESSAGE: lambda v, c: _request_message(v, _int(c.p[0])),
    mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda v, c: _request_message(v, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
    mav.MAV_CMD_SET_MESSAGE_INTERVAL: lambda v, c: _message_interval(v, c, True),
    mav.MAV_CMD_GET_MESSAGE_INTERVAL: lambda v, c: _message_interval(v, c, False),
    mav.MAV_CMD_MISSION_START: _mission_start,
    mav.MAV_CMD_DO_SET_MISSION_CURRENT: lambda v, c: v.mission.set_current(v, _int(c.p[0])),
}


def handle(v, msg) -> None:
    """Run a command addressed to this autopilot and acknowledge it to the sender."""
    if msg.target_system not in (0, v.sysid) or msg.target_component not in (0, 1):
        return
    c = Cmd(msg)
    if c.command in CAMERA_COMMANDS:
        result = mav.MAV_RESULT_UNSUPPORTED if v.flavour.acks_camera_commands else None
    else:
        handler = HANDLERS.get(c.command)
        try:
            result = mav.MAV_RESULT_UNSUPPORTED if handler is None else handler(v, c)
        except (ValueError, OverflowError):
            result = mav.MAV_RESULT_DENIED  # NaN or out-of-range parameters
    if result is not None:
        v.link.send(v.link.mav.command_ack_encode(c.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))


def request_data_stream(v, msg) -> None:
    """ArduPilot's REQUEST_DATA_STREAM: a group of streams at a rate (Hz, sim time); rate 0 or
    start_stop 0 stops them. PX4 ignores it."""
    if msg.target_system not in (0, v.sysid) or msg.target_component not in (0, 1):
        return
    names = v.flavour.data_stream_groups.get(msg.req_stream_id, ())
    interval_us = 1e6 / msg.req_message_rate if msg.start_stop and msg.req_message_rate > 0 else -1
    for name in names:
        v.streams.set_interval(name, interval_us, v.now_s)
