"""MAVLink telemetry logs (.tlog): the one home of the format, and a flight read back from them.

A .tlog holds every frame that crossed one link, in both directions, each after an 8-byte
big-endian timestamp in microseconds since the Unix epoch: what QGroundControl, MAVProxy,
Mission Planner, pymavlink and the bridge write (the bridge one per vehicle link: ``uav_0.tlog``
... ``non_agent_0.tlog`` in the mission's folder). ``read_flight`` turns one or more into a
``Flight``: each vehicle's fixes on the vehicles' clock, its commanded waypoints, flight modes,
STATUSTEXT messages, battery and failure, the users the ground station briefed and the
leader-link traffic per decision step. ``layout.log_flight`` draws it.

Reading is vectorised: one pass over the records in Python, then per message type one numpy
decode with its CRC checked (pymavlink's message definitions, from the project's dialect, give
the layouts). That is ~1 us per frame against ~20 us for pymavlink's own tlog reader
(bench/tlog_read.py), so a 40-minute flight of seven vehicles (~700,000 frames) reads in under a
second instead of ~15 s, at every mission's end and every replay. A test checks that both readers
give the same frames, field by field.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink import mavutil

from acr_flight import dialect, geo
from acr_flight.config import GeoOrigin

log = logging.getLogger(__name__)
mav = dialect.mavlink_module()

#: A vehicle heard from for the last time this long (vehicle clock) before the logs end, while
#: armed, failed or was lost.
LOST_FOR_GOOD_S = 30.0
#: Above home by more than this, a vehicle is in the air (well over a landed one's altitude noise).
AIRBORNE_M = 2.0
#: A gap between heartbeats this long is reported (only in logs that ran at real time: a
#: lockstep simulator sends HEARTBEAT once per advance).
HEARTBEAT_GAP_S = 3.0
#: A leader-link chunk that took longer than this to arrive came late (the bridge's default
#: leader deadline).
LATE_AFTER_S = 0.5
#: STATUSTEXT severity -> rerun text log level.
SEVERITY_LEVEL = {0: "CRITICAL", 1: "CRITICAL", 2: "CRITICAL", 3: "ERROR", 4: "WARN", 5: "INFO", 6: "INFO", 7: "DEBUG"}
#: The names of the project's vehicles (``uav_0``, ``non_agent_2``): a .tlog so named is that vehicle's.
VEHICLE_NAME = re.compile(r"(uav|non_agent)_(\d+)")
#: An agent's radio-mesh link (``mesh_uav_0.tlog``): the leader link and the briefings as it heard them.
MESH_NAME = re.compile(r"mesh_(uav_\d+)")


# ---------------------------------------------------------------- a mission's logs


def mission_tlogs(out_dir: str | Path) -> list[Path]:
    """A mission folder's vehicle logs in vehicle order: ``uav_0.tlog`` ... then ``non_agent_0.tlog`` ..."""

    def order(p: Path):
        kind, index = VEHICLE_NAME.fullmatch(p.stem).groups()  # type: ignore[union-attr]  # filtered below
        return (kind != "uav", int(index))

    return sorted((p for p in Path(out_dir).glob("*.tlog") if VEHICLE_NAME.fullmatch(p.stem)), key=order)


def read_mission_flight(out_dir: str | Path, cfg) -> Flight | None:
    """The flight in a mission folder's vehicle logs (``mission_tlogs``) and its agents' mesh logs;
    None without any. A log that cannot be read is reported, and the recording goes on without
    the flight layer."""
    paths = mission_tlogs(out_dir)
    if not paths:
        return None
    try:
        return read_flight([*paths, *sorted(Path(out_dir).glob("mesh_uav_*.tlog"))], cfg)
    except TlogError as e:
        log.warning("%s: recording without the flight layer: %s", out_dir, e)
        return None


# ---------------------------------------------------------------- reading frames


class TlogError(ValueError):
    """A file that is not a MAVLink telemetry log, or holds no vehicle."""


