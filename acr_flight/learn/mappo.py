"""MAPPO: an on-policy multi-agent actor-critic made for the vectorized env, CleanRL style.

The actors are the paper's (``build_nets``: CommNet / DNN under the three schemes, eqs. 14-15),
so a policy trained here runs in the bridge and on board as Algorithm 1's does. What differs is
how they learn:

- **A centralised critic.** V_m(S) sees every agent's observation s_m and the leader's index
  (design: "a centralised critic may see all"); it exists only in training, the actors still act
  on s_m and the CommNet mean alone.
- **On-policy rollouts over many worlds.** ``num_envs`` worlds (hundreds) are stepped together for
  ``rollout_steps`` steps; the advantages are GAE(gamma, lambda) per agent, and the actor takes
  ``epochs`` passes of PPO's clipped objective over minibatches of whole worlds-at-a-step (the M
  agents of a world stay together: the CommNet mean needs them all).

One **iteration** is one ``VectorEnv.step`` of ``num_envs`` worlds, as in Algorithm 1, so the
two trainers' iteration counts, logs and checkpoints line up; every ``rollout_steps``-th
iteration ends a rollout and runs the update. The reward is the paper's (eq. 13), scaled by
``reward_scale`` inside the losses only. An agent whose battery empties ends its own episode
(no bootstrap past it), and dead agents are masked out of every loss.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from acr_flight.config import ConfigError, MissionConfig
from acr_flight.learn.args import TrainArgs
from acr_flight.learn.networks import SCHEMES, build_nets, scheme_forward
from acr_flight.learn.selection import BestActor
from acr_flight.model.env import VectorEnv

ITERATION_DEFINITION = (
    "one VectorEnv.step of num_envs worlds; every rollout_steps-th iteration ends a rollout and runs "
    "epochs x minibatches PPO updates of actor and centralised critic on it"
)
EXPLORATION = "a sample from pi while training (on-policy); greedy (argmax) at test"


class CentralCritic(nn.Module):
    """V_m(S) for every agent m at once: all M observations and the leader's one-hot in, M values out."""

    def __init__(self, num_agents: int, obs_dim: int, hidden: int = 128):
        super().__init__()
        self.num_agents = num_agents
        self.net = nn.Sequential(
            nn.Linear(num_agents * (obs_dim + 1), hidden),
            nn.Tanh(),
            nn.Linear(hidden, hidden),
            nn.Tanh(),
            nn.Linear(hidden, num_agents),
        )

    def forward(self, obs: torch.Tensor, leader: torch.Tensor) -> torch.Tensor:
        lead = F.one_hot(leader, self.num_agents).to(obs.dtype)
        return self.net(torch.cat([obs.flatten(-2), lead], -1))


def gae(rewards, values, next_values, alive, ends, gamma: float, lam: float) -> torch.Tensor:
    """Generalised advantage estimates (T, B, M), backwards over the rollout.

    ``ends`` (T, B, M) marks a step after which the agent's episode is over (its world finished,
    or its battery emptied): no value is bootstrapped across it. Steps where the agent was
    already dead (``alive`` False) carry no advantage.
    """
    adv = torch.zeros_like(rewards)
    running = torch.zeros_like(rewards[0])
    for t in range(rewards.shape[0] - 1, -1, -1):
        go_on = 1.0 - ends[t]
        delta = rewards[t] + gamma * next_values[t] * go_on - values[t]
        running = (delta + gamma * lam * go_on * running) * alive[t]
        adv[t] = running
    return adv


