"""User allocation, constraints C1-C3: each user to at most one live covering UAV, the highest
resolution first (C2), then the nearest, then the lower index.

The agent-to-user offsets of a state (``UserGeometry``) are computed once and shared with
the observation; what depends only on the users and the non-agents, which stay put within
an episode unless users walk, is ``FixedGeometry``, which the env keeps across steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from acr_flight.model.geometry import squared_norm, uav_major_offsets, uav_major_sq_dist, user_coordinates
from acr_flight.model.params import MdpParams
from acr_flight.model.world import World


@dataclass
class FixedGeometry:
    """What depends only on the users and the non-agents, which stay put within an episode
    unless users walk, so the env keeps it across steps: the users' float32 coordinates
    ``user_x``, ``user_y`` (B, N) and the non-agents' ``non_agent_cover_keys`` (K, B, N)."""

    user_x: np.ndarray
    user_y: np.ndarray
    non_agent_keys: np.ndarray

    def put_rows(self, rows: np.ndarray, fresh: FixedGeometry) -> None:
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
    p: MdpParams,
    agent_xy: np.ndarray,
    non_agent_xy: np.ndarray,
    user_xy: np.ndarray,
    fixed: FixedGeometry | None = None,
) -> UserGeometry:
    """Offsets from every agent to every user, as ``cover_keys`` and ``observe`` use them.

    ``fixed`` may pass ``fixed_geometry(p, non_agent_xy, user_xy)`` when the caller keeps it.
    """
    if fixed is None:
        fixed = fixed_geometry(p, non_agent_xy, user_xy)
    dx, dy = uav_major_offsets(agent_xy, fixed.user_x, fixed.user_y)
    return UserGeometry(dx, dy, squared_norm(dx, dy), fixed)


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
    radius = np.concatenate([p.coverage_radius_m[res_idx], np.full((b, k), p.non_agent_radius_m)], axis=1)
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
    keys = cover_keys(
        uav_major_sq_dist(uav_xy, *user_coordinates(user_xy)),
        uav_radius,
        rank.reshape(uav_q.shape) + 1,
        uav_alive,
        0,
        u,
        len(levels),
    )
    return holder_from_key(keys.max(axis=0), u)


def allocate_fleet(
    p: MdpParams,
    res_idx: np.ndarray,
    agent_alive: np.ndarray,
    non_agent_alive: np.ndarray,
    geometry: UserGeometry,
) -> np.ndarray:
    """``allocate`` for a state whose ``user_geometry`` is known: holder (B, N).

    The non-agents' keys come with the geometry (they neither move nor change resolution);
    a failed non-agent's are masked out here.
    """
    m, k = p.num_agents, p.num_non_agents
    key = cover_keys(
        geometry.d2, p.coverage_radius_m[res_idx], p.resolution_rank[res_idx], agent_alive, 0, m + k, p.num_ranks
    ).max(axis=0)
    if k:
        live = -non_agent_alive.T.astype(np.int32)  # (K, B): every bit set where alive, none where failed
        np.maximum(key, np.bitwise_and(geometry.fixed.non_agent_keys, live[..., None]).max(axis=0), out=key)
    return holder_from_key(key, m + k)


def cover_keys(
    d2: np.ndarray,
    radius: np.ndarray,
    rank: np.ndarray,
    alive: np.ndarray,
    first: int,
    num_uavs: int,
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


def held_counts(holder: np.ndarray, num_uavs: int) -> np.ndarray:
    """Users held by each UAV, (B, U)."""
    b = holder.shape[0]
    flat = (holder + 1) + (num_uavs + 1) * np.arange(b)[:, None]
    return np.bincount(flat.ravel(), minlength=b * (num_uavs + 1)).reshape(b, num_uavs + 1)[:, 1:]


def allocate_world(p: MdpParams, world: World) -> np.ndarray:
    """``allocate_fleet`` of a ``World`` from scratch: holder (B, N)."""
    w = world
    return allocate_fleet(
        p, w.res_idx, w.agent_alive, w.non_agent_alive, user_geometry(p, w.agent_xy, w.non_agent_xy, w.user_xy)
    )