@dataclass
class Frames:
    """Every frame of one message type in one file: its fields as arrays, in file order."""

    wall_s: np.ndarray  # the tlog's stamp, Unix seconds
    src_system: np.ndarray
    src_component: np.ndarray
    fields: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.wall_s)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.fields[name]

    def where(self, mask: np.ndarray) -> Frames:
        return Frames(
            self.wall_s[mask],
            self.src_system[mask],
            self.src_component[mask],
            {k: v[mask] for k, v in self.fields.items()},
        )


#: The messages a flight is read from.
MESSAGES = (
    "HEARTBEAT",
    "GLOBAL_POSITION_INT",
    "SYSTEM_TIME",
    "BATTERY_STATUS",
    "SYS_STATUS",
    "STATUSTEXT",
    "COMMAND_INT",
    "COMMAND_LONG",
    "COMMAND_ACK",
    "SET_POSITION_TARGET_GLOBAL_INT",
    "ACR_SIM_TIME",
    "ACR_CAMERA_STATUS",
    "ACR_USER_BRIEFING",
    "ACR_LEADER_EMBEDDING",
)
_NUMPY_CODE = {"b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4", "q": "<i8", "Q": "<u8"}
_NUMPY_CODE.update({"f": "<f4", "d": "<f8"})


def _message_class(name: str):
    return getattr(mav, f"MAVLink_{name.lower()}_message")


def _payload_dtype(cls) -> np.dtype:
    """The wire layout of a message's payload (extensions included) as a numpy record."""
    tokens = re.findall(r"(\d*)([a-zA-Z])", cls.unpacker.format[1:])
    parts: list[tuple] = []
    for name, (count, code) in zip(cls.ordered_fieldnames, tokens):
        n = int(count or 1)
        if code in "sc":
            parts.append((name, f"S{n}"))
        else:
            parts.append((name, _NUMPY_CODE[code], (n,)) if count else (name, _NUMPY_CODE[code]))
    dtype = np.dtype(parts)
    assert dtype.itemsize == cls.unpacker.size, cls
    return dtype


def _record_starts(data: bytes) -> np.ndarray:
    """Where each record (stamp + frame) starts; bytes that start no frame are skipped."""
    starts = []
    i, n = 0, len(data)
    while i + 16 <= n:
        magic = data[i + 8]
        if magic == 0xFD:  # MAVLink 2: 10 header bytes, payload, CRC, a signature if flagged
            end = i + 20 + data[i + 9] + (13 if data[i + 10] & 1 else 0)
        elif magic == 0xFE:  # MAVLink 1: 6 header bytes, payload, CRC
            end = i + 16 + data[i + 9]
        else:
            i += 1
            continue
        if end > n:
            break
        starts.append(i)
        i = end
    return np.asarray(starts, dtype=np.int64)


def _x25(block: np.ndarray, extra: int) -> np.ndarray:
    """MAVLink's CRC-16/MCRF4XX of each row of ``block`` (N, L) followed by the message's CRC extra."""
    crc = np.full(len(block), 0xFFFF, dtype=np.uint16)
    for column in [*block.T, np.full(len(block), extra, dtype=np.uint8)]:
        tmp = (column.astype(np.uint16) ^ (crc & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)).astype(np.uint16)
    return crc


