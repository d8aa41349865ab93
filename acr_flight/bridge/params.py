"""Parameters of one vehicle: read one (PARAM_REQUEST_READ), and set it where it differs
(PARAM_SET, confirmed by the PARAM_VALUE echo).

The value field of PARAM_VALUE / PARAM_SET is a float. ArduPilot casts integers into it; PX4
copies an integer's bytes into it, and refuses a PARAM_SET whose type differs from the
parameter's, so a parameter is read first and set in the type it was read with.
"""

from __future__ import annotations

import logging
import math
import struct
import time

from acr_flight.bridge.commander import MAX_TRIES, RESEND_S
from acr_flight.bridge.telemetry import VehicleState
from acr_flight.bridge.wire import Endpoint, mav

log = logging.getLogger(__name__)

_INT_TYPES = {
    mav.MAV_PARAM_TYPE_UINT8: "B",
    mav.MAV_PARAM_TYPE_INT8: "b",
    mav.MAV_PARAM_TYPE_UINT16: "H",
    mav.MAV_PARAM_TYPE_INT16: "h",
    mav.MAV_PARAM_TYPE_UINT32: "I",
    mav.MAV_PARAM_TYPE_INT32: "i",
}


def decode(raw: float, ptype: int, bytewise: bool) -> float:
    fmt = _INT_TYPES.get(ptype)
    if not bytewise or fmt is None:
        return raw
    return float(struct.unpack("<" + fmt, struct.pack("<f", raw)[: struct.calcsize(fmt)])[0])


def encode(value: float, ptype: int, bytewise: bool) -> float:
    fmt = _INT_TYPES.get(ptype)
    if not bytewise or fmt is None:
        return float(value)
    packed = struct.pack("<" + fmt, int(round(value))).ljust(4, b"\0")
    return struct.unpack("<f", packed)[0]


class ParamRequest:
    """Make parameter ``name`` read ``value`` (None: only read it). ``phase`` goes "reading" ->
    ("setting" ->) "done"; or "missing" (never answered: no such parameter) or "refused" (read,
    but the echo never showed the new value). ``value_read`` is what the vehicle had."""

    def __init__(self, link: Endpoint, state: VehicleState, name: str, value: float | None, max_tries: int = MAX_TRIES):
        self.link, self.state, self.name, self.value = link, state, name, value
        self.max_tries = max_tries
        self.value_read: float | None = None
        self.phase = "reading"
        self.tries = 0
        self.next_s = 0.0
        self.state.params.pop(name, None)
        self._send()

    @property
    def bytewise(self) -> bool:
        return self.state.autopilot == mav.MAV_AUTOPILOT_PX4

    @property
    def done(self) -> bool:
        return self.phase not in ("reading", "setting")

    @property
    def accepted(self) -> bool:
        """Read, and set to the value asked (if one was)."""
        return self.phase == "done"

    def _send(self) -> None:
        target = self.state.sysid or 0
        name = self.name.encode()
        if self.phase == "setting":
            assert self.value is not None  # "setting" follows a read only when a value was asked
            ptype = self.state.params[self.name][1]
            self.link.mav.param_set_send(target, 1, name, encode(self.value, ptype, self.bytewise), ptype)
        else:
            self.link.mav.param_request_read_send(target, 1, name, -1)
        self.tries += 1
        self.next_s = time.monotonic() + RESEND_S

    def service(self) -> None:
        if self.done:
            return
        heard = self.state.params.get(self.name)
        if heard is not None:
            value = decode(heard[0], heard[1], self.bytewise)
            if self.phase == "reading":
                self.value_read = value
                if self.value is None or _same(value, self.value):
                    self.phase = "done"
                    return
                self.phase, self.tries = "setting", 0
                self._send()
                return
            assert self.value is not None
            if _same(value, self.value):
                self.phase = "done"
                log.info("param %s set to %g (was %g)", self.name, value, self.value_read)
                return
        if time.monotonic() >= self.next_s:
            if self.tries >= self.max_tries:
                self.phase = "missing" if self.phase == "reading" else "refused"
                return
            self._send()

    def outcome(self) -> str:
        if not self.done:
            return f"{self.name}: no answer yet"
        if self.phase == "missing":
            return f"{self.name}: no answer (the vehicle has no such parameter)"
        if self.phase == "refused":
            return f"{self.name}: still {self.value_read:g} after {self.tries} PARAM_SETs to {self.value:g}"
        return f"{self.name} = {self.value if self.value is not None else self.value_read:g}"


def _same(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-4)
