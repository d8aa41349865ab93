"""The ACR MDP of section III-B as pure functions of plain arrays.

This is the single home of the paper's model: energy (eqs. 4-5), allocation
(C1-C3), overlap (eq. 11), rewards (eqs. 9, 10, 12, 13) and the observation
s_m = {p_m, e_m, c_m}. The vectorized env calls these on batches of simulated
state; the MAVLink bridge calls the very same functions on a batch of one
built from telemetry. Nothing here knows where the arrays came from.

Every array has a leading batch axis B. Shapes: M agents, K non-agent UAVs,
U = M + K UAVs (agents first), N users, I resolutions.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from types import MappingProxyType

import numpy as np

from acr_flight.config import MissionConfig

#: Bump when the observation's content or order changes; policy files record it.
OBS_LAYOUT_VERSION = 2

NUM_ACTIONS = 10
#: Action ids in the paper's order (design.md section 2).
ACTION_NAMES = ("+x", "-x", "+y", "-y", "+x+y", "+x-y", "-x+y", "-x-y", "res-", "res+")


@dataclass(frozen=True)
class MdpParams:
    """Constants of the model, derived once from a mission config."""

    width_m: float
    height_m: float
    num_agents: int
    num_non_agents: int
    num_users: int
    num_steps: int
    step_s: float
    cruise_speed_mps: float
    resolutions_p: np.ndarray  # (I,)
    resolution_rank: np.ndarray  # (I,) rank of each among all the fleet's resolutions, from 1 (C2)
    non_agent_rank: int
    num_ranks: int  # distinct resolutions in the fleet, agents' and non-agents'
    coverage_radius_m: np.ndarray  # (I,) R(q)
    camera_power_w: np.ndarray  # (I,)
    hover_power_w: float
    cruise_power_w: float
    battery_wh: float
    non_agent_resolution_p: float
    non_agent_radius_m: float
    non_agent_distance_m: float
    non_agent_failure_prob: float
    rho_e1: float
    rho_e2: float
    rho_c: float
    rho_u: float
    overlap_threshold: float
    move_m: np.ndarray = field(repr=False)  # (11, 2) displacement per action, then a dead agent's: none
    res_delta: np.ndarray = field(repr=False)  # (11,) resolution index change per action, then a dead agent's

    @classmethod
    def from_config(cls, cfg: MissionConfig) -> "MdpParams":
        a, b = cfg.actions.alpha_m, cfg.actions.beta_m
        move = np.array(
            [[a, 0], [-a, 0], [0, a], [0, -a], [b, b], [b, -b], [-b, b], [-b, -b], [0, 0], [0, 0], [0, 0]],
            dtype=np.float64,
        )
        res_delta = np.array([0] * 8 + [-1, 1, 0], dtype=np.int64)
        q = np.asarray(cfg.camera.resolutions_p, dtype=np.float64)
        q0, r0 = q[0], cfg.camera.base_radius_m
        na_q = float(cfg.fleet.non_agent_resolution_p)
        levels = np.unique(np.append(q, na_q))
        return cls(
            width_m=cfg.map.width_m,
            height_m=cfg.map.height_m,
            num_agents=cfg.fleet.num_agents,
            num_non_agents=cfg.fleet.num_non_agents,
            num_users=cfg.users.num_users,
            num_steps=cfg.episode.num_steps,
            step_s=cfg.episode.step_s,
            cruise_speed_mps=cfg.fleet.cruise_speed_mps,
            resolutions_p=q,
            resolution_rank=np.searchsorted(levels, q) + 1,
            non_agent_rank=int(np.searchsorted(levels, na_q)) + 1,
            num_ranks=len(levels),
            coverage_radius_m=np.asarray(cfg.coverage_radius_m),
            camera_power_w=np.asarray(cfg.camera_power_w),
            hover_power_w=cfg.energy.hover_power_w,
            cruise_power_w=cfg.energy.cruise_power_w,
            battery_wh=cfg.energy.battery_wh,
            non_agent_resolution_p=na_q,
            non_agent_radius_m=float(r0 * np.sqrt(q0 / na_q)),
            non_agent_distance_m=cfg.fleet.non_agent_distance_m,
            non_agent_failure_prob=cfg.fleet.non_agent_failure_prob,
            rho_e1=cfg.reward.rho_e1,
            rho_e2=cfg.reward.rho_e2,
            rho_c=cfg.reward.rho_c,
            rho_u=cfg.reward.rho_u,
            overlap_threshold=cfg.reward.overlap_threshold,
            move_m=move,
            res_delta=res_delta,
        )

    @property
    def num_resolutions(self) -> int:
        return len(self.resolutions_p)

    @property
    def max_step_energy_wh(self) -> float:
        """e^b of a full-speed step: the scale of the observation's energy term."""
        return max(self.hover_power_w, self.cruise_power_w) * self.step_s / 3600.0

    @cached_property
    def max_camera_energy_wh(self) -> float:
        return float(self.camera_power_w.max()) * self.step_s / 3600.0


def per_agent(x: np.ndarray, m: int) -> np.ndarray:
    """``x`` (...) repeated along a new last axis of the M agents, (..., M), contiguous. Broadcasting
    along so short an axis instead makes numpy run its loop once per world."""
    return np.repeat(x[..., None], m, axis=-1)