def read_frames(path: str | Path, names=MESSAGES) -> dict[str, Frames]:
    """The frames of ``names`` in one .tlog, decoded, those with a bad CRC left out."""
    data = Path(path).read_bytes()
    starts = _record_starts(data)
    if len(starts) == 0:
        raise TlogError(f"{path}: no MAVLink frames (not a .tlog?)")
    buf = np.frombuffer(data, dtype=np.uint8)
    f = starts + 8  # the frames
    v2 = buf[f] == 0xFD
    plen = buf[f + 1].astype(np.int64)
    hlen = np.where(v2, 10, 6)
    msgid = buf[np.where(v2, f + 7, f + 5)].astype(np.int64)
    msgid[v2] |= buf[f[v2] + 8].astype(np.int64) << 8 | buf[f[v2] + 9].astype(np.int64) << 16
    src_system = buf[np.where(v2, f + 5, f + 3)]
    src_component = buf[np.where(v2, f + 6, f + 4)]
    stamp = np.zeros(len(f), dtype=np.uint64)
    for k in range(8):
        stamp = (stamp << np.uint64(8)) | buf[starts + k].astype(np.uint64)
    wall_s = (stamp & ~np.uint64(3)).astype(np.float64) / 1e6
    out, bad = {}, 0
    for name in names:
        cls = _message_class(name)
        rows = np.flatnonzero(msgid == cls.id)
        keep = np.zeros(len(rows), dtype=bool)
        for covered in np.unique(hlen[rows] - 1 + plen[rows]):  # header after the magic, then payload
            group = rows[hlen[rows] - 1 + plen[rows] == covered]
            block = buf[(f[group] + 1)[:, None] + np.arange(covered)]
            tail = f[group] + 1 + covered
            sent = buf[tail].astype(np.uint16) | buf[tail + 1].astype(np.uint16) << 8
            keep[np.searchsorted(rows, group)] = _x25(block, cls.crc_extra) == sent
        bad += int((~keep).sum())
        rows = rows[keep]
        dtype = _payload_dtype(cls)
        cols = np.arange(dtype.itemsize)
        index = np.minimum((f[rows] + hlen[rows])[:, None] + cols, len(buf) - 1)
        payload = np.where(cols < plen[rows][:, None], buf[index], 0).astype(np.uint8)  # MAVLink 2 trims zeros
        decoded = np.ascontiguousarray(payload).view(dtype).ravel()
        out[name] = Frames(
            wall_s[rows], src_system[rows], src_component[rows], {n: decoded[n] for n in dtype.names or ()}
        )
    if bad:
        log.info("%s: %d frames with a bad CRC left out", path, bad)
    return out


# ---------------------------------------------------------------- a flight


@dataclass
class Clock:
    """One vehicle's clock: its own time stamps (time_boot_ms, sim time) against the tlog's wall
    clock, and the shift onto the flight's shared clock. In lockstep the wall clock runs in bursts
    far from sim time, so times on the replay's timeline come from these samples, never from
    the wall clock itself."""

    wall_s: np.ndarray
    boot_s: np.ndarray  # non-decreasing
    shift_s: float = 0.0

    def nearest(self, wall_s) -> np.ndarray:
        """Shared time of the sample nearest in wall time: for messages the vehicle sent untimed
        (HEARTBEAT, STATUSTEXT, BATTERY_STATUS), in the same burst."""
        w = np.atleast_1d(np.asarray(wall_s, dtype=np.float64))
        i = np.clip(np.searchsorted(self.wall_s, w), 1, len(self.wall_s) - 1) if len(self.wall_s) > 1 else None
        if i is None:
            return np.full(len(w), self.boot_s[0] + self.shift_s)
        take_left = (w - self.wall_s[i - 1]) <= (self.wall_s[i] - w)
        return np.where(take_left, self.boot_s[i - 1], self.boot_s[i]) + self.shift_s

    def heard_by(self, wall_s) -> np.ndarray:
        """Shared time of the latest sample at or before ``wall_s``: what a ground station knew
        when it sent a command."""
        w = np.atleast_1d(np.asarray(wall_s, dtype=np.float64))
        i = np.clip(np.searchsorted(self.wall_s, w, side="right") - 1, 0, len(self.wall_s) - 1)
        return self.boot_s[i] + self.shift_s


