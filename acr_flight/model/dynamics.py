"""How the agents move and what it costs (eqs. 4-5), and how a world is drawn and fails."""

from __future__ import annotations

import numpy as np

from acr_flight.model.params import NUM_ACTIONS, MdpParams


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


def sample_layout(p: MdpParams, rng: np.random.Generator, batch: int) -> tuple[np.ndarray, np.ndarray]:
    """Users uniform on the map (or in ``p.user_clusters`` tight groups, in each world with
    probability ``p.clustered_share``); non-agent UAVs on a
    ring around the centre, equally spaced in angle with a random rotation (docs/model.md).

    Returns user positions (B, N, 2) and non-agent positions (B, K, 2). The
    simulator draws its world with this same function, so a seed means one world.
    """
    scale = np.array([p.width_m, p.height_m])
    if p.user_clusters:
        centres = p.cluster_margin_m + rng.random((batch, p.user_clusters, 2)) * (scale - 2 * p.cluster_margin_m)
        group = np.arange(p.num_users) % p.user_clusters  # sizes as even as N allows
        offsets = rng.normal(0.0, p.cluster_sigma_m, (batch, p.num_users, 2))
        users = np.clip(centres[:, group] + offsets, 0.0, scale)
        if p.clustered_share < 1:
            uniform = rng.random((batch, p.num_users, 2)) * scale
            users = np.where((rng.random(batch) < p.clustered_share)[:, None, None], users, uniform)
    else:
        users = rng.random((batch, p.num_users, 2)) * scale
    rotation = rng.random((batch, 1)) * 2 * np.pi
    angle = rotation + 2 * np.pi * np.arange(p.num_non_agents) / max(p.num_non_agents, 1)
    ring = p.non_agent_distance_m * np.stack([np.cos(angle), np.sin(angle)], -1)
    non_agents = np.clip(scale / 2 + ring, 0.0, scale)
    return users, non_agents


def draw_failures(p: MdpParams, rng: np.random.Generator, non_agent_alive: np.ndarray) -> np.ndarray:
    """Each live non-agent UAV malfunctions with probability p per step, permanently."""
    return non_agent_alive & (rng.random(non_agent_alive.shape) >= p.non_agent_failure_prob)
