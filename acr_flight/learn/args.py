"""Algorithm 1's settings, declared once: the dataclass is what the trainer reads, and ``acr train`` builds
its flags from the fields marked ``flag`` (help text and lower bound included).

The one module of ``learn`` without torch, so that ``acr`` builds its parser, defaults shown, without
importing torch (an onboard agent's process never does)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any


def _flag(default: Any, help: str, minimum: float | None = None) -> Any:
    """A field that ``acr train`` offers as ``--name-with-dashes``; ``minimum`` is checked on construction."""
    return field(default=default, metadata={"flag": True, "help": help, "minimum": minimum})


@dataclass
class TrainArgs:
    scheme: str = "proposed"
    iterations: int = _flag(100_000, "training iterations", 1)
    seed: int = _flag(0, "seed of the worlds, the networks and the exploration")
    num_envs: int = _flag(8, "worlds stepped at once by the VectorEnv", 1)
    batch_size: int = _flag(64, "env transitions per gradient update", 1)
    buffer_size: int = _flag(50_000, "replay buffer size in env transitions (x M agents)", 1)
    learning_starts: int = _flag(500, "iterations of pure collection before the first update", 0)
    gamma: float = _flag(0.95, "discount of the critic target, in [0, 1] (the paper gives none)")
    lr: float = 1e-3
    eps_start: float = 0.3
    eps_decay: float = 1e-4  # per iteration
    eps_min: float = 0.05
    tau: float = 0.01  # soft target update per iteration
    reward_scale: float = 0.02
    entropy_coef: float = 0.01  # keeps pi from collapsing onto one action before Q is fit
    max_grad_norm: float = 10.0
    log_every: int = 100
    eval_every: int = 2000
    validation_episodes: int = _flag(
        25, "random validation worlds (seed 10,000 + seed) scored every eval_every iterations to pick the actor", 1
    )
    checkpoint_every: int = _flag(10_000, "iterations between checkpoints", 1)
    threads: int = _flag(1, "torch CPU threads", 1)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            low = f.metadata.get("minimum")
            if low is not None and getattr(self, f.name) < low:
                raise ValueError(f"--{f.name.replace('_', '-')} must be at least {low:g}")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError("--gamma must be in [0, 1]")


def flag_fields() -> list[dataclasses.Field]:
    """The settings ``acr train`` takes as flags, in declaration order."""
    return [f for f in dataclasses.fields(TrainArgs) if f.metadata.get("flag")]