@dataclass
class Vehicle:
    """One vehicle as its log tells it, on the flight's shared clock (``t_s``) and in map metres."""

    name: str
    source: str
    sysid: int
    autopilot: int | None
    clock: Clock
    t_s: np.ndarray  # each fix
    wall_s: np.ndarray
    xy_m: np.ndarray  # (n, 2)
    alt_m: np.ndarray  # above home
    battery_t_s: np.ndarray
    battery_pct: np.ndarray
    resolution_t_s: np.ndarray
    resolution_p: np.ndarray
    waypoint_t_s: np.ndarray  # commanded positions (DO_REPOSITION, SET_POSITION_TARGET_GLOBAL_INT)
    waypoint_xy_m: np.ndarray
    waypoint_alt_m: np.ndarray
    modes: list[tuple[float, float, str]] = field(default_factory=list)  # (t_s, wall_s, mode)
    texts: list[tuple[float, float, str, str]] = field(default_factory=list)  # (t_s, wall_s, level, text)
    failure: tuple[float, str] | None = None  # (t_s, why)

    def position_at(self, t_s: float) -> tuple[np.ndarray, float]:
        """The last fix at or before ``t_s``: (x, y), altitude."""
        i = int(np.clip(np.searchsorted(self.t_s, t_s, side="right") - 1, 0, len(self.t_s) - 1))
        return self.xy_m[i], float(self.alt_m[i])


@dataclass
class LinkTraffic:
    """Leader-link chunks (ACR_LEADER_EMBEDDING) per decision step, as the vehicles' logs carry them."""

    step: np.ndarray
    t_s: np.ndarray  # when the step's first chunk went out
    sent: np.ndarray
    received: np.ndarray
    late: np.ndarray
    missing: np.ndarray
    vectors: dict[tuple[int, int], str]  # (step, member) -> its embedding to the leader: received, late or missing


@dataclass
class Flight:
    vehicles: list[Vehicle]
    width_m: float
    height_m: float
    users_xy: np.ndarray | None  # as the ground station last briefed them
    link: LinkTraffic | None
    shared: Clock  # every vehicle's samples: what the ground heard by a wall time

    def sim_time_at(self, wall_s) -> np.ndarray:
        """The vehicles' time heard by a wall time (a bridge's own stamps: decisions, events)."""
        return self.shared.heard_by(wall_s)

    @property
    def end_s(self) -> float:
        return max(float(v.t_s[-1]) for v in self.vehicles)


def read_flight(paths, cfg=None) -> Flight:
    """One or more .tlog files (a vehicle each, or several told apart by system id) -> a ``Flight``.

    Vehicles come in the order of the files, then of system ids; a file named like a vehicle of
    the project (``uav_0.tlog``) is that vehicle, the others take the config's names in order
    (agents, then non-agents) or, without a config, their file's. With ``cfg`` positions are in
    its map frame and the area is its map; without, the area is what the vehicles flew, with a
    margin. A file named like an agent's mesh link (``mesh_uav_0.tlog``) adds the leader-link
    traffic and the briefings that agent heard.
    """
    paths = [Path(p) for p in paths]
    meshes = {m.group(1): read_frames(p) for p in paths if (m := MESH_NAME.fullmatch(p.stem))}
    found = []  # (path, sysid, frames of that file)
    for path in (p for p in paths if not MESH_NAME.fullmatch(p.stem)):
        frames = read_frames(path)
        fixes = frames["GLOBAL_POSITION_INT"]
        sysids = sorted(set(fixes.src_system.tolist()))
        if not sysids:
            raise TlogError(f"{path}: no vehicle positions (GLOBAL_POSITION_INT) in it")
        found += [(path, int(s), frames) for s in sysids]
    if not found:
        raise TlogError("no vehicle logs among the files (mesh_uav_I.tlog files only add to a vehicle's)")
    names = _names(found, cfg)
    if cfg is not None:
        origin, width_m, height_m = cfg.map.origin, cfg.map.width_m, cfg.map.height_m
    else:
        origin, width_m, height_m = _area(found)
    clocks = [_clock(frames, sysid) for _, sysid, frames in found]
    _align(clocks)
    alone = {path: [p for p, _, _ in found].count(path) == 1 for path, _, _ in found}
    vehicles = [
        _vehicle(name, path, sysid, frames, clock, origin, alone[path])
        for name, (path, sysid, frames), clock in zip(names, found, clocks)
    ]
    end_s = max(float(v.t_s[-1]) for v in vehicles)
    for v, (_, _, frames) in zip(vehicles, found):
        _failure(v, frames, end_s)
    shared = _shared_clock(clocks)
    users = _briefed_users([*(f for _, _, f in found), *meshes.values()])
    pairs = [(v, fr) for v, (_, _, fr) in zip(vehicles, found)]
    pairs += [(v, meshes[v.name]) for v in vehicles if v.name in meshes]
    link = _link_traffic(pairs, shared)
    return Flight(vehicles, float(width_m), float(height_m), users, link, shared)


