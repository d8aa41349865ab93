"""Which actor a training run ships: the one with the best validation support rate.

Both trainers score their greedy actor every ``eval_every`` iterations on ``validation_episodes``
random worlds drawn from seed 10,000 + seed (never the test world, never the held-out seeds) and
keep the best: the mean support rate over t = 20..T.
"""

from __future__ import annotations

from acr_flight.config import MissionConfig
from acr_flight.learn.args import TrainArgs
from acr_flight.learn.networks import SchemeNets
from acr_flight.learn.policy import Policy
from acr_flight.model.env import VectorEnv
from acr_flight.model.protocol import late_mean, rollout

VALIDATION_SEED_BASE = 10_000


class BestActor:
    """The best-scoring actor so far: ``best`` = {score, iteration, actor (a state_dict copy)}."""

    def __init__(self, args: TrainArgs, config: MissionConfig, env: VectorEnv):
        self.args, self.config = args, config
        self.obs_dim, self.num_agents = env.obs_dim, env.num_agents
        self.best: dict = {"score": -1.0, "iteration": 0, "actor": None}

    def validate(self, actor: SchemeNets, iteration: int) -> float:
        policy = Policy(self.args.scheme, actor, self.obs_dim, self.num_agents)
        sr = rollout(
            policy.act,
            self.config,
            self.args.validation_episodes,
            seed=VALIDATION_SEED_BASE + self.args.seed,
            fixed_layout=False,
        )
        score = late_mean(sr["support_rate"])
        actor.train()
        if score > self.best["score"]:
            copy = {k: v.detach().clone() for k, v in actor.state_dict().items()}
            self.best = {"score": score, "iteration": iteration, "actor": copy}
        return score
