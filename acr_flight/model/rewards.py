"""Rewards (eqs. 9, 10, 12, 13) and the outcome of one decision step: allocation, overlap, reward."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from acr_flight.model.allocation import UserGeometry, allocate_fleet, held_counts, user_geometry
from acr_flight.model.overlap import overlap_fraction
from acr_flight.model.params import MdpParams, per_agent, row_sum
from acr_flight.model.world import World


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
    """Per-agent rewards as docs/model.md reads eqs. 9-13 (the paper's labels swapped).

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


@dataclass
class StepOutcome:
    """What a decision step achieved: the allocation, overlap and rewards it earned."""

    holder: np.ndarray  # (B, N) UAV index or -1
    users_per_uav: np.ndarray  # (B, U), agents first
    omega: np.ndarray  # (B,)
    rewards: Rewards
    support_rate: np.ndarray  # (B,) users held by any live UAV / N
    resolution_p: np.ndarray  # (B, M) agents' resolutions


def score_step(p: MdpParams, world: World, operating: np.ndarray, geometry: UserGeometry | None = None) -> StepOutcome:
    """Allocate (C1-C3), measure overlap (eq. 11) and reward (eqs. 9-13) a world after its move.

    ``world`` is the state the step ended in, its ``energy`` what the step cost; ``operating``
    marks the agents that flew the step (alive at its start). The env calls this on simulated
    worlds, the bridge on worlds heard over MAVLink. ``geometry`` may pass ``user_geometry``
    of this state, which ``observe`` then reuses.
    """
    m, w = p.num_agents, world
    radius, q = p.coverage_radius_m[w.res_idx], p.resolutions_p[w.res_idx]  # the agents'
    if geometry is None:
        geometry = user_geometry(p, w.agent_xy, w.non_agent_xy, w.user_xy)
    holder = allocate_fleet(p, w.res_idx, w.agent_alive, w.non_agent_alive, geometry)
    counts = held_counts(holder, m + p.num_non_agents)
    omega = overlap_fraction(p, w.agent_xy, radius, w.agent_alive)
    rew = rewards(p, w.energy.flight_wh, w.energy.camera_wh, operating, q, counts[:, :m], omega)
    return StepOutcome(holder, counts, omega, rew, row_sum(counts) / p.num_users, q)