def _names(found, cfg) -> list[str]:
    per_file: dict[Path, int] = {}
    for path, _, _ in found:
        per_file[path] = per_file.get(path, 0) + 1
    names: list[str | None] = []
    for path, _, _ in found:
        own = VEHICLE_NAME.fullmatch(path.stem) and per_file[path] == 1
        names.append(path.stem if own else None)
    if cfg is not None:
        m, k = cfg.fleet.num_agents, cfg.fleet.num_non_agents
        free = [n for n in [f"uav_{i}" for i in range(m)] + [f"non_agent_{j}" for j in range(k)] if n not in names]
        names = [n if n is not None else (free.pop(0) if free else None) for n in names]
    out = []
    for n, (path, sysid, _) in zip(names, found):
        out.append(n or (path.stem if per_file[path] == 1 else f"{path.stem}_sys{sysid}"))
    if len(set(out)) != len(out):
        raise TlogError(f"two logs for one vehicle: {', '.join(sorted({n for n in out if out.count(n) > 1}))}")
    return out


def _area(found, margin_m: float = 100.0):
    """A map for a flight without a config: what was flown, ``margin_m`` around it."""
    lat = np.concatenate(
        [fr["GLOBAL_POSITION_INT"].where(fr["GLOBAL_POSITION_INT"].src_system == s)["lat"] for _, s, fr in found]
    )
    lon = np.concatenate(
        [fr["GLOBAL_POSITION_INT"].where(fr["GLOBAL_POSITION_INT"].src_system == s)["lon"] for _, s, fr in found]
    )
    corner = GeoOrigin(lat_deg=lat.min() / 1e7, lon_deg=lon.min() / 1e7)
    x, y = geo.geodetic_to_map(corner, lat.max() / 1e7, lon.max() / 1e7)
    lat0, lon0 = geo.map_to_geodetic(corner, -margin_m, -margin_m)
    origin = GeoOrigin(lat_deg=float(lat0), lon_deg=float(lon0))
    return origin, float(x) + 2 * margin_m, float(y) + 2 * margin_m


def _clock(frames: dict[str, Frames], sysid: int) -> Clock:
    walls, boots = [], []
    for name, key, scale in (("GLOBAL_POSITION_INT", "time_boot_ms", 1e-3), ("SYSTEM_TIME", "time_boot_ms", 1e-3),
                             ("ACR_SIM_TIME", "time_usec", 1e-6)):  # fmt: skip
        fr = frames[name].where(frames[name].src_system == sysid)
        walls.append(fr.wall_s)
        boots.append(fr[key].astype(np.float64) * scale)
    wall, boot = np.concatenate(walls), np.concatenate(boots)
    order = np.argsort(wall, kind="stable")
    return Clock(wall[order], np.maximum.accumulate(boot[order]))


def _align(clocks: list[Clock]) -> None:
    """Shift each vehicle's clock onto the first's: by the median difference between their samples
    nearest in wall time (0 for vehicles of one simulator, the difference of boot times for real
    autopilots), or by their first samples where they never overlap."""
    ref = clocks[0]
    for c in clocks[1:]:
        overlap = (c.wall_s >= ref.wall_s[0]) & (c.wall_s <= ref.wall_s[-1])
        if overlap.any():
            diff = c.boot_s[overlap] - ref.nearest(c.wall_s[overlap])
        else:
            diff = np.array([(ref.wall_s[0] - ref.boot_s[0]) - (c.wall_s[0] - c.boot_s[0])])
        c.shift_s = -float(np.median(diff))


def _shared_clock(clocks: list[Clock]) -> Clock:
    wall = np.concatenate([c.wall_s for c in clocks])
    shared = np.concatenate([c.boot_s + c.shift_s for c in clocks])
    order = np.argsort(wall, kind="stable")
    return Clock(wall[order], np.maximum.accumulate(shared[order]))