class Trainer:
    """Everything MAPPO holds between iterations, so a checkpoint can restore all of it."""

    def __init__(self, args: TrainArgs, config: MissionConfig):
        if args.scheme not in SCHEMES:
            raise ConfigError(f"unknown scheme {args.scheme!r}; choose one of {', '.join(SCHEMES)}")
        self.args, self.config = args, config
        torch.manual_seed(args.seed)
        self.rng = np.random.default_rng(args.seed)
        self.env = VectorEnv(config, num_envs=args.num_envs, seed=args.seed)
        b, m, d = args.num_envs, self.env.num_agents, self.env.obs_dim
        self.actor = build_nets(args.scheme, d, comm_layers=args.comm_layers, dense_layers=args.dense_layers)
        self.critic = CentralCritic(m, d)
        self.params = list(self.actor.parameters()) + list(self.critic.parameters())
        self.opt = torch.optim.Adam(self.params, lr=args.lr, eps=1e-5)
        n = args.rollout_steps
        self.rollout: dict[str, np.ndarray] = {
            "obs": np.zeros((n, b, m, d), np.float32),
            "actions": np.zeros((n, b, m), np.int64),
            "logp": np.zeros((n, b, m), np.float32),
            "rewards": np.zeros((n, b, m), np.float32),
            "alive": np.zeros((n, b, m), bool),
            "ends": np.zeros((n, b, m), np.float32),
            "leader": np.zeros((n, b), np.int64),
            "next_obs": np.zeros((n, b, m, d), np.float32),
        }
        self.obs = self.env.reset()
        self.alive = np.ones((b, m), bool)
        self.leader = self.rng.integers(0, m, b)
        self.episode_return = np.zeros((b, m))
        self.iteration = 0
        self.train_seconds = 0.0
        self.window = self._empty_window()
        self.selection = BestActor(args, config, self.env)
        self.config_digests = [config.digest()]

    @property
    def best(self) -> dict:
        return self.selection.best

    def validate(self) -> float:
        return self.selection.validate(self.actor, self.iteration)

    def _empty_window(self) -> dict[str, Any]:
        m = self.env.num_agents
        zero: dict[str, Any] = {"returns": np.zeros(m), "episodes": 0, "updates": 0, "support": 0.0, "steps": 0}
        return zero | {"critic": 0.0, "actor": 0.0, "entropy": 0.0}

    # ------------------------------------------------------------ acting

    @torch.no_grad()
    def _act(self) -> tuple[np.ndarray, np.ndarray]:
        logits = scheme_forward(
            self.actor,
            self.args.scheme,
            torch.from_numpy(self.obs),
            torch.from_numpy(self.alive),
            torch.from_numpy(self.leader),
        )
        dist = torch.distributions.Categorical(logits=logits)
        actions = dist.sample()
        return actions.numpy(), dist.log_prob(actions).numpy()

    def collect(self) -> None:
        """One env step of every world, stored at its place in the rollout."""
        k = self.iteration % self.args.rollout_steps
        r = self.rollout
        actions, logp = self._act()
        next_obs, reward, done, info = self.env.step(actions)
        real_next = next_obs
        if done.any():
            real_next = next_obs.copy()
            real_next[done] = info["final_obs"]
        next_alive = info["alive"]
        r["obs"][k], r["actions"][k], r["logp"][k], r["rewards"][k] = self.obs, actions, logp, reward
        r["alive"][k], r["leader"][k], r["next_obs"][k] = self.alive, self.leader, real_next
        r["ends"][k] = done[:, None] | ~next_alive
        self.episode_return += reward
        w = self.window
        w["support"] += float(info["support_rate"].mean())
        w["steps"] += 1
        if done.any():
            w["returns"] += self.episode_return[done].sum(0)
            w["episodes"] += int(done.sum())
            self.episode_return[done] = 0.0
            next_alive = next_alive.copy()
            next_alive[done] = True
            self.leader[done] = self.rng.integers(0, self.env.num_agents, int(done.sum()))
        self.obs, self.alive = next_obs, next_alive

    # ------------------------------------------------------------ learning

    def update(self) -> None:
        """PPO's clipped objective on the finished rollout, with the centralised critic's GAE."""
        a = self.args
        r = {k: torch.from_numpy(v) for k, v in self.rollout.items()}
        n, b, m = r["actions"].shape
        alive = r["alive"].float()
        with torch.no_grad():
            values = self.critic(r["obs"].flatten(0, 1), r["leader"].flatten()).view(n, b, m)
            next_values = self.critic(r["next_obs"].flatten(0, 1), r["leader"].flatten()).view(n, b, m)
            rewards = r["rewards"] * a.reward_scale
            adv = gae(rewards, values, next_values, alive, r["ends"], a.gamma, a.gae_lambda)
            returns = adv + values
        flat = {
            "obs": r["obs"].flatten(0, 1),
            "actions": r["actions"].flatten(0, 1),
            "logp": r["logp"].flatten(0, 1),
            "alive": r["alive"].flatten(0, 1),
            "leader": r["leader"].flatten(),
            "adv": adv.flatten(0, 1),
            "returns": returns.flatten(0, 1),
        }
        rows = n * b
        size = max(rows // a.minibatches, 1)
        w = self.window
        for _ in range(a.epochs):
            order = torch.from_numpy(self.rng.permutation(rows))
            for start in range(0, rows, size):
                mb = {k: v[order[start : start + size]] for k, v in flat.items()}
                mask = mb["alive"].float()
                count = mask.sum().clamp(min=1.0)
                adv_mb = mb["adv"]
                live = mb["alive"]
                if live.any():
                    adv_mb = (adv_mb - adv_mb[live].mean()) / (adv_mb[live].std() + 1e-8)
                logits = scheme_forward(self.actor, a.scheme, mb["obs"], mb["alive"], mb["leader"])
                logp_all = F.log_softmax(logits, -1)
                logp = logp_all.gather(-1, mb["actions"].unsqueeze(-1)).squeeze(-1)
                ratio = (logp - mb["logp"]).exp()
                surrogate = torch.min(ratio * adv_mb, ratio.clamp(1 - a.clip, 1 + a.clip) * adv_mb)
                entropy = -(logp_all.exp() * logp_all).sum(-1)
                actor_loss = -((surrogate + a.entropy_coef * entropy) * mask).sum() / count
                value = self.critic(mb["obs"], mb["leader"])
                critic_loss = (((value - mb["returns"]) ** 2) * mask).sum() / count
                self.opt.zero_grad(set_to_none=True)
                (actor_loss + a.value_coef * critic_loss).backward()
                torch.nn.utils.clip_grad_norm_(self.params, a.max_grad_norm, foreach=True)
                self.opt.step()
                w["critic"] += float(critic_loss.detach())
                w["actor"] += float(actor_loss.detach())
                w["entropy"] += float((entropy.detach() * mask).sum() / count)
                w["updates"] += 1

    def step(self) -> None:
        """One iteration: one batched env step; the last step of a rollout also runs the update."""
        self.collect()
        self.iteration += 1
        if self.iteration % self.args.rollout_steps == 0:
            self.update()

    def flush_window(self) -> dict:
        """The metrics row of the iterations since the last flush (``epsilon`` is 0: MAPPO samples pi)."""
        w, m = self.window, self.env.num_agents
        per_agent = w["returns"] / max(w["episodes"], 1)
        ups = max(w["updates"], 1)
        row = {
            "iteration": self.iteration,
            "episode_reward_total": float(per_agent.sum()),
            **{f"episode_reward_agent{i}": float(per_agent[i]) for i in range(m)},
            "critic_loss": w["critic"] / ups,
            "actor_loss": w["actor"] / ups,
            "epsilon": 0.0,
            "support_rate": w["support"] / max(w["steps"], 1),
            "episodes": w["episodes"],
        }
        self.window = self._empty_window()
        return row

    # ------------------------------------------------------------ checkpoints

    def state_dict(self) -> dict:
        return {
            "args": dataclasses.asdict(self.args),
            "config_digest": self.config.digest(),
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "opt": self.opt.state_dict(),
            # only the steps of the rollout under way: none at a rollout's end, where checkpoints fall by default
            "rollout": {k: v[: self.iteration % self.args.rollout_steps].copy() for k, v in self.rollout.items()},
            "env_state": self.env.state.copy(),
            "env_rng": self.env.rng.bit_generator.state,
            "rng": self.rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
            "obs": self.obs,
            "alive": self.alive,
            "leader": self.leader,
            "episode_return": self.episode_return,
            "iteration": self.iteration,
            "train_seconds": self.train_seconds,
            "window": self.window,
            "best": self.best,
            "mdp_params": self.env.params,
            "config_digests": self.config_digests,
        }

    def load_state_dict(self, st: dict) -> None:
        for k in ("actor", "critic", "opt"):
            getattr(self, k).load_state_dict(st[k])
        for k, v in st["rollout"].items():
            self.rollout[k][: len(v)] = v
        self.env.state = st["env_state"]
        self.env.rng.bit_generator.state = st["env_rng"]
        self.rng.bit_generator.state = st["rng"]
        torch.set_rng_state(st["torch_rng"])
        for k in ("obs", "alive", "leader", "episode_return", "iteration", "train_seconds", "window"):
            setattr(self, k, st[k])
        self.selection.best = st["best"]
        seen = st["config_digests"]
        self.config_digests = seen + [d for d in self.config_digests if d not in seen]
