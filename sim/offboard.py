"""SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT -> a map-frame setpoint for the vehicle.

Local frames: MAV_FRAME_LOCAL_NED (origin at home) and MAV_FRAME_LOCAL_OFFSET_NED (from the
current position). Global frames as in the mission protocol. type_mask bits 0-2 ignore the
position, bits 3-5 the velocity; a position wins over a velocity when both are given.
"""

from __future__ import annotations

import math

from acr_flight.geo import geodetic_to_map

from .flavour import mav
from .mission import ABSOLUTE_FRAMES, RELATIVE_FRAMES

_IGNORE_POS = 0b111
_IGNORE_VEL = 0b111000


def _finite(*xs: float) -> bool:
    return all(math.isfinite(x) for x in xs)


def handle(v, msg) -> None:
    if msg.target_system not in (0, v.sysid):
        return
    mask = msg.type_mask
    pos = vel = None
    if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
        if msg.coordinate_frame == mav.MAV_FRAME_LOCAL_NED:
            ox, oy, oz = v.home[0], v.home[1], 0.0
        elif msg.coordinate_frame == mav.MAV_FRAME_LOCAL_OFFSET_NED:
            ox, oy, oz = (float(a) for a in v.pos)
        else:
            v.link.stats["setpoint_bad_frame"] += 1
            return
        if not mask & _IGNORE_POS and _finite(msg.x, msg.y, msg.z):
            pos = (ox + msg.y, oy + msg.x, oz - msg.z)
    else:
        if msg.coordinate_frame not in ABSOLUTE_FRAMES | RELATIVE_FRAMES:
            v.link.stats["setpoint_bad_frame"] += 1
            return
        if not mask & _IGNORE_POS and _finite(msg.alt):
            x, y = geodetic_to_map(v.world.origin, msg.lat_int / 1e7, msg.lon_int / 1e7)
            alt = msg.alt - v.home_amsl_m if msg.coordinate_frame in ABSOLUTE_FRAMES else msg.alt
            pos = (x, y, alt)
    if not mask & _IGNORE_VEL and _finite(msg.vx, msg.vy, msg.vz):
        vel = (msg.vy, msg.vx, -msg.vz)  # NED -> east, north, up
    if pos is None and vel is None:
        v.link.stats["setpoint_empty"] += 1
        return
    v.receive_setpoint(pos, vel)