def _to_map(origin, lat_e7, lon_e7) -> np.ndarray:
    x, y = geo.geodetic_to_map(
        origin, np.asarray(lat_e7, dtype=np.float64) / 1e7, np.asarray(lon_e7, dtype=np.float64) / 1e7
    )
    return np.column_stack([x, y])


def _vehicle(name, path, sysid, frames, clock, origin, whole_file: bool) -> Vehicle:
    own = {n: fr.where(fr.src_system == sysid) for n, fr in frames.items()}
    fixes = own["GLOBAL_POSITION_INT"]
    order = np.argsort(fixes.wall_s, kind="stable")
    fixes = fixes.where(order)
    t_s = np.maximum.accumulate(fixes["time_boot_ms"].astype(np.float64) / 1e3) + clock.shift_s
    beats = _autopilot_beats(own)
    battery = own["BATTERY_STATUS"].where(own["BATTERY_STATUS"]["battery_remaining"] >= 0)
    pct_key = "battery_remaining"
    if not len(battery):
        battery = own["SYS_STATUS"].where(own["SYS_STATUS"]["battery_remaining"] >= 0)
    camera = own["ACR_CAMERA_STATUS"]
    v = Vehicle(
        name=name,
        source=path.name if whole_file else f"{path.name} (system {sysid})",
        sysid=sysid,
        autopilot=int(beats["autopilot"][0]) if len(beats) else None,
        clock=clock,
        t_s=t_s,
        wall_s=fixes.wall_s,
        xy_m=_to_map(origin, fixes["lat"], fixes["lon"]),
        alt_m=fixes["relative_alt"].astype(np.float64) / 1e3,
        battery_t_s=clock.nearest(battery.wall_s) if len(battery) else np.zeros(0),
        battery_pct=battery[pct_key].astype(np.float64),
        resolution_t_s=clock.nearest(camera.wall_s) if len(camera) else np.zeros(0),
        resolution_p=camera["resolution_p"].astype(np.float64),
        **_waypoints(frames, sysid, clock, origin, whole_file),
    )
    _modes(v, beats)
    for fr in (own["STATUSTEXT"],):
        for w, sev, text in zip(fr.wall_s, fr["severity"], fr["text"]):
            words = text.split(b"\0", 1)[0].decode("utf-8", "replace")
            v.texts.append((float(clock.nearest(w)[0]), float(w), SEVERITY_LEVEL.get(int(sev), "INFO"), words))
    acks = own["COMMAND_ACK"]
    refused = ~np.isin(acks["result"], [mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_IN_PROGRESS])
    for w, cmd, result in zip(acks.wall_s[refused], acks["command"][refused], acks["result"][refused]):
        text = f"{_enum('MAV_CMD', cmd)} refused ({_enum('MAV_RESULT', result)})"
        v.texts.append((float(clock.nearest(w)[0]), float(w), "WARN", text))
    v.texts.sort()
    return v


def _enum(kind: str, value) -> str:
    entry = mav.enums[kind].get(int(value))
    return entry.name if entry is not None else f"{kind} {int(value)}"


