"""The paper's test protocol (section IV-C): 25 episodes on one fixed world, per-step figures.

Shared by training (the policy card) and ``acr evaluate``. A policy here is any
callable ``act(obs (B, M, D), alive (B, M), leader (B,)) -> actions (B, M)``;
``Policy.act`` is one, and so are the baselines below.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from acr_flight.config import MissionConfig, load_config
from acr_flight.env import VectorEnv

ActFn = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]

#: Action 8 is 'res-': at the lowest resolution (the start, 720p) it changes nothing, so a
#: UAV repeating it hovers where it is, at 720p, for the whole episode.
HOVER_ACTION = 8


def random_policy(seed: int = 0) -> ActFn:
    """Uniform random actions."""
    rng = np.random.default_rng(seed)
    return lambda obs, alive, leader: rng.integers(0, 10, obs.shape[:2])


def hover_policy(obs: np.ndarray, alive: np.ndarray, leader: np.ndarray) -> np.ndarray:
    """Hover in place at 720p: always action 8 ('res-' at the lowest resolution)."""
    return np.full(obs.shape[:2], HOVER_ACTION, dtype=np.int64)


def rollout_protocol(act: ActFn, config: MissionConfig | str | None = None, episodes: int = 25,
                     seed: int = 0, fixed_layout: bool = True) -> dict[str, list]:
    """Run ``episodes`` test episodes with fixed users and non-agent UAVs (the paper's protocol).

    ``fixed_layout=False`` draws a fresh world per episode from ``seed`` instead
    (training uses that as a validation set disjoint from the test world).

    Returns lists over t = 1..T, averaged over episodes: ``support_rate``,
    ``mean_resolution`` (over live agents, p; 0 when none is live) and
    ``users_per_uav`` (per UAV, agents first). A leader is drawn per episode.
    """
    cfg = load_config(config, protocol__fixed_layout=fixed_layout)
    env = VectorEnv(cfg, num_envs=episodes, seed=seed, autoreset=False)
    obs = env.reset()
    alive = np.ones((episodes, env.num_agents), dtype=bool)
    leader = np.random.default_rng(seed).integers(0, env.num_agents, episodes)
    support, resolution, users = [], [], []
    for _ in range(env.params.num_steps):
        obs, _, _, info = env.step(act(obs, alive, leader))
        alive = info["alive"]
        live_res = (info["resolution_p"] * alive).sum(1) / np.maximum(alive.sum(1), 1)
        support.append(float(info["support_rate"].mean()))
        resolution.append(float(live_res.mean()))
        users.append(info["users_per_uav"].mean(0).round(4).tolist())
    return {"support_rate": support, "mean_resolution": resolution, "users_per_uav": users}
