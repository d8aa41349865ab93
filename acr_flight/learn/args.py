"""The training settings, declared once: the dataclass is what the trainer reads, and ``acr train`` builds
its flags from the fields marked ``flag`` (help text and lower bound included).

The one module of ``learn`` without torch, so that ``acr`` builds its parser, defaults shown, without
importing torch (an onboard agent's process never does)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

#: Linear layers of the CommNet and DNN, the output layer included (section IV-B: six dense layers).
#: Here, torch-free, so that ``acr train`` checks --comm-layers before torch loads.
DENSE_LAYERS = 6


#: The trainers ``acr train --algorithm`` offers: Algorithm 1 as written, and MAPPO (``learn.mappo``).
ALGORITHMS = ("paper", "mappo")


def _flag(
    default: Any,
    help: str,
    minimum: float | None = None,
    maximum: float | None = None,
    schemes: tuple[str, ...] | None = None,
    **by_algorithm: Any,
) -> Any:
    """A field that ``acr train`` offers as ``--name-with-dashes``; its bounds are checked on construction.

    With ``by_algorithm`` (``paper=..., mappo=...``) the default is None and is resolved per algorithm
    on construction: the two trainers count the same iterations but want different amounts of them.
    ``schemes`` names the only schemes whose networks read the setting (None: every scheme's)."""
    meta = {"flag": True, "help": help, "minimum": minimum, "maximum": maximum, "schemes": schemes}
    meta["by_algorithm"] = by_algorithm
    meta["type"] = type(default if default is not None else next(iter(by_algorithm.values())))
    return field(default=default, metadata=meta)


@dataclass
class TrainArgs:
    scheme: str = "proposed"
    algorithm: str = _flag("paper", f"trainer: {' or '.join(ALGORITHMS)} (paper = Algorithm 1, mappo = learn.mappo)")
    iterations: int = _flag(None, "training iterations (env steps of num_envs worlds)", 1, paper=100_000, mappo=6_000)
    seed: int = _flag(0, "seed of the worlds, the networks and the exploration", 0)
    num_envs: int = _flag(None, "worlds stepped at once by the VectorEnv", 1, paper=8, mappo=256)
    batch_size: int = _flag(64, "paper: env transitions per gradient update", 1)
    buffer_size: int = _flag(50_000, "paper: replay buffer size in env transitions (x M agents)", 1)
    learning_starts: int = _flag(500, "paper: iterations of pure collection before the first update", 0)
    gamma: float = _flag(None, "discount, in [0, 1] (the paper gives none)", 0, 1, paper=0.95, mappo=0.99)
    lr: float = _flag(None, "Adam learning rate", 0, paper=1e-3, mappo=1e-3)
    eps_start: float = 0.3
    eps_decay: float = 1e-4  # per iteration
    eps_min: float = 0.05
    tau: float = 0.01  # soft target update per iteration
    reward_scale: float = 0.02
    entropy_coef: float = _flag(None, "weight of the policy's entropy in the actor loss", 0, paper=0.01, mappo=0.01)
    max_grad_norm: float = _flag(None, "gradient clipping norm", 0, paper=10.0, mappo=0.5)
    rollout_steps: int = _flag(40, "mappo: iterations per rollout (one episode at T = 40)", 1)
    epochs: int = _flag(4, "mappo: passes over each rollout", 1)
    minibatches: int = _flag(8, "mappo: minibatches per pass", 1)
    team_reward_share: float = _flag(
        0.5,
        "mappo: share w of the fleet's mean reward in each agent's training reward, (1 - w) r_m + w mean r "
        "(0: each agent's own eq. 13 alone; 1: one team reward)",
        0,
        1,
    )
    clustered_training_share: float = _flag(
        None,
        "share of the training worlds whose users are drawn in tight groups (users.clusters, docs/model.md), "
        "the rest as the config draws them; validation and selection stay on the config's worlds",
        0,
        1,
        paper=0.0,
        mappo=0.3,
    )
    critic_hidden: int = _flag(128, "mappo: units in each of the centralised critic's two hidden layers", 1)
    clip: float = 0.2  # mappo: PPO ratio clip
    gae_lambda: float = 0.95  # mappo: GAE lambda
    value_coef: float = 0.5  # mappo: weight of the critic's loss
    log_every: int = _flag(None, "iterations between metrics rows", 1, paper=100, mappo=40)
    eval_every: int = _flag(None, "iterations between validations", 1, paper=2000, mappo=400)
    validation_episodes: int = _flag(
        25, "random validation worlds (seed 10,000 + seed) scored every eval_every iterations to pick the actor", 1
    )
    checkpoint_every: int = _flag(None, "iterations between checkpoints", 1, paper=10_000, mappo=400)
    threads: int = _flag(1, "torch CPU threads", 1)
    comm_layers: int = _flag(
        1, "L: CommNet communication layers, eqs. 14-15 at the first L hidden layers (at most dense_layers - 2)", 1
    )
    dense_layers: int = _flag(
        DENSE_LAYERS, "Linear layers of each network, the output included (7 with L = 5: Table III's reading)", 3
    )
    leader_shares_layers: bool = _flag(
        None,
        "proposed: the leader's CommNet runs the members' DNN layers, so that all agents train them and only "
        "its C terms (starting at zero) are the leader's own",
        schemes=("proposed",),
        paper=False,
        mappo=True,
    )

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"--algorithm must be one of {', '.join(ALGORITHMS)}, got {self.algorithm!r}")
        for f in dataclasses.fields(self):
            by_algorithm = f.metadata.get("by_algorithm")
            if by_algorithm and getattr(self, f.name) is None:
                setattr(self, f.name, by_algorithm[self.algorithm])
        for f in dataclasses.fields(self):
            problem = bounds_problem(f, getattr(self, f.name))
            if problem:
                raise ValueError(problem)
        if self.comm_layers > self.dense_layers - 2:
            raise ValueError(
                f"--comm-layers must be at most {self.dense_layers - 2} (--dense-layers - 2): "
                "the hidden layers after the encoder"
            )


