"""Squared distances and offsets from UAVs to users, UAV-major (A, B, N), and agent index tables.

UAV-major: each UAV's offsets to the users of all worlds are one contiguous slab, so a
broadcast over users has one broadcast operand and a reduction over UAVs runs over whole slabs.
"""

from __future__ import annotations

from functools import cache

import numpy as np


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
    return np.ascontiguousarray(user_xy[..., 0], dtype=np.float32), np.ascontiguousarray(
        user_xy[..., 1], dtype=np.float32
    )


def uav_major_sq_dist(uav_xy: np.ndarray, user_x: np.ndarray, user_y: np.ndarray) -> np.ndarray:
    """Squared distances (A, B, N) float32, UAV-major, arguments as ``uav_major_offsets``."""
    return squared_norm(*uav_major_offsets(uav_xy, user_x, user_y))


def squared_norm(dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    d2 = np.multiply(dx, dx)
    d2 += dy * dy
    return d2


@cache
def others_index(m: int) -> np.ndarray:
    """(M, M-1) indices of the other agents, in index order (read-only, built once per M)."""
    others = np.array([[j for j in range(m) if j != i] for i in range(m)], dtype=np.int64).reshape(m, m - 1)
    others.flags.writeable = False
    return others


@cache
def agent_pairs(m: int) -> tuple[np.ndarray, np.ndarray]:
    """Each unordered pair of M agents once, as index arrays (i < j) (read-only, built once per M)."""
    pairs = np.triu_indices(m, 1)
    for index in pairs:
        index.flags.writeable = False
    return pairs
