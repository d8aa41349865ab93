"""Algorithm 1: shared-parameter actor-critic with replay and target networks, CleanRL style.

One **iteration** is one ``VectorEnv.step`` of ``num_envs`` worlds (every agent
acts once) followed by one gradient update of critic and actor on a minibatch
of ``batch_size`` stored env transitions (each with all M agents) and one soft
target update. The paper's 100,000 iterations are 100,000 of these.

As docs/model.md reads Algorithm 1: critic Q(s, .) has one output per action and regresses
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

import numpy as np
import torch
import torch.nn.functional as F

from acr_flight import model
from acr_flight.config import MissionConfig
from acr_flight.learn import trainer
from acr_flight.learn.args import TrainArgs
from acr_flight.learn.networks import scheme_forward
from acr_flight.learn.worlds import Transition, transition_arrays


def epsilon_at(args: TrainArgs, iteration: int) -> float:
    """epsilon-greedy schedule of section IV-B: 0.3 minus 1e-4 per iteration, floored."""
    return max(args.eps_min, args.eps_start - args.eps_decay * iteration)


def critic_target(reward, terminal, next_pi, next_q, gamma):
    """y = r + gamma * (1 - terminal) * sum_a pi_target(a|s') Q_target(s', a)."""
    return reward + gamma * (1.0 - terminal) * (next_pi * next_q).sum(-1)


class ReplayBuffer:
    """Preallocated ring of env transitions, stored field by field as ``Transition`` names them."""

    def __init__(self, size: int, m: int, d: int):
        self.size, self.pos, self.full = size, 0, False
        self.arrays = transition_arrays((size,), m, d)

    def add(self, moved: Transition):
        n = len(moved.leader)
        idx = (self.pos + np.arange(n)) % self.size
        for k, v in self.arrays.items():
            v[idx] = getattr(moved, k)
        self.pos = (self.pos + n) % self.size
        self.full = self.full or self.pos < n

    def sample(self, rng: np.random.Generator, n: int) -> dict[str, torch.Tensor]:
        idx = rng.integers(0, self.size if self.full else self.pos, n)
        return {k: torch.from_numpy(v[idx]) for k, v in self.arrays.items()}

    def state(self) -> dict:
        n = self.size if self.full else self.pos
        return {"pos": self.pos, "full": self.full, **{k: v[:n].copy() for k, v in self.arrays.items()}}

    def load(self, st: dict):
        self.pos, self.full = st["pos"], st["full"]
        for k, v in self.arrays.items():
            v[: len(st[k])] = st[k]


NETS = ("actor", "critic", "target_actor", "target_critic")


class Trainer(trainer.Trainer):
    """Algorithm 1's learner: the critic, both targets, their optimisers and the replay buffer."""

    ITERATION_DEFINITION = (
        "one VectorEnv.step of num_envs worlds + one critic/actor update on batch_size env transitions "
        "+ one soft target update (tau)"
    )
    EXPLORATION = "uniform action with probability epsilon, else a sample from pi; greedy (argmax) at test"
    TRAINED_BY = "Algorithm 1 (acr_flight.learn.algorithm1)"

    def __init__(self, args: TrainArgs, config: MissionConfig):
        super().__init__(args, config)
        # Algorithm 1 lines 1-2: actor (built by the base), critic and their targets.
        self.critic = self.new_nets()
        self.target_actor = self.new_nets()
        self.target_critic = self.new_nets()
        self.target_actor.load_state_dict(self.actor.state_dict())
        self.target_critic.load_state_dict(self.critic.state_dict())
        # Parameter lists are gathered once: walking the modules for them every iteration cost
        # more than the optimiser itself. The fused Adam (one kernel for all tensors) and the
        # foreach clipping do the same arithmetic as the per-tensor loops, several times faster.
        self.params = {k: list(getattr(self, k).parameters()) for k in NETS}
        self.actor_opt = torch.optim.Adam(self.params["actor"], lr=args.lr, fused=True)
        self.critic_opt = torch.optim.Adam(self.params["critic"], lr=args.lr, fused=True)
        self.buffer = ReplayBuffer(args.buffer_size, self.env.num_agents, self.env.obs_dim)

    def exploration_rate(self) -> float:
        return epsilon_at(self.args, self.iteration)

    # ------------------------------------------------------------ acting (lines 5-7)

    def select_actions(self, eps: float) -> np.ndarray:
        sampled = torch.distributions.Categorical(logits=self.acting_logits()).sample().numpy()
        explore = self.rng.random(sampled.shape) < eps
        return np.where(explore, self.rng.integers(0, model.NUM_ACTIONS, sampled.shape), sampled)

    def collect(self, eps: float):
        self.buffer.add(self.worlds.step(self.select_actions(eps)))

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
            y = critic_target(b["rewards"] * a.reward_scale, b["ends"], next_pi, next_q, a.gamma)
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
        self.tally_losses(critic_loss, actor_loss)

    def step(self):
        """One iteration: one batched env step, then (after warm-up) one update."""
        self.collect(epsilon_at(self.args, self.iteration))
        if self.iteration >= self.args.learning_starts:
            self.update()
        self.iteration += 1

    # ------------------------------------------------------------ checkpoints

    def state_dict(self) -> dict:
        nets = {k: getattr(self, k).state_dict() for k in NETS}
        opts = {"actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict()}
        return super().state_dict() | nets | opts | {"buffer": self.buffer.state()}

    def load_state_dict(self, st: dict):
        super().load_state_dict(st)
        for k in (*NETS, "actor_opt", "critic_opt"):
            getattr(self, k).load_state_dict(st[k])
        self.buffer.load(st["buffer"])
