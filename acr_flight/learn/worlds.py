"""The batch of worlds a trainer learns in, and what both trainers keep of them between iterations.

Algorithm 1 and MAPPO step their worlds the same way: every agent acts, the env steps, a world
that finished starts again with a new leader, and the metrics window tallies returns and support.
Only what they do with a ``Transition`` differs (a replay buffer, a rollout), so the stepping,
the tallies and their half of a checkpoint live here once.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from acr_flight.config import MissionConfig
from acr_flight.model.env import VectorEnv


def _stored(axes: str, dtype: type) -> Any:
    """A ``Transition`` field kept as ``dtype``, with ``axes`` after the batch (M agents, D inputs)."""
    return dataclasses.field(metadata={"axes": axes, "dtype": dtype})


@dataclasses.dataclass(frozen=True)
class Transition:
    """One env step of every world, shapes (B, M, ...): the agent's episode is over after it where ``ends``."""

    obs: np.ndarray = _stored("MD", np.float32)
    actions: np.ndarray = _stored("M", np.int64)
    rewards: np.ndarray = _stored("M", np.float32)
    alive: np.ndarray = _stored("M", bool)
    leader: np.ndarray = _stored("", np.int64)
    #: s' of each agent; the world's last observation where it finished (the env has already reset it)
    next_obs: np.ndarray = _stored("MD", np.float32)
    next_alive: np.ndarray = _stored("M", bool)
    #: 1.0 where no value may be bootstrapped past this step: the world finished or the battery emptied
    ends: np.ndarray = _stored("M", np.float32)


_STORED = {f.name: f.metadata for f in dataclasses.fields(Transition)}
FIELDS = tuple(_STORED)


def transition_arrays(lead: tuple[int, ...], m: int, d: int, fields: tuple[str, ...] = FIELDS) -> dict[str, np.ndarray]:
    """Zeroed storage for ``fields`` of transitions, ``lead`` + each field's own shape: a replay
    buffer's ring (``lead`` = (size,)) or a rollout's steps of every world (``lead`` = (n, B))."""
    sizes = {"M": m, "D": d}
    return {k: np.zeros(lead + tuple(sizes[a] for a in _STORED[k]["axes"]), _STORED[k]["dtype"]) for k in fields}


class TrainingWorlds:
    """``num_envs`` worlds in flight: their observations, who is alive, each world's leader and return so far.

    The leader of the proposed scheme is drawn per world at its episode start from ``rng`` (the
    trainer's own generator, so a run's draws stay in one reproducible sequence). With
    ``clustered_share`` that share of the worlds has its users drawn in the config's tight groups
    (``users.layout: mixed``) and the rest as the config draws them, so that a policy trained on
    uniform users also learns where resolution pays.
    """

    def __init__(
        self, config: MissionConfig, num_envs: int, seed: int, rng: np.random.Generator, clustered_share: float = 0.0
    ):
        self.rng = rng
        # A world is grouped if the share picks it, or else if the config's own draw groups it.
        grouped = clustered_share + (1.0 - clustered_share) * config.users.clustered_share
        mixed: dict[str, Any] = {}
        if clustered_share and grouped < 1.0:
            mixed = {"users__layout": "mixed", "users__clusters__share": grouped}
        self.env = VectorEnv(config, num_envs=num_envs, seed=seed, **mixed)
        b, m = num_envs, self.env.num_agents
        self.obs = self.env.reset()
        self.alive = np.ones((b, m), bool)
        self.leader = rng.integers(0, m, b)
        self.episode_return = np.zeros((b, m))
        self.tally = self._empty_tally()

    @property
    def num_agents(self) -> int:
        return self.env.num_agents

    def _empty_tally(self) -> dict[str, Any]:
        return {"returns": np.zeros(self.num_agents), "episodes": 0, "support": 0.0, "steps": 0}

    def step(self, actions: np.ndarray) -> Transition:
        """Step every world on ``actions`` (B, M); finished worlds restart with a fresh leader."""
        next_obs, reward, done, info = self.env.step(actions)
        real_next = next_obs
        if done.any():
            real_next = next_obs.copy()
            real_next[done] = info["final_obs"]
        next_alive = info["alive"]
        moved = Transition(
            obs=self.obs,
            actions=actions,
            rewards=reward,
            alive=self.alive,
            leader=self.leader,
            next_obs=real_next,
            next_alive=next_alive,
            ends=(done[:, None] | ~next_alive).astype(np.float32),
        )
        self.episode_return += reward
        t = self.tally
        t["support"] += float(info["support_rate"].mean())
        t["steps"] += 1
        if done.any():
            t["returns"] += self.episode_return[done].sum(0)
            t["episodes"] += int(done.sum())
            self.episode_return[done] = 0.0
            next_alive = next_alive.copy()
            next_alive[done] = True
            self.leader = self.leader.copy()
            self.leader[done] = self.rng.integers(0, self.num_agents, int(done.sum()))
        self.obs, self.alive = next_obs, next_alive
        return moved

    def flush(self) -> dict[str, float]:
        """The worlds' half of a metrics row since the last flush: mean episode return per agent, support."""
        t = self.tally
        per_agent = t["returns"] / max(t["episodes"], 1)
        row = {
            "episode_reward_total": float(per_agent.sum()),
            **{f"episode_reward_agent{i}": float(r) for i, r in enumerate(per_agent)},
            "support_rate": t["support"] / max(t["steps"], 1),
            "episodes": t["episodes"],
        }
        self.tally = self._empty_tally()
        return row

    def state_dict(self) -> dict[str, Any]:
        return {
            "env_state": self.env.state.copy(),
            "env_rng": self.env.rng.bit_generator.state,
            "obs": self.obs,
            "alive": self.alive,
            "leader": self.leader,
            "episode_return": self.episode_return,
            "tally": self.tally,
        }

    def load_state_dict(self, st: dict[str, Any]) -> None:
        self.env.state = st["env_state"]
        self.env.rng.bit_generator.state = st["env_rng"]
        self.obs, self.alive, self.leader = st["obs"], st["alive"], st["leader"]
        self.episode_return, self.tally = st["episode_return"], st["tally"]
