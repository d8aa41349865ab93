"""``frames.pack``: the frames it packs itself are pymavlink's, byte for byte, and numbered."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from acr_flight.mavlink import frames
from acr_flight.mavlink.frames import mav
from acr_sim.fuzz import INT_RANGES  # the integer types' ranges, as the fuzzer draws them

_FLOAT32 = st.floats(width=32, allow_nan=False)
_FLOAT64 = st.floats(allow_nan=False)


def _plain_classes() -> list[type]:
    """Every message of the dialect that ``frames.pack`` packs itself: numbers only."""
    return [
        cls
        for cls in mav.mavlink_map.values()
        if not any(cls.array_lengths)
        and b"s" not in bytes(cls.native_format)
        and all(t in INT_RANGES or t in ("float", "double") for t in cls.fieldtypes)
    ]


PLAIN = _plain_classes()


def _value(kind: str):
    if kind == "float":
        return _FLOAT32
    if kind == "double":
        return _FLOAT64
    lo, hi = INT_RANGES[kind]
    return st.one_of(st.just(0), st.integers(lo, hi))  # zeros too: MAVLink 2 truncates them


@st.composite
def _message(draw):
    cls = draw(st.sampled_from(PLAIN))
    return cls(*[draw(_value(kind)) for kind in cls.fieldtypes])


def test_the_fast_path_covers_the_streamed_telemetry():
    names = {cls.msgname for cls in PLAIN}
    assert {"GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE", "HEARTBEAT", "SYS_STATUS"} <= names
    assert len(PLAIN) > 100


@settings(max_examples=600, deadline=None)
@given(msg=_message(), seq=st.integers(0, 255), sysid=st.integers(1, 255), compid=st.integers(0, 255))
def test_a_plain_frame_is_pymavlinks_byte_for_byte_and_advances_the_sequence(msg, seq, sysid, compid):
    ours, theirs = mav.MAVLink(None, sysid, compid), mav.MAVLink(None, sysid, compid)
    ours.seq = theirs.seq = seq
    assert frames.pack(msg, ours) == msg.pack(theirs), msg.msgname
    assert ours.seq == (seq + 1) % 256
    parsed = mav.MAVLink(None).parse_char(frames.pack(msg, ours))
    assert parsed.get_type() == msg.get_type() and parsed.get_seq() == (seq + 1) % 256


@pytest.mark.parametrize("name", ["STATUSTEXT", "BATTERY_STATUS"])
def test_text_arrays_and_signed_frames_are_left_to_pymavlink(name):
    ours, theirs = mav.MAVLink(None, 1, 1), mav.MAVLink(None, 1, 1)
    make = {
        "STATUSTEXT": lambda e: e.statustext_encode(6, b"hello", 0, 0),
        "BATTERY_STATUS": lambda e: e.battery_status_encode(0, 0, 0, 0, [4200] * 10, 0, 0, 0, 50),
    }[name]
    assert frames.pack(make(ours), ours) == make(theirs).pack(theirs)
    signed = frames.encoder(1, 1, bytes(range(32)))
    data = frames.pack(signed.heartbeat_encode(6, 8, 0, 0, 0), signed)
    assert data[2] & mav.MAVLINK_IFLAG_SIGNED and len(data) == 12 + 9 + 13