def row_sum(x: np.ndarray, dtype=None) -> np.ndarray:
    """``x.sum(-1)`` for arrays with a short last axis (agents, UAVs): numpy's reduction
    runs its loop once per row there, einsum's does not (4x faster for 4 agents)."""
    return np.einsum("...i->...", x, dtype=dtype)


# ---------------------------------------------------------------- actions and energy


def apply_actions(
    p: MdpParams, agent_xy: np.ndarray, res_idx: np.ndarray, alive: np.ndarray, actions: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Move by alpha/beta or change resolution by one level; clipped to the map.

    Returns the new positions (B, M, 2), resolution indices (B, M) and the
    distance flown (B, M). Dead agents stay where they fell.
    """
    row = np.where(alive, actions, NUM_ACTIONS)  # the dead take the tables' last row: stay as they are
    target = np.take(p.move_m, row, axis=0)
    target += agent_xy
    np.clip(target[..., 0], 0.0, p.width_m, out=target[..., 0])  # one call per axis: a (2,) bound would
    np.clip(target[..., 1], 0.0, p.height_m, out=target[..., 1])  # run an inner loop of two per agent
    new_res = np.take(p.res_delta, row)
    new_res += res_idx
    np.clip(new_res, 0, p.num_resolutions - 1, out=new_res)
    step = target - agent_xy
    step *= step
    flown = np.sqrt(step[..., 0] + step[..., 1])
    return target, new_res, flown


def flight_power_w(p: MdpParams, speed_mps: np.ndarray) -> np.ndarray:
    """Propulsion power (the e^b term of eq. 4): the table's hover power at rest, cruise
    power at the cruise speed, linear in between and flat above."""
    frac = np.clip(np.asarray(speed_mps) / p.cruise_speed_mps, 0.0, 1.0)
    return p.hover_power_w + (p.cruise_power_w - p.hover_power_w) * frac


def step_energy_wh(
    p: MdpParams, distance_m: np.ndarray, res_idx: np.ndarray, operating: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Energy of one decision step in Wh: (e^b, e^c), eqs. 4 and 5.

    The step lasts ``step_s`` whatever the distance, flown at distance / step_s.
    e^c = camera power of the current resolution, which scales with R(q).
    """
    hours = p.step_s / 3600.0
    e_b = flight_power_w(p, distance_m / p.step_s) * hours * operating
    e_c = p.camera_power_w[res_idx] * hours * operating
    return e_b, e_c


# ---------------------------------------------------------------- the world's layout


def sample_layout(p: MdpParams, rng: np.random.Generator, batch: int) -> tuple[np.ndarray, np.ndarray]:
    """Users uniform on the map; non-agent UAVs on a ring around the centre, equally
    spaced in angle with a random rotation (design.md section 2).

    Returns user positions (B, N, 2) and non-agent positions (B, K, 2). The
    simulator draws its world with this same function, so a seed means one world.
    """
    scale = np.array([p.width_m, p.height_m])
    users = rng.random((batch, p.num_users, 2)) * scale
    rotation = rng.random((batch, 1)) * 2 * np.pi
    angle = rotation + 2 * np.pi * np.arange(p.num_non_agents) / max(p.num_non_agents, 1)
    ring = p.non_agent_distance_m * np.stack([np.cos(angle), np.sin(angle)], -1)
    non_agents = np.clip(scale / 2 + ring, 0.0, scale)
    return users, non_agents


def draw_failures(p: MdpParams, rng: np.random.Generator, non_agent_alive: np.ndarray) -> np.ndarray:
    """Each live non-agent UAV malfunctions with probability p per step, permanently."""
    return non_agent_alive & (rng.random(non_agent_alive.shape) >= p.non_agent_failure_prob)


# ---------------------------------------------------------------- allocation (C1-C3)


def uav_arrays(
    p: MdpParams,
    agent_xy: np.ndarray,
    res_idx: np.ndarray,
    agent_alive: np.ndarray,
    non_agent_xy: np.ndarray,
    non_agent_alive: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stack agents then non-agents: positions (B,U,2), radius (B,U), resolution (B,U), alive (B,U)."""
    b, k = non_agent_xy.shape[:2]
    xy = np.concatenate([agent_xy, non_agent_xy], axis=1)
    radius = np.concatenate(
        [p.coverage_radius_m[res_idx], np.full((b, k), p.non_agent_radius_m)], axis=1
    )
    q = np.concatenate([p.resolutions_p[res_idx], np.full((b, k), p.non_agent_resolution_p)], axis=1)
    alive = np.concatenate([agent_alive, non_agent_alive], axis=1)
    return xy, radius, q, alive


def allocate(
    uav_xy: np.ndarray,
    uav_radius: np.ndarray,
    uav_q: np.ndarray,
    uav_alive: np.ndarray,
    user_xy: np.ndarray,
) -> np.ndarray:
    """Assign each user to at most one live UAV that covers it (C1-C3).

    Among the covering UAVs the highest resolution wins (C2); ties go to the
    nearest, then to the lower index. Returns ``holder`` (B, N): the UAV index, or -1.
    """
    u = uav_q.shape[1]
    levels, rank = np.unique(uav_q, return_inverse=True)
    keys = cover_keys(uav_major_sq_dist(uav_xy, *user_coordinates(user_xy)), uav_radius, rank.reshape(uav_q.shape) + 1,
                      uav_alive, 0, u, len(levels))
    return holder_from_key(keys.max(axis=0), u)


def allocate_fleet(
    p: MdpParams,
    res_idx: np.ndarray,
    agent_alive: np.ndarray,
    non_agent_alive: np.ndarray,
    geometry: "UserGeometry",
) -> np.ndarray:
    """``allocate`` for a state whose ``user_geometry`` is known: holder (B, N).

    The non-agents' keys come with the geometry (they neither move nor change resolution);
    a failed non-agent's are masked out here.
    """
    m, k = p.num_agents, p.num_non_agents
    key = cover_keys(geometry.d2, p.coverage_radius_m[res_idx], p.resolution_rank[res_idx], agent_alive, 0, m + k,
                     p.num_ranks).max(axis=0)
    if k:
        live = -non_agent_alive.T.astype(np.int32)  # (K, B): every bit set where alive, none where failed
        np.maximum(key, np.bitwise_and(geometry.fixed.non_agent_keys, live[..., None]).max(axis=0), out=key)
    return holder_from_key(key, m + k)


def cover_keys(
    d2: np.ndarray, radius: np.ndarray, rank: np.ndarray, alive: np.ndarray, first: int, num_uavs: int,
    num_ranks: int,
) -> np.ndarray:
    """How well each of UAVs ``first ..`` of a fleet of ``num_uavs`` would hold each user, as int32 keys (Ub, B, N).

    ``d2`` (Ub, B, N) float32, UAV-major as ``uav_major_sq_dist``; ``radius``, ``rank``, ``alive``
    (B, Ub), ``rank`` the resolution's rank among the fleet's ``num_ranks``, from 1. From the
    top the key packs the rank (C2), then the float32 bits of d2 inverted (for d2 >= 0 their
    integer order is the float order: nearest), then the index inverted, so the max over UAVs
    is the holder's key (``holder_from_key``) and keys of separate blocks combine by
    ``np.maximum``. 0 where the UAV does not cover the user (or is dead). To fit 31 bits d2
    loses its lowest bits, as many as the rank and the index take (5 for the paper's fleet):
    squared distances within 2^-18 of each other (~1 mm at 500 m) count as equal, and go to
    the lower index. int32 rather than int64 halves the memory every pass over (U, B, N) moves.
    """
    ib, rb = _index_bits(num_uavs), num_ranks.bit_length()
    r2 = np.square(radius.T, dtype=np.float32) * alive.T
    r2 -= ~alive.T  # -1 for the dead: no d2 is below it
    base = (rank.T.astype(np.int32) << (31 - rb)) - (first + np.arange(d2.shape[0], dtype=np.int32))[:, None]
    key = d2.view(np.int32) >> (ib + rb)
    key <<= ib
    np.subtract(base[..., None], key, out=key)
    key *= d2 <= r2[..., None]
    return key


def _index_bits(num_uavs: int) -> int:
    return max(num_uavs - 1, 1).bit_length()


def non_agent_cover_keys(p: MdpParams, non_agent_d2: np.ndarray) -> np.ndarray:
    """``cover_keys`` of the non-agents (K, B, N) as if all were alive, from their distances (K, B, N) to the users."""
    k, b = non_agent_d2.shape[:2]
    radius, rank = np.full((b, k), p.non_agent_radius_m), np.full((b, k), p.non_agent_rank)
    return cover_keys(non_agent_d2, radius, rank, np.ones((b, k), bool), p.num_agents, p.num_agents + k, p.num_ranks)


def holder_from_key(key: np.ndarray, num_uavs: int) -> np.ndarray:
    """Decode the max over UAVs of ``cover_keys``: the holding UAV's index per user (int64), or -1."""
    holder = np.negative(key)
    holder &= (1 << _index_bits(num_uavs)) - 1
    holder -= key == 0  # nobody covers the user: -1
    return holder.astype(np.int64)  # widened last: the key's int32 passes are the cheaper ones


def pairwise_sq_dist(a_xy: np.ndarray, b_xy: np.ndarray) -> np.ndarray:
    """(B, A, 2), (B, C, 2) -> squared distances (B, A, C), float32 (a view of ``uav_major_sq_dist``'s)."""
    return uav_major_sq_dist(a_xy, *user_coordinates(b_xy)).transpose(1, 0, 2)


def uav_major_offsets(uav_xy: np.ndarray, user_x: np.ndarray, user_y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(B, A, 2) UAVs and the users' coordinates (B, N) float32 -> user minus UAV, dx and dy (A, B, N) float32.

    UAV-major: each UAV's offsets to the users of all worlds are one contiguous (B, N)
    slab. Then only the UAV's own coordinate is broadcast along the users (in (B, A, N) both
    operands would be, at twice the cost), and a reduction over UAVs runs over whole slabs.
    """
    uav_x, uav_y = (np.ascontiguousarray(uav_xy[..., i].T, dtype=np.float32)[..., None] for i in (0, 1))
    return user_x - uav_x, user_y - uav_y


def user_coordinates(user_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(B, N, 2) -> x and y (B, N), contiguous float32, as ``uav_major_offsets`` takes them."""
    return tuple(np.ascontiguousarray(user_xy[..., i], dtype=np.float32) for i in (0, 1))


def uav_major_sq_dist(uav_xy: np.ndarray, user_x: np.ndarray, user_y: np.ndarray) -> np.ndarray:
    """Squared distances (A, B, N) float32, UAV-major, arguments as ``uav_major_offsets``."""
    return _squared_norm(*uav_major_offsets(uav_xy, user_x, user_y))


def _squared_norm(dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    d2 = np.multiply(dx, dx)
    d2 += dy * dy
    return d2


@dataclass
class FixedGeometry:
    """What depends only on the users and the non-agents, which stay put within an episode
    unless users walk, so the env keeps it across steps: the users' float32 coordinates
    ``user_x``, ``user_y`` (B, N) and the non-agents' ``non_agent_cover_keys`` (K, B, N)."""

    user_x: np.ndarray
    user_y: np.ndarray
    non_agent_keys: np.ndarray

    def put_rows(self, rows: np.ndarray, fresh: "FixedGeometry") -> None:
        """Write ``fresh``, the geometry of worlds ``rows``, into those rows."""
        self.user_x[rows], self.user_y[rows] = fresh.user_x, fresh.user_y
        self.non_agent_keys[:, rows] = fresh.non_agent_keys


def fixed_geometry(p: MdpParams, non_agent_xy: np.ndarray, user_xy: np.ndarray) -> FixedGeometry:
    """The ``FixedGeometry`` of worlds with non-agents (B, K, 2) and users (B, N, 2)."""
    user_x, user_y = user_coordinates(user_xy)
    return FixedGeometry(user_x, user_y, non_agent_cover_keys(p, uav_major_sq_dist(non_agent_xy, user_x, user_y)))


@dataclass
class UserGeometry:
    """Agent-to-user offsets of one state, computed once and shared by allocation and observation.

    ``dx``, ``dy`` (M, B, N) float32 are user minus agent, UAV-major (``uav_major_offsets``);
    ``d2`` = dx^2 + dy^2; ``fixed`` is the state's ``fixed_geometry``.
    """

    dx: np.ndarray
    dy: np.ndarray
    d2: np.ndarray
    fixed: FixedGeometry


def user_geometry(
    p: MdpParams, agent_xy: np.ndarray, non_agent_xy: np.ndarray, user_xy: np.ndarray,
    fixed: FixedGeometry | None = None,
) -> UserGeometry:
    """Offsets from every agent to every user, as ``cover_keys`` and ``observe`` use them.

    ``fixed`` may pass ``fixed_geometry(p, non_agent_xy, user_xy)`` when the caller keeps it.
    """
    if fixed is None:
        fixed = fixed_geometry(p, non_agent_xy, user_xy)
    dx, dy = uav_major_offsets(agent_xy, fixed.user_x, fixed.user_y)
    return UserGeometry(dx, dy, _squared_norm(dx, dy), fixed)


def held_counts(holder: np.ndarray, num_uavs: int) -> np.ndarray:
    """Users held by each UAV, (B, U)."""
    b = holder.shape[0]
    flat = (holder + 1) + (num_uavs + 1) * np.arange(b)[:, None]
    return np.bincount(flat.ravel(), minlength=b * (num_uavs + 1)).reshape(b, num_uavs + 1)[:, 1:]


# ---------------------------------------------------------------- overlap (eq. 11)


def _edge_lengths(along: np.ndarray, across: np.ndarray, r: np.ndarray, at, length) -> list[np.ndarray]:
    """Lengths of the map edge {across = at, 0 <= along <= length} inside >= 1 and >= 2 circles (B,),
    for circles (M, B).

    Each circle cuts the edge in one chord [lo, hi]. Walking along the edge, the count of chords
    rises at each lo and falls at each hi, so the length covered >= k is the sum over these end
    points of ``along`` times (whether the count just before reaches k - whether the count just
    after does). Ordered by value, ties by slot, the count just after an end point is the number
    of lo minus the number of hi at or before it: one comparison of all pairs, no sort. Tied end
    points share their value, so their order among themselves does not change the sum.
    """
    m = r.shape[0]
    half = np.sqrt(np.maximum(r * r - (at - across) ** 2, 0))  # 0 where the circle does not reach the edge
    ends = np.concatenate([along - half, along + half])  # (2M, B): the lo, then the hi
    np.clip(ends, 0, length, out=ends)
    slot_bits = (2 * m - 1).bit_length()
    key = np.multiply(ends, 2 ** (30 - slot_bits) / length).astype(np.int32)  # to ~1e-7 of the edge
    key <<= slot_bits
    key |= np.arange(2 * m, dtype=np.int32)[:, None]
    upto = (key[:, None] <= key[None]).view(np.int8)  # (2M, 2M, B): end point e' at or before e
    cnt = np.int8 if m < 127 else np.int16
    after = upto[:m].sum(0, dtype=cnt)
    after -= upto[m:].sum(0, dtype=cnt)
    before = after - np.repeat(np.array([1, -1], cnt), m)[:, None]
    return [(ends * ((before >= k).view(np.int8) - (after >= k).view(np.int8))).sum(0) for k in (1, 2)]


def overlap_fraction(
    p: MdpParams, xy: np.ndarray, radius: np.ndarray, alive: np.ndarray
) -> np.ndarray:
    """omega = 1 - area(covered by exactly one agent) / area(union), clipped to the map (eq. 11).

    Exact, by Green's theorem: the area of {covered by >= k circles} inside the
    map is the integral of x dy along its boundary, which is made of the arcs of
    circle m lying inside exactly k-1 other circles, and of the map's edges where
    the count reaches k (with the origin at the south-west corner only the east
    edge, x = w, contributes). Each circle is cut at its crossings
    with the others and with the nearer map lines, and each piece's count of other
    circles is a running sum over the sorted cuts. Arrays are laid out batch last,
    so every operation runs over B contiguous values. Worlds where no two
    live circles overlap have nothing covered twice, so omega = 0 there without
    the arcs. Returns (B,) float32; 0 where no live agent covers anything.
    """
    f = np.float32
    cx = np.ascontiguousarray(xy[..., 0].T, dtype=f)  # (M, B)
    cy = np.ascontiguousarray(xy[..., 1].T, dtype=f)
    r = np.ascontiguousarray((radius * alive).T, dtype=f)
    i, j = _pairs(cx.shape[0])
    gap_x, gap_y, reach = cx[i] - cx[j], cy[i] - cy[j], r[i] + r[j]
    overlaps = ((gap_x * gap_x + gap_y * gap_y < reach * reach) & (r[i] > 0) & (r[j] > 0)).any(0)
    if overlaps.all():
        return _overlap_exact(f(p.width_m), f(p.height_m), cx, cy, r)
    omega = np.zeros(cx.shape[1], f)
    rows = np.flatnonzero(overlaps)
    if rows.size:  # take, not cx[:, rows], which would come back column-major
        omega[rows] = _overlap_exact(f(p.width_m), f(p.height_m), *(v.take(rows, 1) for v in (cx, cy, r)))
    return omega


def _overlap_exact(w, h, cx: np.ndarray, cy: np.ndarray, r: np.ndarray) -> np.ndarray:
    """omega of ``overlap_fraction`` by Green's theorem, for circles (M, B) float32, batch last.

    Circle m's boundary is cut by the arcs where it lies inside another circle (weight 1)
    and beyond a map line (weight 4), each an angle centre +- a half-width. Every arc adds
    its weight at its start and removes it at its end, so the count of the piece just
    before a cut point is the count at angle 0 plus the weights of the cut points before
    it. Pieces with count 0 bound {covered by >= 1}, count 1 {covered by >= 2}; any piece
    beyond the map counts >= 4. Per-pair arrays are (M-1, M, B), cut points (C, M, B).
    """
    f = np.float32
    m, bsz = cx.shape
    j = m - 1
    a = j + 2  # arcs per circle: one per other circle, then the vertical and the horizontal map line
    two_pi, pi = f(2 * np.pi), f(np.pi)
    idx = _others_index(m).T  # (M-1, M)
    dx, dy, ro = cx[idx] - cx, cy[idx] - cy, r[idx]  # from circle m to its j-th other circle
    d2 = dx * dx + dy * dy
    d = np.sqrt(d2)
    live = (r > 0) & (ro > 0)
    # Circles within 1 cm of touching (outside or inside) are taken to touch exactly: the
    # area this moves is negligible, and no arc comes within rounding of the whole circle,
    # where its two ends could meet and turn it into an empty arc.
    eps = f(0.01)
    crosses = live & (d > np.abs(r - ro) + eps) & (d < r + ro - eps)
    coincident = d + np.abs(r - ro) <= eps  # each inside the other: the lower index covers
    lower = (idx < np.arange(m))[..., None]
    contained = live & ~crosses & ((coincident & lower) | (~coincident & (d <= ro - r + eps)))
    centre, half = np.empty((2, a, m, bsz), f)
    # Circle m's points at phi +- gamma lie on the other circle (law of cosines). Where
    # the circles do not cross, cos gamma is made 1: the arc has no width, and where it lies
    # does not matter. (Selections here are arithmetic with the masks: np.where branches on
    # every element, and on masks this random it runs ~20x slower.)
    cos_gamma = (d2 + r * r - ro * ro) / (2 * r * d + ~crosses)
    cos_gamma *= crosses
    cos_gamma += ~crosses
    np.arccos(np.clip(cos_gamma, -1, 1, out=cos_gamma), out=half[:j])
    np.arctan2(dy, dx, out=centre[:j])
    centre[:j] += two_pi * (centre[:j] < 0)  # into [0, 2 pi) like the lines': starts in [-pi, 2 pi), ends in [0, 3 pi)
    # Beyond the nearer vertical and horizontal map lines (R < half the map, so a circle
    # meets at most one of each pair): arcs round 0 or pi, and pi/2 or 3 pi/2.
    c, size = np.stack([cx, cy]), np.array([w, h], f)[:, None, None]  # the vertical line, then the horizontal
    upper = c >= size / 2  # the east or north line is the nearer
    ratio = np.minimum(c, size - c)
    ratio /= np.maximum(r, f(1e-30))  # a dead circle (r = 0): clipped to 1 below, an arc of no width
    np.arccos(np.clip(ratio, 0, 1, out=ratio), out=half[j:])
    np.multiply(upper, np.array([0, pi / 2], f)[:, None, None], out=centre[j:])  # east 0, north pi / 2,
    centre[j:] += ~upper * np.array([pi, 3 * pi / 2], f)[:, None, None]  # else west pi, south 3 pi / 2
    weight = np.array([1] * j + [4, 4], np.int8)
    t = np.empty((2 * a, m, bsz), f)  # starts, then ends
    np.subtract(centre, half, out=t[:a])
    np.add(centre, half, out=t[a:])
    t[:a] += two_pi * (t[:a] < 0)  # into [0, 2 pi), with -0.0 made +0.0
    t[a:] -= two_pi * (t[a:] >= two_pi)
    through_0 = t[:a] > t[a:]  # the arc runs from its start over 2 pi = 0 to its end
    # A piece's count is at most M - 1 (each other circle once, by its arc or by containing it) + 8
    # (both lines). Only counts 0 and 1 are asked for, so int8's wrap-around is harmless until a
    # count can reach 256, past 248 circles.
    cnt = np.int8 if m + 7 < 256 else np.int16
    count0 = (through_0.view(np.int8) * weight[:, None, None]).sum(0, dtype=cnt)
    count0 += contained.view(np.int8).sum(0, dtype=cnt)
    # Order the cut points by angle, then slot: an int32 key of the angle quantized to
    # ~1e-7 rad (finer than float32 holds it near 2 pi) with the slot in the low bits.
    # Pieces between points of equal key have no length, so any strict order among them
    # gives the same area.
    slot_bits = (2 * a - 1).bit_length()
    key = np.multiply(t, f(2 ** (30 - slot_bits) / (2 * np.pi))).astype(np.int32)
    key <<= slot_bits
    key |= np.arange(2 * a, dtype=np.int32)[:, None, None]
    earlier = (key[:, None] < key[None]).view(np.int8)  # (C, C, M, B): cut c' comes before cut c
    before = earlier[:j].sum(0, dtype=cnt)  # count just before each cut
    before -= earlier[a:a + j].sum(0, dtype=cnt)
    lines = earlier[j:a].sum(0, dtype=cnt)
    lines -= earlier[a + j:].sum(0, dtype=cnt)
    lines *= 4  # not <<= 2: numpy shifts int8 without SIMD, ~15x slower than a multiply
    before += lines
    before += count0
    after = before + np.concatenate([weight, -weight])[:, None, None]
    # Area = integral of x dy round the boundary. On circle m, x = cx + r cos(t) and
    # dy = r cos(t) dt, so G(t) = r cx sin t + r^2 / 2 (t + sin t cos t) is its integral from 0.
    # Over the pieces in order that is the sum over cut points of G(t) times (whether the piece
    # before it counts - whether the piece after it does), plus pi r^2 = G(2 pi) if the piece
    # through angle 0 counts.
    sin_t = np.sin(t)
    g = sin_t * np.cos(t)
    g += t
    g *= 0.5 * r
    g += cx * sin_t
    g *= r
    whole = pi * r * r
    # Along the map's edges only x = w adds to the integral (dy = 0 on the top and bottom,
    # x = 0 on the left), by w times the length of it covered.
    right = _edge_lengths(cy, cx, r, w, h)
    area_ge = []
    for k in (1, 2):
        ends = (before == k - 1).view(np.int8) - (after == k - 1).view(np.int8)
        area_ge.append((g * ends).sum((0, 1)) + (whole * (count0 == k - 1)).sum(0) + w * right[k - 1])
    union, exactly_one = area_ge[0], area_ge[0] - area_ge[1]
    ok = union > 1e-6
    return (np.clip(1 - exactly_one / (union + ~ok), 0, 1) * ok).astype(f)


# ---------------------------------------------------------------- rewards (eqs. 9, 10, 12, 13)


@dataclass
class Rewards:
    energy: np.ndarray  # r^e (B, M), eq. 9
    surveillance: np.ndarray  # r^c (B, M), eq. 10
    utilization: np.ndarray  # r^u (B,), eq. 12, shared by the agents
    total: np.ndarray  # (B, M), eq. 13


def rewards(
    p: MdpParams,
    e_b: np.ndarray,
    e_c: np.ndarray,
    operating: np.ndarray,
    agent_q: np.ndarray,
    agent_held: np.ndarray,
    omega: np.ndarray,
) -> Rewards:
    """Per-agent rewards as design.md reads eqs. 9-13 (the paper's labels swapped).

    ``operating`` marks agents that flew this step; only they are rewarded.
    ``agent_held`` is users held per agent (B, M).
    """
    r_e = -p.rho_e1 * (e_b + e_c) - p.rho_e2 * operating
    r_c = p.rho_c * np.log(agent_q) * agent_held
    r_u = p.rho_u * row_sum(agent_held) / p.num_users * (omega < p.overlap_threshold)
    total = r_e + r_c
    total += per_agent(r_u, r_e.shape[1])
    total *= operating
    return Rewards(r_e * operating, r_c * operating, r_u, total)


# ---------------------------------------------------------------- one step's outcome


@dataclass
class StepOutcome:
    """What a decision step achieved: the allocation, overlap and rewards it earned."""

    holder: np.ndarray  # (B, N) UAV index or -1
    users_per_uav: np.ndarray  # (B, U), agents first
    omega: np.ndarray  # (B,)
    rewards: Rewards
    support_rate: np.ndarray  # (B,) users held by any live UAV / N
    resolution_p: np.ndarray  # (B, M) agents' resolutions


def score_step(
    p: MdpParams,
    agent_xy: np.ndarray,
    res_idx: np.ndarray,
    agent_alive: np.ndarray,
    operating: np.ndarray,
    e_b: np.ndarray,
    e_c: np.ndarray,
    non_agent_xy: np.ndarray,
    non_agent_alive: np.ndarray,
    user_xy: np.ndarray,
    geometry: UserGeometry | None = None,
) -> StepOutcome:
    """Allocate (C1-C3), measure overlap (eq. 11) and reward (eqs. 9-13) a world after its move.

    The env calls this on simulated state, the bridge on state heard over MAVLink.
    ``operating`` marks the agents that flew the step (alive at its start).
    ``geometry`` may pass ``user_geometry`` of this state, which ``observe`` then reuses.
    """
    m = p.num_agents
    radius, q = p.coverage_radius_m[res_idx], p.resolutions_p[res_idx]  # the agents'
    if geometry is None:
        geometry = user_geometry(p, agent_xy, non_agent_xy, user_xy)
    holder = allocate_fleet(p, res_idx, agent_alive, non_agent_alive, geometry)
    counts = held_counts(holder, m + p.num_non_agents)
    omega = overlap_fraction(p, agent_xy, radius, agent_alive)
    rew = rewards(p, e_b, e_c, operating, q, counts[:, :m], omega)
    return StepOutcome(holder, counts, omega, rew, row_sum(counts) / p.num_users, q)


# ---------------------------------------------------------------- observation s_m = {p_m, e_m, c_m}


def obs_layout(p: MdpParams) -> list[tuple[str, int]]:
    """The observation's blocks in order, with their widths: see ``_obs_layout``."""
    return list(_obs_layout(p.num_agents, p.num_users, p.num_non_agents, p.num_resolutions))


@lru_cache(maxsize=None)
def _obs_layout(m: int, n: int, k: int, i: int) -> tuple[tuple[str, int], ...]:
    """The observation's blocks in order, with their widths. The one description of the layout.

    Per-entity features are stored feature-major (all users' dx, then all their dy, ...):
    the same values as entity-major, but each block is one contiguous run per agent, which
    is what lets ``observe`` write it in one pass. All features lie in [-1, 1]: positions /
    map size, distances / map diagonal, energies / their per-step maximum, battery /
    capacity, radius / R(q_0), steps taken / T.
    """
    j = m - 1
    return (
        ("own_position", 2),  # p(b_m) / map size
        ("own_energy", 3),  # e^b, e^c of the last step, battery fraction
        ("own_radius", 1),  # R^C_m / R(q_0)
        ("own_resolution_onehot", i),  # q(b_m)
        ("elapsed", 1),  # t / T: with the battery, what the rest of the episode can afford
        ("own_index_onehot", m),  # which UAV this is: lets shared parameters split the map
        ("agents_dx", j), ("agents_dy", j), ("agents_distance", j), ("agents_alive", j),  # the other agents
        ("users_dx", n), ("users_dy", n), ("users_distance", n),
        ("users_held_by_me", n),  # c_mn
        ("users_held_by_other", n),  # held by another UAV (agent or non-agent)
        ("non_agents_dx", k), ("non_agents_dy", k), ("non_agents_distance", k), ("non_agents_alive", k),
    )


def obs_slices(p: MdpParams) -> Mapping[str, slice]:
    """Where each block of ``obs_layout`` lies in the observation vector (built once per shape)."""
    return _obs_slices(p.num_agents, p.num_users, p.num_non_agents, p.num_resolutions)


@lru_cache(maxsize=None)
def _obs_slices(m: int, n: int, k: int, i: int) -> Mapping[str, slice]:
    layout = _obs_layout(m, n, k, i)
    ends = np.cumsum([w for _, w in layout])
    return MappingProxyType({name: slice(int(e - w), int(e)) for (name, w), e in zip(layout, ends)})


def obs_dim(p: MdpParams) -> int:
    return sum(w for _, w in obs_layout(p))


@lru_cache(maxsize=None)
def _others_index(m: int) -> np.ndarray:
    """(M, M-1) indices of the other agents, in index order (read-only, built once per M)."""
    others = np.array([[j for j in range(m) if j != i] for i in range(m)], dtype=np.int64).reshape(m, m - 1)
    others.flags.writeable = False
    return others


@lru_cache(maxsize=None)
def _pairs(m: int) -> tuple[np.ndarray, np.ndarray]:
    """Each unordered pair of M agents once, as index arrays (i < j) (read-only, built once per M)."""
    pairs = np.triu_indices(m, 1)
    for index in pairs:
        index.flags.writeable = False
    return pairs


def observe(
    p: MdpParams,
    t: np.ndarray,
    agent_xy: np.ndarray,
    res_idx: np.ndarray,
    agent_alive: np.ndarray,
    battery_wh: np.ndarray,
    e_b: np.ndarray,
    e_c: np.ndarray,
    non_agent_xy: np.ndarray,
    non_agent_alive: np.ndarray,
    user_xy: np.ndarray,
    holder: np.ndarray,
    geometry: UserGeometry | None = None,
) -> np.ndarray:
    """Build every agent's observation (B, M, D), float32, in the layout of ``obs_layout``.

    ``t`` (B,) is the number of steps taken so far (0 at the episode's start). Dead or
    failed entities are masked: their relative terms are zero and their alive bit is 0;
    a dead agent's whole observation is zero. ``geometry`` may pass ``user_geometry`` of
    this state. Every block is written into the observation exactly once.
    """
    bsz, m = agent_alive.shape
    k = non_agent_xy.shape[1]
    f = np.float32
    inv_w, inv_h = f(1.0 / p.width_m), f(1.0 / p.height_m)
    inv_diag = f(1.0 / np.hypot(p.width_m, p.height_m))
    at = obs_slices(p)
    obs = np.empty((bsz, m, max(s.stop for s in at.values())), dtype=f)  # obs_dim, from the same layout
    ax, ay = agent_xy[..., 0].astype(f), agent_xy[..., 1].astype(f)

    # The short blocks are assembled feature by feature as (F, B, M) stacks, whose rows are
    # contiguous, and each is copied in with one transposing copy: writing runs of a few
    # floats per agent straight into the observation is several times slower.
    own = np.empty((at["own_index_onehot"].stop, bsz, m), f)
    o = at["own_energy"].start
    np.multiply(ax, inv_w, out=own[0])
    np.multiply(ay, inv_h, out=own[1])
    np.divide(e_b, p.max_step_energy_wh, out=own[o])
    np.divide(e_c, p.max_camera_energy_wh, out=own[o + 1])
    np.divide(battery_wh, p.battery_wh, out=own[o + 2])
    own[at["own_radius"].start] = (p.coverage_radius_m / p.coverage_radius_m[0])[res_idx]
    own[at["own_resolution_onehot"]] = res_idx == np.arange(p.num_resolutions)[:, None, None]
    own[at["elapsed"].start] = per_agent(np.asarray(t, dtype=f) / f(p.num_steps), m)
    index_onehot = own[at["own_index_onehot"]]  # (M, B, M): row i is 1 for agent i
    index_onehot[...] = 0
    index_onehot[np.arange(m), :, np.arange(m)] = 1
    obs[..., : len(own)] = own.transpose(1, 2, 0)

    def entities(name, dx, dy, alive):
        """Other agents or non-agents, (J, B, M) each: dx / w, dy / h, distance / diagonal and
        the alive bit, the relative terms zeroed where ``alive`` is False."""
        block = np.empty((4,) + dx.shape, f)
        np.multiply(dx, inv_w, out=block[0])
        np.multiply(dy, inv_h, out=block[1])
        d2 = dx * dx
        d2 += dy * dy
        np.sqrt(d2, out=block[2])
        block[2] *= inv_diag
        block[3] = alive
        block[:3] *= block[3]
        obs[..., at[name + "_dx"].start: at[name + "_alive"].stop] = block.reshape(-1, bsz, m).transpose(1, 2, 0)

    if m > 1:
        others = _others_index(m).T  # (M-1, M)
        dx, dy = ax[:, others].transpose(1, 0, 2) - ax, ay[:, others].transpose(1, 0, 2) - ay
        entities("agents", dx, dy, agent_alive[:, others].transpose(1, 0, 2))
    if geometry is None:
        geometry = user_geometry(p, agent_xy, non_agent_xy, user_xy)
    g = geometry
    # The users' blocks are written through an (M, B, D) view, in the geometry's UAV-major
    # order: numpy then walks the sources in order (presented batch-first it jumps between
    # agents' slabs, at twice the cost).
    by_agent = obs.transpose(1, 0, 2)
    np.multiply(g.dx, inv_w, out=by_agent[..., at["users_dx"]])
    np.multiply(g.dy, inv_h, out=by_agent[..., at["users_dy"]])
    np.multiply(np.sqrt(g.d2), inv_diag, out=by_agent[..., at["users_distance"]])
    small = np.min_scalar_type(-(m + k))  # the smallest integer type holding -1 .. U - 1: int8 up to 128 UAVs
    mine = holder.astype(small) == np.arange(m, dtype=small)[:, None, None]  # (M, B, N)
    # Flags are cast from int8 views: numpy casts int8 to float into a strided target ~1.5x
    # faster than bool. Held by another = held by someone, and not by me.
    by_agent[..., at["users_held_by_me"]] = mine.view(np.int8)
    by_agent[..., at["users_held_by_other"]] = ((holder >= 0) ^ mine).view(np.int8)
    if k:
        nx, ny = (per_agent(non_agent_xy[..., i].T.astype(f), m) for i in (0, 1))  # (K, B, M)
        entities("non_agents", nx - ax, ny - ay, per_agent(non_agent_alive.T, m))
    obs[~agent_alive] = 0.0
    return obs
