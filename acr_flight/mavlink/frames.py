"""MAVLink 2 frames in and out: one encoder per component, and one robust parse per datagram.

A datagram is parsed by a fresh pymavlink parser, so that a truncated or garbled frame can never
swallow the next one; the parsers of one link share its signing state, whose per-stream
timestamps catch replays across datagrams.
"""

from __future__ import annotations

import struct
from collections import Counter
from dataclasses import dataclass, field

from acr_flight.dialect import mavlink_module
from acr_flight.mavlink.signing import sign_outgoing

mav = mavlink_module()


def encoder(sysid: int, compid: int, secret: bytes | None = None, link_id: int = 0, file=None):
    """A pymavlink encoder for one component (its own sequence numbers), signing with ``secret``
    if given; ``file``: where ``send`` writes (None: frames are packed and sent by the caller)."""
    enc = mav.MAVLink(file, srcSystem=sysid, srcComponent=compid)
    sign_outgoing(enc.signing, secret, link_id)
    return enc


_HEADER = struct.Struct("<BBBBBBBHB")  # MAVLink 2: magic, length, flags, seq, system, component, id
_CRC = struct.Struct("<H")
_plain: dict[type, bool] = {}


def pack(msg, enc) -> bytes:
    """``msg`` as one frame from ``enc``'s component, advancing its sequence number as
    ``MAVLink.send`` does: every MAVLink sender numbers its frames, and clients count the gaps
    as lost frames.

    An unsigned frame of a message made of numbers only (no arrays, no text: the telemetry a
    vehicle streams) is packed here, byte for byte as pymavlink would, at a fraction of its cost:
    the simulator packs tens of thousands a second. Anything else is pymavlink's."""
    cls = type(msg)
    plain = _plain.get(cls)
    if plain is None:
        plain = _plain[cls] = not any(msg.array_lengths) and b"s" not in bytes(msg.native_format)
    if plain and not enc.signing.sign_outgoing:
        payload = msg.unpacker.pack(*[getattr(msg, name) for name in msg.ordered_fieldnames])
        payload = payload.rstrip(b"\0") or b"\0"  # MAVLink 2 drops trailing zeros, keeping one byte
        mid, seq = msg.get_msgId(), enc.seq  # not msg.id: some messages have a field of that name
        header = _HEADER.pack(0xFD, len(payload), 0, 0, seq, enc.srcSystem, enc.srcComponent, mid & 0xFFFF, mid >> 16)
        crc = mav.x25crc(header[1:] + payload + bytes((msg.crc_extra,))).crc
        data = header + payload + _CRC.pack(crc)
    else:
        data = msg.pack(enc)
    enc.seq = (enc.seq + 1) % 256
    return data


@dataclass
class Parsed:
    """What one datagram held: its messages, and what was dropped and why."""

    messages: list = field(default_factory=list)
    rejected: Counter[str] = field(default_factory=Counter)  # "signature", "unsigned", "malformed"


def parse_datagram(data: bytes, signing) -> Parsed:
    """The messages of one datagram; never raises. ``signing``: the link's shared
    ``MAVLinkSigning`` (a secret key set: unsigned frames, bad signatures and replays are dropped)."""
    rx = mav.MAVLink(None)
    rx.robust_parsing = True  # garbage and bad signatures come back as BAD_DATA, not exceptions
    rx.signing = signing
    out = Parsed()
    try:
        msgs = rx.parse_buffer(data) or []
    except Exception:  # pymavlink raises more than MAVError on some garbage (struct, index errors)
        out.rejected["malformed"] += 1
        return out
    for m in msgs:
        if m.get_type() != "BAD_DATA":
            out.messages.append(m)
        elif m.reason == "Invalid signature":
            d = m.data
            signed = len(d) > 2 and d[0] == mav.PROTOCOL_MARKER_V2 and d[2] & mav.MAVLINK_IFLAG_SIGNED
            out.rejected["signature" if signed else "unsigned"] += 1
        else:
            out.rejected["malformed"] += 1
    return out
