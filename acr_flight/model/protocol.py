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

#: Issue 14 states its support targets as the mean over t = LATE_FROM_T..T (steps 20..40),
#: after the agents have had time to spread; training selects on the same window.
LATE_FROM_T = 20


def late_window(per_step):
    """The rows t = LATE_FROM_T..T of a series over the steps t = 1..T (t = T alone if T is shorter)."""
    return per_step[min(LATE_FROM_T, len(per_step)) - 1 :]


def late_mean(per_step) -> float:
    """The mean of a per-step series over the late window (``late_window``)."""
    return float(np.mean(late_window(per_step)))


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
    (docs/model.md) from the episodes' own seed (``env.seed``), so one set of worlds has one set
    of leaders whichever path scores a policy on them."""

    def __init__(self, name: str, act_fn: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]):
        self.name, self.act_fn = name, act_fn
        self.leader = np.zeros(0, dtype=np.int64)

    def reset(self, env: VectorEnv) -> None:
        self.leader = np.random.default_rng(env.seed).integers(0, env.num_agents, env.num_envs)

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
    ``users_per_uav`` (per t, per UAV, agents first), ``users_surveilled`` (by any UAV),
    ``users_surveilled_by_agents``, ``leader_users`` and ``member_users`` (held by each episode's
    leader, and by its other agents on average; None for a controller without a leader), ``objective``
    (the per-step J), ``omega``, ``overlap_ok`` (fraction of episodes with omega < omega_th);
    per episode ``total_reward`` (eq. 13 summed over agents and steps), ``objective_sum``,
    ``support_rate_late`` (mean over t = LATE_FROM_T..T; t = T alone if T is shorter),
    ``agents_empty`` (fraction of agents whose battery emptied before the end) and
    ``held_above_lowest`` (fraction of agent-held user-steps held above the lowest
    resolution); ``trajectory`` of episode 0 for the behaviour figure.
    """
    if not isinstance(controller, Controller):
        controller = ActFnController("policy", controller)
    cfg = load_config(config, protocol__fixed_layout=fixed_layout)
    env = VectorEnv(cfg, num_envs=episodes, seed=seed, autoreset=False)
    p, s = env.params, env.state
    obs = env.reset()
    controller.reset(env)
    leader = getattr(controller, "leader", None)
    frames = [_frame(env)]
    cols: dict[str, list] = {
        k: []
        for k in (
            "support_rate",
            "mean_resolution",
            "users_per_uav",
            "objective",
            "omega",
            "overlap_ok",
            "leader",
            "member",
        )
    }
    total_reward = np.zeros(episodes)
    held_all, held_high = np.zeros(episodes), np.zeros(episodes)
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
        if leader is not None:
            leader_held = held[np.arange(episodes), leader]
            cols["leader"].append(leader_held)
            cols["member"].append((held.sum(1) - leader_held) / max(p.num_agents - 1, 1))
        total_reward += rew.sum(1)
        held_all += held.sum(1)
        held_high += (held * (info["resolution_p"] > p.resolutions_p[0])).sum(1)
        frames.append(_frame(env))
        if on_step is not None:
            on_step()
    s = env.state
    mean = {k: np.mean(v, axis=1) for k, v in cols.items() if v}
    agents_held = mean["users_per_uav"][:, : p.num_agents].sum(1)
    return {
        "support_rate": mean["support_rate"].tolist(),
        "mean_resolution": mean["mean_resolution"].tolist(),
        "users_per_uav": np.round(mean["users_per_uav"], 4).tolist(),
        "users_surveilled": (mean["support_rate"] * p.num_users).tolist(),
        "users_surveilled_by_agents": agents_held.tolist(),
        "leader_users": mean["leader"].tolist() if "leader" in mean else None,
        "member_users": mean["member"].tolist() if "member" in mean else None,
        "objective": mean["objective"].tolist(),
        "omega": mean["omega"].tolist(),
        "overlap_ok": mean["overlap_ok"].tolist(),
        "total_reward": total_reward.tolist(),
        "objective_sum": np.sum(cols["objective"], axis=0).tolist(),
        "support_rate_late": np.mean(late_window(cols["support_rate"]), axis=0).tolist(),
        "agents_empty": (s.battery_wh <= 0).mean(1).tolist(),
        "held_above_lowest": (held_high / np.maximum(held_all, 1)).tolist(),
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
