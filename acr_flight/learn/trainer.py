"""What every trainer holds between iterations, whatever its algorithm: ``Trainer``.

A trainer is configured once (``TrainArgs``, ``MissionConfig``) and then advanced by ``step()``,
one iteration at a time, by ``learn.run``. This base keeps the parts Algorithm 1 and MAPPO share:
the worlds in flight, the actor and its selection, the loss tallies of the metrics window, and
the half of a checkpoint that holds them. A subclass adds its learner (critics, optimisers, a
buffer or a rollout) and extends ``state_dict`` / ``load_state_dict`` with it.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch

from acr_flight import model
from acr_flight.actor import Scheme
from acr_flight.config import ConfigError, MissionConfig
from acr_flight.learn.args import TrainArgs
from acr_flight.learn.networks import SchemeNets, build_nets, scheme_forward
from acr_flight.learn.selection import BestActor
from acr_flight.learn.worlds import TrainingWorlds
from acr_flight.model.env import VectorEnv

#: Bumped when a checkpoint's layout changes; a checkpoint of another format is refused in one line.
CHECKPOINT_FORMAT = 2


class Trainer:
    """The shared state of a training run. Subclasses say what an iteration does (``step``)."""

    #: what one iteration is, for the policy card
    ITERATION_DEFINITION: str
    #: how the actor explores while training, for the policy card
    EXPLORATION: str
    #: the card's name for the algorithm
    TRAINED_BY: str

    def __init__(self, args: TrainArgs, config: MissionConfig):
        Scheme.parse(args.scheme)
        self.args, self.config = args, config
        torch.manual_seed(args.seed)
        self.rng = np.random.default_rng(args.seed)
        self.worlds = TrainingWorlds(config, args.num_envs, args.seed, self.rng, args.clustered_training_share)
        self.actor = self.new_nets()
        self.iteration = 0
        self.train_seconds = 0.0
        self.losses = self._empty_losses()
        self.selection = BestActor(args, config, self.env)
        self.config_digests = [config.digest()]

    @property
    def env(self) -> VectorEnv:
        """The worlds' env: its ``params``, ``obs_dim`` and ``num_agents`` size the networks and the card."""
        return self.worlds.env

    def new_nets(self) -> SchemeNets:
        """A fresh network of the run's scheme and architecture (an actor, or Algorithm 1's Q)."""
        a = self.args
        return build_nets(
            a.scheme,
            self.env.obs_dim,
            comm_layers=a.comm_layers,
            dense_layers=a.dense_layers,
            leader_shares_layers=a.leader_shares_layers,
        )

    def step(self) -> None:
        raise NotImplementedError

    @torch.no_grad()
    def acting_logits(self) -> torch.Tensor:
        """pi's logits (B, M, actions) for the worlds as they stand: what the agents act on next."""
        w = self.worlds
        obs, alive, leader = (torch.from_numpy(x) for x in (w.obs, w.alive, w.leader))
        return scheme_forward(self.actor, self.args.scheme, obs, alive, leader)

    def exploration_rate(self) -> float:
        """The metrics row's ``epsilon``: the chance of a uniform action instead of a sample from pi."""
        return 0.0

    @property
    def best(self) -> dict:
        return self.selection.best

    def validate(self) -> float:
        return self.selection.validate(self.actor, self.iteration)

    def _empty_losses(self) -> dict[str, Any]:
        # Tallies may be tensors: adding a loss without .item() spares a sync per update.
        return {"critic": 0.0, "actor": 0.0, "updates": 0}

    def tally_losses(self, critic_loss: torch.Tensor, actor_loss: torch.Tensor) -> None:
        self.losses["critic"] += critic_loss.detach()
        self.losses["actor"] += actor_loss.detach()
        self.losses["updates"] += 1

    def flush_window(self) -> dict:
        """The metrics row of the iterations since the last flush."""
        ups = max(self.losses["updates"], 1)
        row = {
            "iteration": self.iteration,
            **self.worlds.flush(),
            "critic_loss": float(self.losses["critic"]) / ups,
            "actor_loss": float(self.losses["actor"]) / ups,
            "epsilon": self.exploration_rate(),
        }
        self.losses = self._empty_losses()
        return row

    def state_dict(self) -> dict[str, Any]:
        return {
            "checkpoint_format": CHECKPOINT_FORMAT,
            "obs_layout_version": model.OBS_LAYOUT_VERSION,
            "args": dataclasses.asdict(self.args),
            "config_digest": self.config.digest(),
            "mdp_params": self.env.params,
            "config_digests": self.config_digests,
            "worlds": self.worlds.state_dict(),
            "actor": self.actor.state_dict(),
            "rng": self.rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
            "iteration": self.iteration,
            "train_seconds": self.train_seconds,
            "losses": self.losses,
            "best": self.best,
        }

    def load_state_dict(self, st: dict[str, Any]) -> None:
        self.worlds.load_state_dict(st["worlds"])
        self.actor.load_state_dict(st["actor"])
        self.rng.bit_generator.state = st["rng"]
        torch.set_rng_state(st["torch_rng"])
        self.iteration, self.train_seconds, self.losses = st["iteration"], st["train_seconds"], st["losses"]
        self.selection.best = st["best"]
        seen = st["config_digests"]
        self.config_digests = seen + [d for d in self.config_digests if d not in seen]


def check_format(st: dict[str, Any], where: object) -> None:
    """Refuse a checkpoint this version cannot restore, in one line."""
    found = st.get("checkpoint_format", 1)
    if found != CHECKPOINT_FORMAT:
        raise ConfigError(
            f"{where}: checkpoint format {found}, this acr-flight resumes format {CHECKPOINT_FORMAT}; "
            "train again, or resume with the version that wrote it"
        )
    layout = st.get("obs_layout_version", 3)  # format-2 checkpoints older than the field were layout 3
    if layout != model.OBS_LAYOUT_VERSION:
        raise ConfigError(
            f"{where}: checkpoint of observation layout {layout}, this acr-flight observes layout "
            f"{model.OBS_LAYOUT_VERSION}; train again, or resume with the version that wrote it"
        )
