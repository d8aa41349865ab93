"""The ACR environment: B copies of the paper's MDP stepped at once, and a PettingZoo view.

``VectorEnv`` owns the worlds' state (a ``World``) and the random stream; every piece
of the model itself (moves, energy, allocation, overlap, reward, observation) is a
call into ``acr_flight.model``, which the MAVLink bridge calls too.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from acr_flight import model
from acr_flight.config import MissionConfig, load_config
from acr_flight.model.world import Energy, World


def _resolve_config(config: MissionConfig | str | None, overrides: dict[str, Any]) -> MissionConfig:
    if isinstance(config, MissionConfig) and not overrides:
        return config
    return load_config(config, **overrides)


class VectorEnv:
    """B independent ACR worlds stepped by array operations, auto-resetting.

    ``reset()`` returns observations (B, M, D); ``step(actions)`` takes integer
    actions (B, M) and returns ``(obs, rewards (B, M), done (B,), info)``. An
    environment that finishes is reset in the same call: its returned
    observation starts the next episode and ``info["final_obs"]`` (done.sum(), M, D)
    holds the last ones of the finished environments, in index order. The same seed gives
    the same trajectories.
    """

    def __init__(
        self,
        config: MissionConfig | str | None = None,
        num_envs: int = 1,
        seed: int = 0,
        autoreset: bool = True,
        **overrides: Any,
    ):
        if num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs}")
        self.config = _resolve_config(config, overrides)
        self.params = model.MdpParams.from_config(self.config)
        self.num_envs = num_envs
        self.autoreset = autoreset
        #: the seed of the episodes under way: their worlds, and (``ActFnController``) their leaders
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.obs_dim = model.obs_dim(self.params)
        self.num_agents = self.params.num_agents
        self._walk_sigma = self.config.users.random_walk_sigma_m
        self._fixed_layout = None
        if self.config.protocol.fixed_layout:
            self._fixed_layout = model.sample_layout(
                self.params, np.random.default_rng(self.config.protocol.layout_seed), 1
            )
        self._fixed: tuple[np.ndarray, np.ndarray, model.FixedGeometry] | None = None
        self.state, _ = self._initial_state(num_envs)
        self.last_info: dict[str, np.ndarray] = {}

    # ------------------------------------------------------------ episode start

    def _initial_state(self, b: int) -> tuple[World, model.UserGeometry]:
        """B fresh worlds, allocated, with their user geometry (which their first observation reuses,
        and whose fixed part the env's cache keeps)."""
        p = self.params
        m, k = p.num_agents, p.num_non_agents
        if self._fixed_layout is None:
            users, non_agents = model.sample_layout(p, self.rng, b)
        else:
            users = np.repeat(self._fixed_layout[0], b, 0)
            non_agents = np.repeat(self._fixed_layout[1], b, 0)
        centre = p.start_xy
        state = World.of(
            t=np.zeros(b),
            agent_xy=np.broadcast_to(centre, (b, m, 2)).copy(),
            battery_wh=np.full((b, m), p.battery_wh),
            agent_alive=np.ones((b, m)),
            non_agent_xy=non_agents,
            non_agent_alive=np.ones((b, k)),
            user_xy=users,
        )
        geometry = model.user_geometry(p, state.agent_xy, state.non_agent_xy, state.user_xy)
        state.holder = model.allocate_fleet(p, state.res_idx, state.agent_alive, state.non_agent_alive, geometry)
        return state, geometry

    def reset(self, seed: int | None = None) -> np.ndarray:
        if seed is not None:
            self.seed = seed
            self.rng = np.random.default_rng(seed)
        self.state, geometry = self._initial_state(self.num_envs)
        self.last_info = {}
        return self.observe(geometry=geometry)

    def observe(self, s: World | None = None, geometry: model.UserGeometry | None = None) -> np.ndarray:
        return model.observe(self.params, self.state if s is None else s, geometry)

    def _fixed_geometry(self, s: World) -> model.FixedGeometry:
        """``model.fixed_geometry`` of the state, kept while neither users nor non-agents move.

        Both are static within an episode unless users walk; the cache is tied to the
        very arrays it was computed from, so a replaced state (e.g. a restored
        checkpoint) recomputes it, and autoreset refreshes the rows it redraws.
        """
        if self._fixed is None or self._fixed[0] is not s.non_agent_xy or self._fixed[1] is not s.user_xy:
            self._fixed = (s.non_agent_xy, s.user_xy, model.fixed_geometry(self.params, s.non_agent_xy, s.user_xy))
        return self._fixed[2]

    # ------------------------------------------------------------ one decision step

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        p, s = self.params, self.state
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs, p.num_agents):
            raise ValueError(f"actions must have shape {(self.num_envs, p.num_agents)}, got {actions.shape}")
        if actions.min() < 0 or actions.max() >= model.NUM_ACTIONS:
            raise ValueError(f"actions must lie in [0, {model.NUM_ACTIONS}), got {actions.min()}..{actions.max()}")
        operating = s.agent_alive
        s.agent_xy, s.res_idx, flown = model.apply_actions(p, s.agent_xy, s.res_idx, operating, actions)
        s.energy = Energy(*model.step_energy_wh(p, flown, s.res_idx, operating))
        s.battery_wh = np.maximum(s.battery_wh - s.energy.flight_wh - s.energy.camera_wh, 0.0)
        s.agent_alive = operating & (s.battery_wh > 0)
        s.non_agent_alive = model.draw_failures(p, self.rng, s.non_agent_alive)
        if self._walk_sigma > 0:
            s.user_xy = np.clip(
                s.user_xy + self.rng.normal(0, self._walk_sigma, s.user_xy.shape), 0, [p.width_m, p.height_m]
            )
        fixed = self._fixed_geometry(s)
        geometry = model.user_geometry(p, s.agent_xy, s.non_agent_xy, s.user_xy, fixed)
        out = model.score_step(p, s, operating, geometry)
        s.holder = out.holder
        s.t = s.t + 1
        done = (s.t >= p.num_steps) | (model.row_sum(s.agent_alive, np.intp) == 0)
        obs = self.observe(s, geometry)
        info = {
            "t": s.t.copy(),
            "support_rate": out.support_rate,
            "omega": out.omega,
            "users_per_uav": out.users_per_uav,
            "position_m": s.agent_xy.copy(),
            "resolution_p": out.resolution_p,
            "battery_wh": s.battery_wh.copy(),
            "alive": s.agent_alive.copy(),
            "non_agent_alive": s.non_agent_alive.copy(),
            "reward_energy": out.rewards.energy,
            "reward_surveillance": out.rewards.surveillance,
            "reward_utilization": out.rewards.utilization,
            "done": done,
        }
        if self.autoreset and done.any():
            rows = np.flatnonzero(done)  # indexed by position: each boolean mask would be scanned again
            info["final_obs"] = obs[rows]
            fresh, fresh_geometry = self._initial_state(len(rows))
            s.put_rows(rows, fresh)
            self._fixed_geometry(s).put_rows(rows, fresh_geometry.fixed)
            obs[rows] = self.observe(fresh, fresh_geometry)
        self.last_info = info
        return obs, out.rewards.total, done, info


