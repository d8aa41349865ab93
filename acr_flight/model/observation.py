"""The observation s_m = {p_m, e_m, c_m} of section III-B, its versioned layout, and ``observe``."""

from __future__ import annotations

from collections.abc import Mapping
from functools import cache, lru_cache
from types import MappingProxyType

import numpy as np

from acr_flight.model.allocation import UserGeometry, user_geometry
from acr_flight.model.geometry import others_index
from acr_flight.model.params import MdpParams, per_agent
from acr_flight.model.world import World

#: Bump when the observation's content or order changes; policy files record it.
OBS_LAYOUT_VERSION = 4


def obs_layout(p: MdpParams) -> list[tuple[str, int]]:
    """The observation's blocks in order, with their widths: see ``_obs_layout``."""
    return list(_obs_layout(p.num_agents, p.num_users, p.num_non_agents, p.num_resolutions, p.coverage_grid_cells))


@cache
def _obs_layout(m: int, n: int, k: int, i: int, g: int = 0) -> tuple[tuple[str, int], ...]:
    """The observation's blocks in order, with their widths. The one description of the layout.

    Per-entity features are stored feature-major (all users' dx, then all their dy, ...):
    the same values as entity-major, but each block is one contiguous run per agent, which
    is what lets ``observe`` write it in one pass. Each agent sees the users nearest first
    (version 4): s_m holds them as a set, and a canonical order lets the shared dense layers
    read "the k-th nearest user" in one place instead of learning one function 25 times over.
    All features lie in [-1, 1]: positions /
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
        ("agents_dx", j),
        ("agents_dy", j),
        ("agents_distance", j),
        ("agents_alive", j),  # the other agents
        ("users_dx", n),  # the users nearest first, per agent (version 4)
        ("users_dy", n),
        ("users_distance", n),
        ("users_held_by_me", n),  # c_mn; who else holds a user is not in s_m (version 3)
        ("non_agents_dx", k),
        ("non_agents_dy", k),
        ("non_agents_distance", k),
        ("non_agents_alive", k),
        *((("own_coverage_grid", g * g),) if g else ()),  # Lambda_m on a G x G grid, row-major from the SW
    )


def obs_slices(p: MdpParams) -> Mapping[str, slice]:
    """Where each block of ``obs_layout`` lies in the observation vector (built once per shape)."""
    return _obs_slices(p.num_agents, p.num_users, p.num_non_agents, p.num_resolutions, p.coverage_grid_cells)


@cache
def _obs_slices(m: int, n: int, k: int, i: int, g: int = 0) -> Mapping[str, slice]:
    layout = _obs_layout(m, n, k, i, g)
    ends = np.cumsum([w for _, w in layout])
    return MappingProxyType({name: slice(int(e - w), int(e)) for (name, w), e in zip(layout, ends)})


def obs_dim(p: MdpParams) -> int:
    return sum(w for _, w in obs_layout(p))


def observe(p: MdpParams, world: World, geometry: UserGeometry | None = None) -> np.ndarray:
    """Build every agent's observation (B, M, D), float32, in the layout of ``obs_layout``.

    ``world.t`` (B,) is the number of steps taken so far (0 at the episode's start). Dead or
    failed entities are masked: their relative terms are zero and their alive bit is 0;
    a dead agent's whole observation is zero. ``geometry`` may pass ``user_geometry`` of
    this state. Every block is written into the observation exactly once.
    """
    w = world
    agent_xy, res_idx, agent_alive, holder = w.agent_xy, w.res_idx, w.agent_alive, w.holder
    non_agent_xy, non_agent_alive = w.non_agent_xy, w.non_agent_alive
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
    np.divide(w.energy.flight_wh, p.max_step_energy_wh, out=own[o])
    np.divide(w.energy.camera_wh, p.max_camera_energy_wh, out=own[o + 1])
    np.divide(w.battery_wh, p.battery_wh, out=own[o + 2])
    own[at["own_radius"].start] = (p.coverage_radius_m / p.coverage_radius_m[0])[res_idx]
    own[at["own_resolution_onehot"]] = res_idx == np.arange(p.num_resolutions)[:, None, None]
    own[at["elapsed"].start] = per_agent(np.asarray(w.t, dtype=f) / f(p.num_steps), m)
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
        obs[..., at[name + "_dx"].start : at[name + "_alive"].stop] = block.reshape(-1, bsz, m).transpose(1, 2, 0)

    if m > 1:
        others = others_index(m).T  # (M-1, M)
        dx, dy = ax[:, others].transpose(1, 0, 2) - ax, ay[:, others].transpose(1, 0, 2) - ay
        entities("agents", dx, dy, agent_alive[:, others].transpose(1, 0, 2))
    if geometry is None:
        geometry = user_geometry(p, agent_xy, non_agent_xy, w.user_xy)
    g = geometry
    # The users' blocks are written through an (M, B, D) view, in the geometry's UAV-major
    # order: numpy then walks the sources in order (presented batch-first it jumps between
    # agents' slabs, at twice the cost). Each agent's users are put nearest first, ties by index,
    # gathered by flat index (``take``), several times faster than ``take_along_axis``.
    nearest = nearest_first(g.d2)  # flat indices into (M, B, N)

    def sorted_users(a: np.ndarray) -> np.ndarray:
        return a.reshape(-1).take(nearest).reshape(g.d2.shape)

    by_agent = obs.transpose(1, 0, 2)
    np.multiply(sorted_users(g.dx), inv_w, out=by_agent[..., at["users_dx"]])
    np.multiply(sorted_users(g.dy), inv_h, out=by_agent[..., at["users_dy"]])
    np.multiply(np.sqrt(sorted_users(g.d2)), inv_diag, out=by_agent[..., at["users_distance"]])
    small = np.min_scalar_type(-(m + k))  # the smallest integer type holding -1 .. U - 1: int8 up to 128 UAVs
    mine = sorted_users(np.broadcast_to(holder.astype(small), g.d2.shape)) == np.arange(m, dtype=small)[:, None, None]
    # The flag is cast from an int8 view: numpy casts int8 to float into a strided target ~1.5x
    # faster than bool.
    by_agent[..., at["users_held_by_me"]] = mine.view(np.int8)
    if k:
        nx, ny = (per_agent(non_agent_xy[..., i].T.astype(f), m) for i in (0, 1))  # (K, B, M)
        entities("non_agents", nx - ax, ny - ay, per_agent(non_agent_alive.T, m))
    if p.coverage_grid_cells:
        obs[..., at["own_coverage_grid"]] = coverage_grid(p, agent_xy, p.coverage_radius_m[res_idx])
    obs[~agent_alive] = 0.0
    return obs


def nearest_first(d2: np.ndarray) -> np.ndarray:
    """Flat indices into ``d2`` (..., N) float32 that list each row nearest first, ties by index:
    what a stable ``argsort`` along the last axis gives, offset to its row, about three times faster.

    A non-negative float32 orders as its bit pattern does, so each entry's key is those 31 bits
    with its flat index below them in one uint64, and a plain integer sort of the keys does the work.
    """
    bits = max(d2.size - 1, 1).bit_length()
    if bits > 33:
        raise ValueError(f"nearest_first sorts at most 2**33 entries at once, not {d2.size}")
    key = d2.view(np.uint32).astype(np.uint64)
    key <<= np.uint64(bits)
    key |= _flat_indices(d2.shape)
    key.sort(axis=-1)
    key &= np.uint64((1 << bits) - 1)
    return key.view(np.int64).reshape(-1)


@lru_cache(maxsize=4)
def _flat_indices(shape: tuple[int, ...]) -> np.ndarray:
    """0 .. size - 1 in ``shape``, read-only; the last few shapes are kept (the env observes one at every step)."""
    out = np.arange(int(np.prod(shape)), dtype=np.uint64).reshape(shape)
    out.flags.writeable = False
    return out


def coverage_grid(p: MdpParams, agent_xy: np.ndarray, radius_m: np.ndarray) -> np.ndarray:
    """Lambda_m (section III-B) on the observation's G x G grid: (B, M, G * G), 1 where the cell's
    centre lies within the agent's coverage radius. Cells run west to east, then south to north."""
    g = p.coverage_grid_cells
    cx, cy = _grid_centres(p.width_m, p.height_m, g)
    dx2 = (agent_xy[..., 0, None] - cx) ** 2  # (B, M, G)
    dy2 = (agent_xy[..., 1, None] - cy) ** 2
    inside = dy2[..., :, None] + dx2[..., None, :] <= (radius_m**2)[..., None, None]  # (B, M, G rows, G cols)
    return inside.reshape(*agent_xy.shape[:2], g * g)


@cache
def _grid_centres(width_m: float, height_m: float, g: int) -> tuple[np.ndarray, np.ndarray]:
    return (np.arange(g) + 0.5) * width_m / g, (np.arange(g) + 0.5) * height_m / g
