"""The mission protocol (upload, download, clear, set current) and the mission executor.

Items are stored as MISSION_ITEM_INT fields. Executed: NAV_WAYPOINT (param1 hold s, param2
acceptance radius m), NAV_TAKEOFF, NAV_LAND, NAV_RETURN_TO_LAUNCH, NAV_LOITER_TIME,
NAV_LOITER_UNLIM, DO_CHANGE_SPEED and SET_CAMERA_ZOOM; other items are passed over. Each
reached item sends MISSION_ITEM_REACHED and a MISSION_CURRENT. ArduPilot's item 0 is home
and is not flown.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from acr_flight.geo import geodetic_to_map

from .flavour import Nav, mav

RELATIVE_FRAMES = {
    mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mav.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
}
ABSOLUTE_FRAMES = {mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT}


@dataclass
class Item:
    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int  # latitude degE7
    y: int  # longitude degE7
    z: float


def item_from_msg(m) -> Item:
    if m.get_type() == "MISSION_ITEM":
        x, y = int(round(m.x * 1e7)), int(round(m.y * 1e7))
    else:
        x, y = m.x, m.y
    return Item(m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1, m.param2, m.param3, m.param4, x, y, m.z)


def item_target(v, it: Item) -> tuple[float, float, float]:
    """Map-frame (x, y, alt above home) of an item; lat/lon 0 or NaN alt mean 'where it is'."""
    x, y, z = (float(c) for c in v.pos)
    if it.x != 0 or it.y != 0:
        x, y = geodetic_to_map(v.world.origin, it.x / 1e7, it.y / 1e7)
    if not math.isnan(it.z):
        if it.frame in ABSOLUTE_FRAMES:
            z = it.z - v.home_amsl_m
        elif it.frame in RELATIVE_FRAMES:
            z = it.z
    return x, y, z


class Mission:
    def __init__(self):
        self.items: list[Item] = []
        self.current = 0
        self._upload: list[Item] | None = None
        self._upload_peer = (0, 0)
        self._begun = -1
        self._hold_until_s: float | None = None
        self.state = mav.MISSION_STATE_NO_MISSION

    # ------------------------------------------------------------ protocol

    def handle(self, v, msg) -> None:
        kind = msg.get_type()
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = getattr(msg, "mission_type", 0)
        link = v.link.mav
        if kind == "MISSION_COUNT":
            if mtype != mav.MAV_MISSION_TYPE_MISSION:
                ok = mav.MAV_MISSION_ACCEPTED if msg.count == 0 else mav.MAV_MISSION_UNSUPPORTED
                v.link.send(link.mission_ack_encode(*peer, ok, mtype))
                return
            if msg.count == 0:
                self._replace([])
                v.link.send(link.mission_ack_encode(*peer, mav.MAV_MISSION_ACCEPTED, mtype))
                return
            self._upload, self._upload_peer = [], peer
            v.link.send(link.mission_request_int_encode(*peer, 0, mtype))
            self._upload_count = msg.count
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM") and self._upload is not None:
            expected = len(self._upload)
            if msg.seq == expected:
                self._upload.append(item_from_msg(msg))
                expected += 1
            if expected == self._upload_count:
                self._replace(self._upload)
                self._upload = None
                v.link.send(link.mission_ack_encode(*peer, mav.MAV_MISSION_ACCEPTED, mtype))
            else:
                v.link.send(link.mission_request_int_encode(*peer, expected, mtype))
        elif kind == "MISSION_REQUEST_LIST":
            count = len(self.items) if mtype == mav.MAV_MISSION_TYPE_MISSION else 0
            v.link.send(link.mission_count_encode(*peer, count, mtype))
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if mtype != mav.MAV_MISSION_TYPE_MISSION or not 0 <= msg.seq < len(self.items):
                v.link.send(link.mission_ack_encode(*peer, mav.MAV_MISSION_INVALID_SEQUENCE, mtype))
                return
            it = self.items[msg.seq]
            fields = (
                it.seq,
                it.frame,
                it.command,
                int(it.seq == self.current),
                it.autocontinue,
                it.param1,
                it.param2,
                it.param3,
                it.param4,
            )
            if kind == "MISSION_REQUEST_INT":
                v.link.send(link.mission_item_int_encode(*peer, *fields, it.x, it.y, it.z, mtype))
            else:
                v.link.send(link.mission_item_encode(*peer, *fields, it.x / 1e7, it.y / 1e7, it.z, mtype))
        elif kind == "MISSION_CLEAR_ALL":
            if mtype == mav.MAV_MISSION_TYPE_MISSION:
                self._replace([])
            v.link.send(link.mission_ack_encode(*peer, mav.MAV_MISSION_ACCEPTED, mtype))
        elif kind == "MISSION_SET_CURRENT":
            self.set_current(v, msg.seq)

    def _replace(self, items: list[Item]) -> None:
        self.items = items
        self.current = 0
        self._begun = -1
        self.state = mav.MISSION_STATE_NOT_STARTED if items else mav.MISSION_STATE_NO_MISSION

    def set_current(self, v, seq: int) -> int:
        if not 0 <= seq < len(self.items):
            return mav.MAV_RESULT_DENIED
        self.current = seq
        self._begun = -1
        v.link.send(self.current_message(v))
        return mav.MAV_RESULT_ACCEPTED

    def current_message(self, v):
        mission_mode = 1 if v.mode.nav is Nav.MISSION else 2  # MISSION_CURRENT.mission_mode: in / not in mission mode
        return v.link.mav.mission_current_encode(self.current, len(self.items), self.state, mission_mode)

    # ------------------------------------------------------------ execution

    def start(self, v) -> None:
        if v.flavour.mission_skips_home and self.current == 0 and len(self.items) > 1:
            self.current = 1
        if self.current >= len(self.items):
            self.current = 0
        self._begun = -1
        self.state = mav.MISSION_STATE_ACTIVE

    def step(self, v) -> None:
        if self.state != mav.MISSION_STATE_ACTIVE or self.current >= len(self.items):
            return
        it = self.items[self.current]
        if self._begun != self.current:
            self._begun = self.current
            self._hold_until_s = None
            self._begin(v, it)
        if self._reached(v, it):
            self._advance(v, it)

    def _begin(self, v, it: Item) -> None:
        c = it.command
        if c in (mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_LOITER_TIME, mav.MAV_CMD_NAV_LOITER_UNLIM):
            v.guidance.go(*item_target(v, it), v.guidance.leg_speed())
        elif c == mav.MAV_CMD_NAV_TAKEOFF:
            x, y, _ = (float(a) for a in v.pos)
            v.guidance.go(x, y, item_target(v, it)[2], v.param_si("cruise_mps"))
        elif c == mav.MAV_CMD_NAV_LAND:
            x, y, _ = item_target(v, it)
            v.homing.start_descent(x, y)
        elif c == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.state = mav.MISSION_STATE_COMPLETE
            v.set_mode("RTL")
        elif c == mav.MAV_CMD_DO_CHANGE_SPEED:
            v.guidance.set_speed(it.param2)
        elif c == mav.MAV_CMD_SET_CAMERA_ZOOM and v.camera is not None:
            v.camera.zoom(int(it.param1), it.param2)

    def _reached(self, v, it: Item) -> bool:
        c = it.command
        if c in (mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_LOITER_TIME):
            tx, ty, tz = item_target(v, it)
            radius = it.param2 if c == mav.MAV_CMD_NAV_WAYPOINT and it.param2 > 0 else v.param_si("acceptance_m")
            x, y, z = v.pos
            if math.hypot(tx - x, ty - y) > radius or abs(tz - z) > 1.0:
                return False
            if self._hold_until_s is None:
                self._hold_until_s = v.now_s + max(it.param1, 0.0)
            return v.now_s >= self._hold_until_s
        if c == mav.MAV_CMD_NAV_TAKEOFF:
            return v.pos[2] >= item_target(v, it)[2] - 0.5
        if c == mav.MAV_CMD_NAV_LAND:
            return not v.airborne
        return c != mav.MAV_CMD_NAV_LOITER_UNLIM

    def _advance(self, v, it: Item) -> None:
        v.link.send(v.link.mav.mission_item_reached_encode(it.seq))
        v.events.append(f"mission item {it.seq} reached")
        self.current += 1
        if self.current >= len(self.items):
            self.current = len(self.items) - 1
            self.state = mav.MISSION_STATE_COMPLETE
            if v.armed and v.mode.nav is Nav.MISSION and v.flavour.takeoff_mode is not None:
                v.enter(v.flavour.hold_mode)
            if v.armed and v.phase != "descend":
                v.guidance.hold_here()
        v.link.send(self.current_message(v))
