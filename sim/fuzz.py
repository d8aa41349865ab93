"""Random and mutated MAVLink 2 datagrams, to fuzz any MAVLink input: the bridge's VehicleLink
and the simulator's vehicles (the test suite sends a sample, ``bench/fuzz.py`` the full count).

Four kinds, in turn: random bytes; a valid frame with bytes flipped (its CRC then fails, so it
tests the parser); a valid frame cut short or two spliced (tests resynchronisation); and a
well-formed frame of a random message type with random field values, CRC valid, often aimed at
the target's system id with a command it knows (tests the handlers behind the parser).
"""

from __future__ import annotations

import random
import struct
from collections.abc import Iterator, Sequence

from acr_flight.dialect import mavlink_module

mav = mavlink_module()

KINDS = ("random_bytes", "mutated", "truncated_or_spliced", "random_fields")
INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}
_SPECIAL_FLOATS = (0.0, -1.0, float("nan"), float("inf"), float("-inf"), 1e38, -1e38)
_MESSAGE_CLASSES = sorted(mav.mavlink_map.values(), key=lambda c: c.id)
_COMMANDS = sorted(v for k, v in vars(mav).items() if k.startswith("MAV_CMD_") and isinstance(v, int))


def _value(rng: random.Random, name: str, ftype: str, target_sysid: int):
    if name == "target_system":
        return rng.choice((0, target_sysid, rng.randrange(256)))
    if name == "command" and rng.random() < 0.7:
        return rng.choice(_COMMANDS)
    if ftype in ("float", "double"):
        return rng.choice(_SPECIAL_FLOATS) if rng.random() < 0.3 else rng.uniform(-1e4, 1e4)
    if ftype == "char":
        return bytes(rng.getrandbits(8) for _ in range(rng.randrange(0, 8)))
    lo, hi = INT_RANGES[ftype]
    return rng.choice((lo, hi, 0, 1)) if rng.random() < 0.3 else rng.randint(lo, hi)


def random_fields_frame(rng: random.Random, enc, target_sysid: int = 1) -> bytes | None:
    """A CRC-valid frame of a random message type with random field values (None if pymavlink
    cannot pack the values drawn, e.g. a string too long for its field)."""
    cls = rng.choice(_MESSAGE_CLASSES)
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    args = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes):
        n = lengths.get(name, 0)
        if n and ftype != "char":
            args.append([_value(rng, name, ftype, target_sysid) for _ in range(n)])
        else:
            args.append(_value(rng, name, ftype, target_sysid))
    try:
        return bytes(cls(*args).pack(enc))
    except (struct.error, TypeError, ValueError, OverflowError):
        return None


def datagrams(
    rng: random.Random, valid: Sequence[bytes], count: int, enc, target_sysid: int = 1
) -> Iterator[tuple[str, bytes]]:
    """``count`` (kind, datagram) pairs, the kinds in turn; ``valid`` are frames to mutate."""
    for n in range(count):
        kind = KINDS[n % len(KINDS)]
        f = bytearray(rng.choice(valid))
        if kind == "random_bytes":
            f = bytearray(rng.getrandbits(8) for _ in range(rng.randrange(1, 280)))
        elif kind == "mutated":
            for _ in range(rng.randrange(1, 6)):
                f[rng.randrange(len(f))] = rng.getrandbits(8)
        elif kind == "truncated_or_spliced":
            f = f[: rng.randrange(1, len(f))]
            if rng.random() < 0.5:
                f += rng.choice(valid)[rng.randrange(0, 10) :]
        else:
            frame = random_fields_frame(rng, enc, target_sysid)
            f = bytearray(frame if frame is not None else rng.choice(valid))
        yield kind, bytes(f)
