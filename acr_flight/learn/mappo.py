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
- **A share of the team's reward.** Each agent learns from ``training_rewards``: its own eq. 13
  with ``team_reward_share`` of the fleet's mean mixed in, so that taking a user from a neighbour
  no longer pays the agent as if the fleet had gained one.

One **iteration** is one ``VectorEnv.step`` of ``num_envs`` worlds, as in Algorithm 1, so the
two trainers' iteration counts, logs and checkpoints line up; every ``rollout_steps``-th
iteration ends a rollout and runs the update. The reward is the paper's (eq. 13), mixed with the
fleet's mean as above and scaled by ``reward_scale`` inside the losses only. An agent whose
battery empties ends its own episode (no bootstrap past it), and dead agents are masked out of
every loss.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from acr_flight.config import MissionConfig
from acr_flight.learn import trainer
from acr_flight.learn.args import TrainArgs
from acr_flight.learn.networks import scheme_forward
from acr_flight.learn.worlds import transition_arrays

#: what a rollout keeps of each ``Transition`` (besides the log-probability of the action taken)
KEPT = ("obs", "actions", "rewards", "alive", "ends", "leader", "next_obs")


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


def training_rewards(rewards: torch.Tensor, team_share: float) -> torch.Tensor:
    """Each agent's training reward (..., M): (1 - w) of its own eq. 13 and w of the fleet's mean.

    The mean runs over all M agents, an agent that is down counting 0, so the fleet's share falls
    with every battery that empties. Eq. 13 pays an agent for the users it holds, and allocation
    (C2) gives a user to the highest resolution: on its own reward an agent gains by taking users
    from a neighbour that already held them, which the fleet does not. A share of the team's
    reward makes that trade show its cost to the agent that makes it.
    """
    return (1.0 - team_share) * rewards + team_share * rewards.mean(-1, keepdim=True)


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


class Trainer(trainer.Trainer):
    """MAPPO's learner: the centralised critic, one optimiser for both nets, and the rollout under way."""

    ITERATION_DEFINITION = (
        "one VectorEnv.step of num_envs worlds; every rollout_steps-th iteration ends a rollout and runs "
        "epochs x minibatches PPO updates of actor and centralised critic on it"
    )
    EXPLORATION = "a sample from pi while training (on-policy); greedy (argmax) at test"
    TRAINED_BY = "MAPPO (acr_flight.learn.mappo)"

    def __init__(self, args: TrainArgs, config: MissionConfig):
        super().__init__(args, config)
        n, b, m, d = args.rollout_steps, args.num_envs, self.env.num_agents, self.env.obs_dim
        self.critic = CentralCritic(m, d, args.critic_hidden)
        self.params = list(self.actor.parameters()) + list(self.critic.parameters())
        self.opt = torch.optim.Adam(self.params, lr=args.lr, eps=1e-5)
        self.rollout = transition_arrays((n, b), m, d, KEPT) | {"logp": np.zeros((n, b, m), np.float32)}

    # ------------------------------------------------------------ acting

    def _act(self) -> tuple[np.ndarray, np.ndarray]:
        dist = torch.distributions.Categorical(logits=self.acting_logits())
        actions = dist.sample()
        return actions.numpy(), dist.log_prob(actions).numpy()

    def collect(self) -> None:
        """One env step of every world, stored at its place in the rollout."""
        k = self.iteration % self.args.rollout_steps
        actions, logp = self._act()
        moved = self.worlds.step(actions)
        self.rollout["logp"][k] = logp
        for name in KEPT:
            self.rollout[name][k] = getattr(moved, name)

    # ------------------------------------------------------------ learning

    @torch.no_grad()
    def targets(self, r: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """The finished rollout's advantages and the critic's regression targets, (T, B, M) each:
        GAE over each agent's ``training_rewards`` with the centralised critic's values."""
        a = self.args
        n, b, m = r["actions"].shape
        values = self.critic(r["obs"].flatten(0, 1), r["leader"].flatten()).view(n, b, m)
        next_values = self.critic(r["next_obs"].flatten(0, 1), r["leader"].flatten()).view(n, b, m)
        rewards = training_rewards(r["rewards"], a.team_reward_share) * a.reward_scale
        adv = gae(rewards, values, next_values, r["alive"].float(), r["ends"], a.gamma, a.gae_lambda)
        return adv, adv + values

    def update(self) -> None:
        """PPO's clipped objective on the finished rollout, with the centralised critic's GAE."""
        a = self.args
        r = {k: torch.from_numpy(v) for k, v in self.rollout.items()}
        n, b, _ = r["actions"].shape
        adv, returns = self.targets(r)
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
                self.tally_losses(critic_loss, actor_loss)

    def step(self) -> None:
        """One iteration: one batched env step; the last step of a rollout also runs the update."""
        self.collect()
        self.iteration += 1
        if self.iteration % self.args.rollout_steps == 0:
            self.update()

    # ------------------------------------------------------------ checkpoints

    def state_dict(self) -> dict:
        # only the steps of the rollout under way: none at a rollout's end, where checkpoints fall by default
        under_way = {k: v[: self.iteration % self.args.rollout_steps].copy() for k, v in self.rollout.items()}
        return super().state_dict() | {
            "critic": self.critic.state_dict(),
            "opt": self.opt.state_dict(),
            "rollout": under_way,
        }

    def load_state_dict(self, st: dict) -> None:
        super().load_state_dict(st)
        self.critic.load_state_dict(st["critic"])
        self.opt.load_state_dict(st["opt"])
        for k, v in st["rollout"].items():
            self.rollout[k][: len(v)] = v
