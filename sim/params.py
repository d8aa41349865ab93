"""The parameter protocol (PARAM_REQUEST_LIST / _READ, PARAM_SET -> PARAM_VALUE) of one component.

Values are kept as floats in the stack's own units (ArduPilot's centimetres and milliseconds,
PX4's metres and seconds). PX4 sends its INT32 parameters bytewise in PARAM_VALUE's float (as
MAVSDK and QGroundControl expect); the rest go as REAL32. Unknown names get no answer, as on both
autopilots.
"""

from __future__ import annotations

import struct

from .flavour import Flavour, mav

_INT_TYPES = frozenset(
    {
        mav.MAV_PARAM_TYPE_UINT8,
        mav.MAV_PARAM_TYPE_INT8,
        mav.MAV_PARAM_TYPE_UINT16,
        mav.MAV_PARAM_TYPE_INT16,
        mav.MAV_PARAM_TYPE_UINT32,
        mav.MAV_PARAM_TYPE_INT32,
    }
)


def autopilot_defaults(flavour: Flavour, cfg, sysid: int) -> dict[str, float]:
    """The stack's real defaults, the system id, and the pack capacity (mAh at the simulated
    monitor's voltage) of the config's battery_wh + reserve_wh."""
    capacity_mah = (cfg.energy.battery_wh + cfg.energy.reserve_wh) / flavour.battery_volts * 1000.0
    return {flavour.sysid_param: float(sysid), flavour.capacity_param: round(capacity_mah)} | flavour.param_defaults


def _as_int_bits(value: float) -> float:
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def _from_int_bits(value: float) -> float:
    return float(struct.unpack("<i", struct.pack("<f", value))[0])


class Params:
    def __init__(self, values: dict[str, float], int_names: frozenset[str] = frozenset(), on_set=None):
        """``on_set(name, value)``, if given, applies a PARAM_SET instead of storing the value."""
        self.values = values
        self.names = list(values)
        self.int_names = int_names
        self.on_set = on_set

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def _value_msg(self, enc, name: str):
        value, kind = float(self.values[name]), mav.MAV_PARAM_TYPE_REAL32
        if name in self.int_names:
            value, kind = _as_int_bits(value), mav.MAV_PARAM_TYPE_INT32
        return enc.param_value_encode(name.encode(), value, kind, len(self.names), self.names.index(name))

    def handle(self, msg, send, enc) -> None:
        """Answer a parameter message with PARAM_VALUEs, encoded by ``enc`` and passed to ``send``."""
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            for name in self.names:
                send(self._value_msg(enc, name))
            return
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        if kind == "PARAM_REQUEST_READ":
            if msg.param_index >= 0:
                if msg.param_index >= len(self.names):
                    return
                name = self.names[msg.param_index]
            if name in self.values:
                send(self._value_msg(enc, name))
        elif kind == "PARAM_SET" and name in self.values:
            value = float(msg.param_value)
            if name in self.int_names and msg.param_type in _INT_TYPES:
                value = _from_int_bits(value)
            if value == value:  # NaN is refused (unchanged)
                if self.on_set is not None:
                    self.on_set(name, value)
                else:
                    self.values[name] = value
            send(self._value_msg(enc, name))