def _waypoints(frames, sysid, clock, origin, whole_file: bool) -> dict:
    """Positions sent to the vehicle: DO_REPOSITION (COMMAND_INT or COMMAND_LONG) and
    SET_POSITION_TARGET_GLOBAL_INT with its position used; repeats (retries) left out."""
    to_me = [sysid, 0] if whole_file else [sysid]
    ci = frames["COMMAND_INT"]
    ci = ci.where(np.isin(ci["target_system"], to_me) & (ci["command"] == mav.MAV_CMD_DO_REPOSITION))
    cl = frames["COMMAND_LONG"]
    cl = cl.where(np.isin(cl["target_system"], to_me) & (cl["command"] == mav.MAV_CMD_DO_REPOSITION))
    sp = frames["SET_POSITION_TARGET_GLOBAL_INT"]
    sp = sp.where(np.isin(sp["target_system"], to_me) & ((sp["type_mask"] & 0b111) == 0))
    walls = [ci.wall_s, cl.wall_s, sp.wall_s]
    lats = [ci["x"].astype(np.float64), cl["param5"] * 1e7, sp["lat_int"].astype(np.float64)]
    lons = [ci["y"].astype(np.float64), cl["param6"] * 1e7, sp["lon_int"].astype(np.float64)]
    alts = [ci["z"].astype(np.float64), cl["param7"].astype(np.float64), sp["alt"].astype(np.float64)]
    wall = np.concatenate(walls)
    order = np.argsort(wall, kind="stable")
    wall, lat, lon, alt = (
        wall[order],
        np.concatenate(lats)[order],
        np.concatenate(lons)[order],
        np.concatenate(alts)[order],
    )
    xy = _to_map(origin, lat, lon) if len(wall) else np.zeros((0, 2))
    new = np.ones(len(wall), dtype=bool)
    new[1:] = np.linalg.norm(np.diff(xy, axis=0), axis=1) > 0.5
    return {
        "waypoint_t_s": clock.heard_by(wall[new]) if new.any() else np.zeros(0),
        "waypoint_xy_m": xy[new],
        "waypoint_alt_m": alt[new],
    }


def _modes(v: Vehicle, beats: Frames) -> None:
    """Flight-mode changes (pymavlink's names for PX4 and ArduPilot modes) and arming, as events."""
    if not len(beats):
        return
    key = np.stack([beats["custom_mode"].astype(np.int64), beats["base_mode"], beats["type"], beats["autopilot"]], 1)
    armed = (beats["base_mode"] & mav.MAV_MODE_FLAG_SAFETY_ARMED) > 0
    change = np.ones(len(beats), dtype=bool)
    change[1:] = (key[1:] != key[:-1]).any(1)
    last_mode, last_armed = None, None
    t_all = v.clock.nearest(beats.wall_s)
    for i in np.flatnonzero(change):
        hb = mav.MAVLink_heartbeat_message(
            int(beats["type"][i]), int(beats["autopilot"][i]), int(beats["base_mode"][i]),
            int(beats["custom_mode"][i]), int(beats["system_status"][i]), 3,
        )  # fmt: skip
        mode = mavutil.mode_string_v10(hb)
        t, w = float(t_all[i]), float(beats.wall_s[i])
        if mode != last_mode:
            v.modes.append((t, w, mode))
            v.texts.append((t, w, "INFO", f"mode {mode}"))
            last_mode = mode
        if bool(armed[i]) != last_armed:
            if last_armed is not None or armed[i]:
                v.texts.append((t, w, "INFO", "armed" if armed[i] else "disarmed"))
            last_armed = bool(armed[i])
    rate = (v.t_s[-1] - v.t_s[0]) / max(v.wall_s[-1] - v.wall_s[0], 1e-9)
    if rate < 1.5:  # a log at real time: gaps between heartbeats mean a link that dropped out
        bt = v.clock.nearest(beats.wall_s)
        for g in np.flatnonzero(np.diff(bt) > HEARTBEAT_GAP_S):
            v.texts.append((float(bt[g] + HEARTBEAT_GAP_S), float(beats.wall_s[g]), "WARN",
                            f"no heartbeat for {bt[g + 1] - bt[g]:.1f} s"))  # fmt: skip


def _autopilot_beats(own: dict[str, Frames]) -> Frames:
    """One system's autopilot's HEARTBEATs (``own``: that system's frames): those of the component
    that sends its positions, not its camera's, which beats disarmed."""
    comp = int(np.bincount(own["GLOBAL_POSITION_INT"].src_component).argmax())
    return own["HEARTBEAT"].where(own["HEARTBEAT"].src_component == comp)


