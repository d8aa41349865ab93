"""``acr train``: Algorithm 1 for one scheme (see acr_flight.train)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from acr_flight.config import ConfigError


def register(subparsers) -> None:
    from acr_flight.actor import SCHEMES
    from acr_flight.learn.args import TrainArgs

    d = TrainArgs()
    p = subparsers.add_parser(
        "train",
        help="train a scheme's CommNet/DNN actor-critic (paper Algorithm 1)",
        description="Train one scheme. One iteration = one VectorEnv step of --num-envs worlds + one gradient update.",
    )
    p.add_argument("--scheme", required=True, help=f"one of {', '.join(SCHEMES)}")
    p.add_argument("--config", required=True, help="mission config YAML")
    p.add_argument("--iterations", type=int, default=d.iterations)
    p.add_argument("--out", required=True, help="run directory")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    p.add_argument("--checkpoint-every", type=int, default=d.checkpoint_every)
    p.add_argument("--num-envs", type=int, default=d.num_envs)
    p.add_argument("--batch-size", type=int, default=d.batch_size)
    p.add_argument("--buffer-size", type=int, default=d.buffer_size)
    p.add_argument("--learning-starts", type=int, default=d.learning_starts)
    p.add_argument(
        "--gamma",
        type=float,
        default=d.gamma,
        help=f"discount of the critic target (default {d.gamma}; the paper gives none)",
    )
    p.add_argument(
        "--validation-episodes",
        type=int,
        default=d.validation_episodes,
        help="random validation worlds scored every eval_every iterations to pick the shipped actor",
    )
    p.add_argument("--threads", type=int, default=d.threads, help="torch CPU threads")
    p.add_argument("--no-progress", action="store_true", help="no tqdm bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from acr_flight.actor import SCHEMES
    from acr_flight.learn.args import TrainArgs
    from acr_flight.learn.run import train

    if args.scheme not in SCHEMES:
        raise ConfigError(f"unknown scheme {args.scheme!r}; choose one of {', '.join(SCHEMES)}")
    if not Path(args.config).is_file():
        raise ConfigError(f"{args.config}: no such mission config")
    if not 0.0 <= args.gamma <= 1.0:
        raise ConfigError("--gamma must be in [0, 1]")
    for name in (
        "iterations",
        "checkpoint_every",
        "num_envs",
        "batch_size",
        "buffer_size",
        "threads",
        "validation_episodes",
    ):
        if getattr(args, name) < 1:
            raise ConfigError(f"--{name.replace('_', '-')} must be at least 1")
    targs = TrainArgs(
        scheme=args.scheme,
        iterations=args.iterations,
        seed=args.seed,
        num_envs=args.num_envs,
        batch_size=args.batch_size,
        buffer_size=args.buffer_size,
        learning_starts=args.learning_starts,
        gamma=args.gamma,
        validation_episodes=args.validation_episodes,
        checkpoint_every=args.checkpoint_every,
        threads=args.threads,
    )
    try:
        card = train(targs, args.config, args.out, resume=args.resume, progress=not args.no_progress)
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