# ---------------------------------------------------------------- PettingZoo


class AcrParallelEnv(ParallelEnv):
    """PettingZoo ParallelEnv over one ``VectorEnv`` world.

    Agents ``uav_0 .. uav_{M-1}``; an agent whose battery empties is terminated
    and leaves ``agents``; at T every live agent is truncated.
    """

    metadata = {"name": "acr_v1", "render_modes": []}

    def __init__(self, config: MissionConfig | str | None = None, **overrides: Any):
        self._core = VectorEnv(config, num_envs=1, autoreset=False, **overrides)
        m = self._core.num_agents
        self.possible_agents = [f"uav_{i}" for i in range(m)]
        self.agents: list[str] = []
        self._obs_space = gymnasium.spaces.Box(-1.0, 1.0, (self._core.obs_dim,), dtype=np.float32)
        self._act_space = gymnasium.spaces.Discrete(model.NUM_ACTIONS)

    @property
    def config(self) -> MissionConfig:
        return self._core.config

    def observation_space(self, agent: str) -> gymnasium.spaces.Space:
        return self._obs_space

    def action_space(self, agent: str) -> gymnasium.spaces.Space:
        return self._act_space

    def _infos(self, agents: list[str]) -> dict[str, dict[str, Any]]:
        s = self._core.state
        q = self._core.params.resolutions_p[s.res_idx[0]]
        support_rate = float((s.holder[0] >= 0).mean())
        return {
            a: {
                "position_m": s.agent_xy[0, i].copy(),
                "resolution_p": int(q[i]),
                "battery_wh": float(s.battery_wh[0, i]),
                "support_rate": support_rate,
            }
            for i, a in enumerate(self.possible_agents)
            if a in agents
        }

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs = self._core.reset(seed=seed)[0]
        self.agents = list(self.possible_agents)
        return {a: obs[i] for i, a in enumerate(self.agents)}, self._infos(self.agents)

    def step(self, actions: dict[str, int]):
        m = self._core.num_agents
        acts = np.full((1, m), 8, dtype=np.int64)  # absent (dead) agents: a no-op move
        for i, a in enumerate(self.possible_agents):
            if a in actions:
                acts[0, i] = int(actions[a])
        live_before = list(self.agents)
        obs, rew, done, info = self._core.step(acts)
        alive = info["alive"][0]
        truncated_all = bool(info["t"][0] >= self._core.params.num_steps)
        observations = {a: obs[0, self.possible_agents.index(a)] for a in live_before}
        rewards = {a: float(rew[0, self.possible_agents.index(a)]) for a in live_before}
        terminations = {a: not bool(alive[self.possible_agents.index(a)]) for a in live_before}
        truncations = {a: truncated_all and not terminations[a] for a in live_before}
        self.agents = [a for a in live_before if not (terminations[a] or truncations[a])]
        infos = self._infos(live_before)
        return observations, rewards, terminations, truncations, infos


def parallel_env(config: MissionConfig | str | None = None, **overrides: Any) -> AcrParallelEnv:
    """The ACR environment as a PettingZoo ParallelEnv (docs/interfaces.md)."""
    return AcrParallelEnv(config, **overrides)
