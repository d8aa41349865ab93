"""Algorithm 1's settings (``algorithm1``): the one module of ``learn`` without torch, so that ``acr``
builds its parser, defaults shown, without importing torch (an onboard agent's process never does)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class TrainArgs:
    scheme: str = "proposed"
    iterations: int = 100_000
    seed: int = 0
    num_envs: int = 8
    batch_size: int = 64
    buffer_size: int = 50_000  # env transitions (x M agents)
    learning_starts: int = 500  # iterations of pure collection before the first update
    gamma: float = 0.95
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
    validation_episodes: int = 25  # random worlds per validation (seed 10,000 + seed)
    checkpoint_every: int = 10_000
    threads: int = 1