def bounds_problem(f: dataclasses.Field, value: Any) -> str | None:
    """Why ``value`` is outside the field's declared bounds, or None."""
    low, high = f.metadata.get("minimum"), f.metadata.get("maximum")
    name = f"--{f.name.replace('_', '-')}"
    if low is not None and high is not None and not low <= value <= high:
        return f"{name} must be in [{low:g}, {high:g}], got {value:g}"
    if low is not None and value < low:
        return f"{name} must be at least {low:g}, got {value:g}"
    if high is not None and value > high:
        return f"{name} must be at most {high:g}, got {value:g}"
    return None


#: Settings only one trainer reads: a card lists a run's own trainer's settings, not the other's.
ONLY_FOR = {
    "paper": ("batch_size", "buffer_size", "learning_starts", "eps_start", "eps_decay", "eps_min", "tau"),
    "mappo": (
        "rollout_steps",
        "epochs",
        "minibatches",
        "team_reward_share",
        "critic_hidden",
        "clip",
        "gae_lambda",
        "value_coef",
    ),
}


def settings_of(args: TrainArgs) -> dict[str, Any]:
    """The settings a run reads, for the policy card."""
    return settings_read(dataclasses.asdict(args), args.algorithm, args.scheme)


def settings_read(settings: dict[str, Any], algorithm: str, scheme: str) -> dict[str, Any]:
    """Those of ``settings`` that a run of ``algorithm`` on ``scheme`` reads: not the other trainer's
    (``ONLY_FOR``), nor one of another scheme's networks (a field's ``schemes``)."""
    other = {name for trainer, names in ONLY_FOR.items() if trainer != algorithm for name in names}
    other |= {f.name for f in dataclasses.fields(TrainArgs) if scheme not in (f.metadata.get("schemes") or [scheme])}
    return {k: v for k, v in settings.items() if k not in other}


def default_text(f: dataclasses.Field) -> str:
    """A flag's default as ``acr train --help`` shows it."""
    by_algorithm = f.metadata.get("by_algorithm")
    if by_algorithm:
        return ", ".join(f"{_shown(v)} with {k}" for k, v in by_algorithm.items())
    return _shown(f.default)


def _shown(value: Any) -> str:
    if isinstance(value, bool):
        return "on" if value else "off"
    return value if isinstance(value, str) else f"{value:,}"


def flag_fields() -> list[dataclasses.Field]:
    """The settings ``acr train`` takes as flags, in declaration order."""
    return [f for f in dataclasses.fields(TrainArgs) if f.metadata.get("flag")]
