"""Algorithm 1: shared-parameter actor-critic with replay and target networks, CleanRL style.

One **iteration** is one ``VectorEnv.step`` of ``num_envs`` worlds (every agent
acts once) followed by one gradient update of critic and actor on a minibatch
of ``batch_size`` stored env transitions (each with all M agents) and one soft
target update. The paper's 100,000 iterations are 100,000 of these.

Per design.md section 2: critic Q(s, .) has one output per action and regresses
y = r + gamma * sum_a pi_target(a|s') Q_target(s', a) (Algorithm 1 line 11 with
the expectation over the discrete target actor); the actor ascends
sum_a pi(a|s) Q(s, a) (lines 13-14) plus ``entropy_coef`` times the policy's
entropy (a regulariser on the actor only; the reward is the paper's). A transition ends for an agent when its
world finishes or it dies; dead agents are masked out of both losses.
Exploration: with probability epsilon a uniform action, otherwise a sample from
pi (line 5); epsilon = max(eps_min, 0.3 - 1e-4 * iteration). The leader of the
proposed scheme is drawn per world at its episode start and stored in the buffer.
Rewards are multiplied by ``reward_scale`` inside the losses only (a positive
constant: same optimal policy, critic targets near 1 instead of near 500).

Every ``eval_every`` iterations (``learn.run``) the greedy actor is scored on ``validation_episodes``
(default 25) validation episodes (random worlds from seed 10,000 + seed, never the test world): the
mean support rate over t = 20..T. The shipped ``policy.pt`` is the best-scoring
actor; the card records its iteration, the final actor's test figures, its support rate
on as many held-out random worlds (seed 20,000 + seed, which no selection sees) and the
git commit it was trained at.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
import torch.nn.functional as F

from acr_flight import model
from acr_flight.config import ConfigError, MissionConfig
from acr_flight.learn.args import TrainArgs
from acr_flight.learn.networks import SCHEMES, build_nets, scheme_forward
from acr_flight.learn.selection import BestActor
from acr_flight.model.env import VectorEnv


def epsilon_at(args: TrainArgs, iteration: int) -> float:
    """epsilon-greedy schedule of section IV-B: 0.3 minus 1e-4 per iteration, floored."""
    return max(args.eps_min, args.eps_start - args.eps_decay * iteration)


def critic_target(reward, terminal, next_pi, next_q, gamma):
    """y = r + gamma * (1 - terminal) * sum_a pi_target(a|s') Q_target(s', a)."""
    return reward + gamma * (1.0 - terminal) * (next_pi * next_q).sum(-1)


class ReplayBuffer:
    """Preallocated ring of env transitions: (S, A, R, S', alive, alive', terminal, leader)."""

    def __init__(self, size: int, m: int, d: int):
        self.size, self.pos, self.full = size, 0, False
        self.obs = np.zeros((size, m, d), np.float32)
        self.next_obs = np.zeros((size, m, d), np.float32)
        self.actions = np.zeros((size, m), np.int64)
        self.rewards = np.zeros((size, m), np.float32)
        self.alive = np.zeros((size, m), bool)
        self.next_alive = np.zeros((size, m), bool)
        self.terminal = np.zeros((size, m), np.float32)
        self.leader = np.zeros(size, np.int64)

    def fields(self):
        return ("obs", "next_obs", "actions", "rewards", "alive", "next_alive", "terminal", "leader")

    def add(self, **batch):
        n = len(batch["leader"])
        idx = (self.pos + np.arange(n)) % self.size
        for k in self.fields():
            getattr(self, k)[idx] = batch[k]
        self.pos = (self.pos + n) % self.size
        self.full = self.full or self.pos < n

    def sample(self, rng: np.random.Generator, n: int) -> dict[str, torch.Tensor]:
        idx = rng.integers(0, self.size if self.full else self.pos, n)
        return {k: torch.from_numpy(getattr(self, k)[idx]) for k in self.fields()}

    def state(self) -> dict:
        n = self.size if self.full else self.pos
        return {"pos": self.pos, "full": self.full, **{k: getattr(self, k)[:n].copy() for k in self.fields()}}

    def load(self, st: dict):
        self.pos, self.full = st["pos"], st["full"]
        for k in self.fields():
            getattr(self, k)[: len(st[k])] = st[k]


ITERATION_DEFINITION = (
    "one VectorEnv.step of num_envs worlds + one critic/actor update on batch_size env transitions "
    "+ one soft target update (tau)"
)
EXPLORATION = "uniform action with probability epsilon, else a sample from pi; greedy (argmax) at test"


class Trainer:
    """Everything Algorithm 1 holds between iterations, so a checkpoint can restore all of it."""

    def __init__(self, args: TrainArgs, config: MissionConfig):
        if args.scheme not in SCHEMES:
            raise ConfigError(f"unknown scheme {args.scheme!r}; choose one of {', '.join(SCHEMES)}")
        self.args, self.config = args, config
        torch.manual_seed(args.seed)
        self.rng = np.random.default_rng(args.seed)
        self.env = VectorEnv(config, num_envs=args.num_envs, seed=args.seed)
        m, d = self.env.num_agents, self.env.obs_dim
        # Algorithm 1 lines 1-2: actor, critic and their targets.
        self.actor = build_nets(args.scheme, d, comm_layers=args.comm_layers, dense_layers=args.dense_layers)
        self.critic = build_nets(args.scheme, d, comm_layers=args.comm_layers, dense_layers=args.dense_layers)
        self.target_actor = build_nets(args.scheme, d, comm_layers=args.comm_layers, dense_layers=args.dense_layers)
        self.target_critic = build_nets(args.scheme, d, comm_layers=args.comm_layers, dense_layers=args.dense_layers)
        self.target_actor.load_state_dict(self.actor.state_dict())
        self.target_critic.load_state_dict(self.critic.state_dict())
        # Parameter lists are gathered once: walking the modules for them every iteration cost
        # more than the optimiser itself. The fused Adam (one kernel for all tensors) and the
        # foreach clipping do the same arithmetic as the per-tensor loops, several times faster.
        self.params = {
            k: list(getattr(self, k).parameters()) for k in ("actor", "critic", "target_actor", "target_critic")
        }
        self.actor_opt = torch.optim.Adam(self.params["actor"], lr=args.lr, fused=True)
        self.critic_opt = torch.optim.Adam(self.params["critic"], lr=args.lr, fused=True)
        self.buffer = ReplayBuffer(args.buffer_size, m, d)
        self.obs = self.env.reset()
        self.alive = np.ones((args.num_envs, m), bool)
        self.leader = self.rng.integers(0, m, args.num_envs)
        self.episode_return = np.zeros((args.num_envs, m))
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

    def _empty_window(self) -> dict:
        m = self.env.num_agents
        return {
            "returns": np.zeros(m),
            "episodes": 0,
            "critic": torch.zeros(()),
            "actor": torch.zeros(()),
            "updates": 0,
            "support": 0.0,
            "steps": 0,
        }

    # ------------------------------------------------------------ acting (lines 5-7)

    @torch.no_grad()
    def select_actions(self, eps: float) -> np.ndarray:
        logits = scheme_forward(
            self.actor,
            self.args.scheme,
            torch.from_numpy(self.obs),
            torch.from_numpy(self.alive),
            torch.from_numpy(self.leader),
        )
        sampled = torch.distributions.Categorical(logits=logits).sample().numpy()
        explore = self.rng.random(sampled.shape) < eps
        return np.where(explore, self.rng.integers(0, model.NUM_ACTIONS, sampled.shape), sampled)

    def collect(self, eps: float):
        actions = self.select_actions(eps)
        next_obs, reward, done, info = self.env.step(actions)
        real_next = next_obs
        if done.any():
            real_next = next_obs.copy()
            real_next[done] = info["final_obs"]
        next_alive = info["alive"]
        self.buffer.add(
            obs=self.obs,
            next_obs=real_next,
            actions=actions,
            rewards=reward,
            alive=self.alive,
            next_alive=next_alive,
            terminal=(done[:, None] | ~next_alive),
            leader=self.leader,
        )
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

    # ------------------------------------------------------------ learning (lines 9-15)

    def update(self):
        a = self.args
        b = self.buffer.sample(self.rng, a.batch_size)
        mask = b["alive"].float()
        n = mask.sum().clamp(min=1.0)
        with torch.no_grad():
            next_pi = F.softmax(
                scheme_forward(self.target_actor, a.scheme, b["next_obs"], b["next_alive"], b["leader"]), -1
            )
            next_q = scheme_forward(self.target_critic, a.scheme, b["next_obs"], b["next_alive"], b["leader"])
            y = critic_target(b["rewards"] * a.reward_scale, b["terminal"], next_pi, next_q, a.gamma)
        q_all = scheme_forward(self.critic, a.scheme, b["obs"], b["alive"], b["leader"])
        q = q_all.gather(-1, b["actions"].unsqueeze(-1)).squeeze(-1)
        critic_loss = (((y - q) ** 2) * mask).sum() / n
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        torch.nn.utils.clip_grad_norm_(self.params["critic"], a.max_grad_norm, foreach=True)
        self.critic_opt.step()

        logp = F.log_softmax(scheme_forward(self.actor, a.scheme, b["obs"], b["alive"], b["leader"]), -1)
        pi = logp.exp()
        objective = (pi * (q_all.detach() - a.entropy_coef * logp)).sum(-1)
        actor_loss = -(objective * mask).sum() / n
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        torch.nn.utils.clip_grad_norm_(self.params["actor"], a.max_grad_norm, foreach=True)
        self.actor_opt.step()

        with torch.no_grad():
            for net in ("actor", "critic"):
                torch._foreach_lerp_(self.params["target_" + net], self.params[net], a.tau)
        w = self.window
        w["critic"] += critic_loss.detach()
        w["actor"] += actor_loss.detach()
        w["updates"] += 1

    def step(self):
        """One iteration: one batched env step, then (after warm-up) one update."""
        self.collect(epsilon_at(self.args, self.iteration))
        if self.iteration >= self.args.learning_starts:
            self.update()
        self.iteration += 1

    def flush_window(self) -> dict:
        """The metrics row of the iterations since the last flush."""
        w, m = self.window, self.env.num_agents
        per_agent = w["returns"] / max(w["episodes"], 1)
        ups = max(w["updates"], 1)
        row = {
            "iteration": self.iteration,
            "episode_reward_total": float(per_agent.sum()),
            **{f"episode_reward_agent{i}": float(per_agent[i]) for i in range(m)},
            "critic_loss": float(w["critic"]) / ups,
            "actor_loss": float(w["actor"]) / ups,
            "epsilon": epsilon_at(self.args, self.iteration),
            "support_rate": w["support"] / max(w["steps"], 1),
            "episodes": w["episodes"],
        }
        self.window = self._empty_window()
        return row

    # ------------------------------------------------------------ checkpoints

    def state_dict(self) -> dict:
        nets = {k: getattr(self, k).state_dict() for k in ("actor", "critic", "target_actor", "target_critic")}
        return {
            "args": dataclasses.asdict(self.args),
            "config_digest": self.config.digest(),
            **nets,
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "buffer": self.buffer.state(),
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

    def load_state_dict(self, st: dict):
        for k in ("actor", "critic", "target_actor", "target_critic", "actor_opt", "critic_opt"):
            getattr(self, k).load_state_dict(st[k])
        self.buffer.load(st["buffer"])
        self.env.state = st["env_state"]
        self.env.rng.bit_generator.state = st["env_rng"]
        self.rng.bit_generator.state = st["rng"]
        torch.set_rng_state(st["torch_rng"])
        for k in ("obs", "alive", "leader", "episode_return", "iteration", "train_seconds", "window"):
            setattr(self, k, st[k])
        self.selection.best = st.get("best", self.best)
        seen = st.get("config_digests", [st["config_digest"]])
        self.config_digests = seen + [d for d in self.config_digests if d not in seen]
