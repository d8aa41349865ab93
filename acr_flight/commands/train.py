"""``acr train``: Algorithm 1 for one scheme (acr_flight.learn.run)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from acr_flight.commands.common import output_dir
from acr_flight.config import PAPER_CONFIG, ConfigError

#: TrainArgs fields set by flags (``--num-envs`` sets ``num_envs``); those that must be at least 1 first.
_COUNTS = ("iterations", "checkpoint_every", "num_envs", "batch_size", "buffer_size", "validation_episodes", "threads")
_FLAGS = (*_COUNTS, "seed", "learning_starts", "gamma")


def register(subparsers) -> None:
    """A flag left out is absent from the namespace and takes TrainArgs' default when training starts:
    TrainArgs lives beside torch, which every ``acr`` start (``acr --help``, each ``acr sim`` child)
    would otherwise import, 20 s and more on a loaded machine."""
    p = subparsers.add_parser(
        "train",
        help="train a scheme's CommNet/DNN actor-critic (paper Algorithm 1)",
        description="Train one scheme. One iteration = one VectorEnv step of --num-envs worlds + one gradient "
        "update. Flags left out take the defaults of acr_flight.learn.algorithm1.TrainArgs.",
        argument_default=argparse.SUPPRESS,
    )
    p.add_argument("--scheme", required=True, help="proposed, comp1 or comp2 (acr_flight.learn.networks.SCHEMES)")
    p.add_argument("--config", default=str(PAPER_CONFIG), help="mission config YAML (default: the paper's)")
    p.add_argument("--iterations", type=int)
    p.add_argument("--out", required=True, help="run folder (made if missing)")
    p.add_argument("--seed", type=int)
    p.add_argument("--resume", action="store_true", default=False, help="continue from OUT/checkpoint.pt")
    p.add_argument("--checkpoint-every", type=int)
    p.add_argument("--num-envs", type=int)
    p.add_argument("--batch-size", type=int)
    p.add_argument("--buffer-size", type=int)
    p.add_argument("--learning-starts", type=int)
    p.add_argument("--gamma", type=float, help="discount of the critic target (the paper gives none; default 0.95)")
    p.add_argument(
        "--validation-episodes",
        type=int,
        help="random validation worlds scored every eval_every iterations to pick the shipped actor",
    )
    p.add_argument("--threads", type=int, help="torch CPU threads")
    p.add_argument("--no-progress", action="store_true", default=False, help="no tqdm bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from acr_flight.learn.algorithm1 import TrainArgs
    from acr_flight.learn.networks import SCHEMES
    from acr_flight.learn.run import train

    if args.scheme not in SCHEMES:
        raise ConfigError(f"unknown scheme {args.scheme!r}; choose one of {', '.join(SCHEMES)}")
    if not Path(args.config).is_file():
        raise ConfigError(f"{args.config}: no such mission config")
    targs = TrainArgs(scheme=args.scheme, **{k: v for k, v in vars(args).items() if k in _FLAGS})
    if not 0.0 <= targs.gamma <= 1.0:
        raise ConfigError("--gamma must be in [0, 1]")
    for name in _COUNTS:
        if getattr(targs, name) < 1:
            raise ConfigError(f"--{name.replace('_', '-')} must be at least 1")
    out = output_dir(args.out)
    try:
        card = train(targs, args.config, out, resume=args.resume, progress=not args.no_progress)
    except KeyboardInterrupt:
        print(f"acr: interrupted; checkpoint saved in {args.out}/checkpoint.pt (continue with --resume)")
        return 130
    proto = card["test_protocol"]
    print(
        json.dumps(
            {
                "policy": str(Path(args.out) / "policy.pt"),
                "iterations": card["iterations"],
                "training_wall_time_s": card["training_wall_time_s"],
                "support_rate_mean_t20_40": round(proto["support_rate_mean_t20_40"], 3),
            }
        )
    )
    return 0