def _failure(v: Vehicle, frames, end_s: float) -> None:
    """A vehicle that declared an emergency or flight termination, or fell silent for good while armed
    or in the air (a vehicle whose motors stop says disarmed in its last heartbeat as it falls)."""
    beats = _autopilot_beats({n: fr.where(fr.src_system == v.sysid) for n, fr in frames.items()})
    bad = np.isin(beats["system_status"], [mav.MAV_STATE_EMERGENCY, mav.MAV_STATE_FLIGHT_TERMINATION])
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        v.failure = (
            float(v.clock.nearest(beats.wall_s[i])[0]),
            f"system status {_enum('MAV_STATE', beats['system_status'][i])}",
        )
        return
    if not len(beats) or end_s - v.t_s[-1] <= LOST_FOR_GOOD_S:
        return
    if beats["base_mode"][-1] & mav.MAV_MODE_FLAG_SAFETY_ARMED:
        v.failure = (float(v.t_s[-1]), f"silent from {v.t_s[-1]:.0f} s on, armed (heartbeat lost)")
    elif v.alt_m[-1] > AIRBORNE_M:
        v.failure = (float(v.t_s[-1]), f"silent from {v.t_s[-1]:.0f} s on, {v.alt_m[-1]:.0f} m up (heartbeat lost)")


def _briefed_users(all_frames) -> np.ndarray | None:
    latest: dict[int, tuple[float, float, float]] = {}
    for frames in all_frames:
        b = frames["ACR_USER_BRIEFING"]
        for w, uid, x, y in zip(b.wall_s, b["user_id"], b["x_m"], b["y_m"]):
            if int(uid) not in latest or latest[int(uid)][0] <= w:
                latest[int(uid)] = (float(w), float(x), float(y))
    if not latest:
        return None
    return np.array([latest[u][1:] for u in sorted(latest)], dtype=np.float64)


def _link_traffic(pairs, shared: Clock) -> LinkTraffic | None:
    """Count the leader-link chunks per step. On the link of agent i, a chunk from sender i was
    sent and any other was received (relayed by the radio); a chunk is late when it arrived more
    than ``LATE_AFTER_S`` after it was sent, missing when it was addressed and never arrived."""
    sent: dict[tuple, tuple[float, int]] = {}
    got: list[tuple[tuple, float]] = []  # (step, kind, sender, chunk) -> (wall, target); received: (key, wall)
    for v, frames in pairs:
        match = VEHICLE_NAME.fullmatch(v.name)
        e = frames["ACR_LEADER_EMBEDDING"]
        if match is None or match.group(1) != "uav" or not len(e):
            continue
        me = int(match.group(2))
        for w, s, kind, sender, chunk, target in zip(
            e.wall_s, e["step"], e["kind"], e["sender"], e["chunk"], e["target_system"]
        ):
            key = (int(s), int(kind), int(sender), int(chunk))
            if sender == me:
                sent.setdefault(key, (float(w), int(target)))
            else:
                got.append((key, float(w)))
    if not sent and not got:
        return None
    steps = sorted({k[0] for k in sent} | {k[0] for k, _ in got})
    row = {s: i for i, s in enumerate(steps)}
    n_sent, n_got, n_late, n_missing = (np.zeros(len(steps), dtype=np.int64) for _ in range(4))
    first_wall = np.full(len(steps), np.inf)
    vectors: dict[tuple[int, int], str] = {}
    to_leader = mav.ACR_EMBEDDING_TO_LEADER
    arrived: set = set()
    for key, w in got:
        n_got[row[key[0]]] += 1
        arrived.add(key)
        late = key in sent and w - sent[key][0] > LATE_AFTER_S
        n_late[row[key[0]]] += late
        if key[1] == to_leader:
            mark = "late" if late else "received"
            if vectors.get((key[0], key[2])) != "late":
                vectors[(key[0], key[2])] = mark
    for key, (w, target) in sent.items():
        i = row[key[0]]
        n_sent[i] += 1
        first_wall[i] = min(first_wall[i], w)
        if target != 0 and key not in arrived:
            n_missing[i] += 1
            if key[1] == to_leader:
                vectors[(key[0], key[2])] = "missing"
    first_wall = np.where(np.isfinite(first_wall), first_wall, shared.wall_s[0])
    return LinkTraffic(
        np.asarray(steps), shared.heard_by(first_wall), n_sent, n_got - n_late, n_late, n_missing, vectors
    )
