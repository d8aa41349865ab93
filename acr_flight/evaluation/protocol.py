"""The paper's test protocol (section IV-C): episodes on one fixed world, figures per step.

One rollout serves training (validation and the policy card) and ``acr evaluate``.
What it runs is a ``Controller``: ``reset(env)`` at the start of the episodes and
``act(obs, env) -> actions (B, M)`` each step. Controllers with full knowledge read
``env.state``; the learned schemes and the simple baselines below are functions
``act(obs (B, M, D), alive (B, M), leader (B,)) -> actions (B, M)`` and plug in through
``ActFnController``. All episodes run as one ``VectorEnv`` batch without auto-reset, so a
decision step is one vectorized step for all of them.

The per-step objective (``step_objective``) is the surveillance part of the reward under
the overlap constraint:

    J = sum_m log q_m * |users held by m|   if omega < omega_th (eqs. 10, 11), else 0
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np

from acr_flight.config import MissionConfig, load_config
from acr_flight.model import MdpParams
from acr_flight.model.env import VectorEnv

ActFn = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


#: Action 8 is 'res-': at the lowest resolution (the start, 720p) it changes nothing, so a
#: UAV repeating it hovers where it is, at 720p, for the whole episode.
HOVER_ACTION = 8


@runtime_checkable
class Controller(Protocol):
    """What the evaluation runs: one decision per agent and environment, batched."""

    name: str

    def reset(self, env: VectorEnv) -> None: ...

    def act(self, obs: np.ndarray, env: VectorEnv) -> np.ndarray: ...


class ActFnController:
    """An ``act(obs, alive, leader)`` function (a ``Policy.act``, ``random_policy``, ``hover_policy``)
    as a Controller. The leader of the proposed scheme is drawn uniformly per episode
    (docs/model.md) from ``seed``."""

    def __init__(self, name: str, act_fn: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray], seed: int = 0):
        self.name, self.act_fn, self.seed = name, act_fn, seed
        self.leader = np.zeros(0, dtype=np.int64)

    def reset(self, env: VectorEnv) -> None:
        self.leader = np.random.default_rng(self.seed).integers(0, env.num_agents, env.num_envs)

    def act(self, obs: np.ndarray, env: VectorEnv) -> np.ndarray:
        return np.asarray(self.act_fn(obs, env.state.agent_alive, self.leader), dtype=np.int64)


def random_policy(seed: int = 0) -> ActFn:
    """Uniform random actions."""
    rng = np.random.default_rng(seed)
    return lambda obs, alive, leader: rng.integers(0, 10, obs.shape[:2])


def hover_policy(obs: np.ndarray, alive: np.ndarray, leader: np.ndarray) -> np.ndarray:
    """Hover in place at 720p: always action 8 ('res-' at the lowest resolution)."""
    return np.full(obs.shape[:2], HOVER_ACTION, dtype=np.int64)


def step_objective(p: MdpParams, agent_q: np.ndarray, agent_held: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """J per environment (B,): sum over agents of log q times users held, 0 when omega >= omega_th."""
    surveillance = (np.log(agent_q) * agent_held).sum(-1)
    return np.where(omega < p.overlap_threshold, surveillance, 0.0)


def rollout(
    controller: Controller | ActFn,
    config: MissionConfig | str | None = None,
    episodes: int = 25,
    seed: int = 0,
    fixed_layout: bool = True,
    on_step=None,
) -> dict[str, Any]:
    """Run the test protocol for one controller (or act function); lists over t = 1..T averaged over episodes.

    ``fixed_layout=False`` draws a fresh world per episode from ``seed`` instead (training
    validates on such worlds, disjoint from the test world).

    Keys: ``support_rate``, ``mean_resolution`` (over live agents, p; 0 when none is live),
    ``users_per_uav`` (per t, per UAV, agents first), ``users_surveilled``, ``objective``
    (the per-step J), ``omega``, ``overlap_ok`` (fraction of episodes with omega < omega_th);
    per episode ``total_reward`` (eq. 13 summed over agents and steps) and ``objective_sum``;
    ``trajectory`` of episode 0 for the behaviour figure.
    """
    if not isinstance(controller, Controller):
        controller = ActFnController("policy", controller, seed)
    cfg = load_config(config, protocol__fixed_layout=fixed_layout)
    env = VectorEnv(cfg, num_envs=episodes, seed=seed, autoreset=False)
    p, s = env.params, env.state
    obs = env.reset()
    controller.reset(env)
    leader = getattr(controller, "leader", None)
    frames = [_frame(env)]
    cols: dict[str, list] = {
        k: [] for k in ("support_rate", "mean_resolution", "users_per_uav", "objective", "omega", "overlap_ok")
    }
    total_reward = np.zeros(episodes)
    for _ in range(p.num_steps):
        obs, rew, _, info = env.step(controller.act(obs, env))
        alive = info["alive"]
        held = info["users_per_uav"][:, : p.num_agents]
        live_res = (info["resolution_p"] * alive).sum(1) / np.maximum(alive.sum(1), 1)
        cols["support_rate"].append(info["support_rate"])
        cols["mean_resolution"].append(live_res)
        cols["users_per_uav"].append(info["users_per_uav"])
        cols["objective"].append(step_objective(p, info["resolution_p"], held, info["omega"]))
        cols["omega"].append(info["omega"])
        cols["overlap_ok"].append(info["omega"] < p.overlap_threshold)
        total_reward += rew.sum(1)
        frames.append(_frame(env))
        if on_step is not None:
            on_step()
    s = env.state
    mean = {k: np.mean(v, axis=1) for k, v in cols.items()}
    return {
        "support_rate": mean["support_rate"].tolist(),
        "mean_resolution": mean["mean_resolution"].tolist(),
        "users_per_uav": np.round(mean["users_per_uav"], 4).tolist(),
        "users_surveilled": (mean["support_rate"] * p.num_users).tolist(),
        "objective": mean["objective"].tolist(),
        "omega": mean["omega"].tolist(),
        "overlap_ok": mean["overlap_ok"].tolist(),
        "total_reward": total_reward.tolist(),
        "objective_sum": np.sum(cols["objective"], axis=0).tolist(),
        "trajectory": {
            "user_xy": s.user_xy[0].tolist(),
            "non_agent_xy": s.non_agent_xy[0].tolist(),
            "leader": int(leader[0]) if leader is not None else None,
            "frames": frames,
        },
    }


def _frame(env: VectorEnv) -> dict[str, list]:
    """Episode 0 at one t: what the behaviour figure draws."""
    s, p = env.state, env.params
    return {
        "agent_xy": s.agent_xy[0].tolist(),
        "radius_m": p.coverage_radius_m[s.res_idx[0]].tolist(),
        "alive": s.agent_alive[0].tolist(),
        "non_agent_alive": s.non_agent_alive[0].tolist(),
        "holder": s.holder[0].tolist(),
    }
