"""``acr train``: Algorithm 1 or MAPPO for one scheme (acr_flight.learn.run)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from acr_flight.commands.common import output_dir
from acr_flight.config import PAPER_CONFIG, ConfigError, load_config
from acr_flight.learn.args import default_text, flag_fields


def register(subparsers) -> None:
    """The flags come from TrainArgs (acr_flight.learn.args, torch-free); one left out is absent from the
    namespace and takes TrainArgs' default."""
    p = subparsers.add_parser(
        "train",
        help="train a scheme's CommNet/DNN actor-critic (paper Algorithm 1, or MAPPO)",
        description="Train one scheme. One iteration = one VectorEnv step of --num-envs worlds (Algorithm 1 "
        "follows each with a gradient update, MAPPO updates once per rollout). Flags left out take the "
        "defaults of acr_flight.learn.args.TrainArgs.",
        argument_default=argparse.SUPPRESS,
    )
    p.add_argument("--scheme", required=True, help="proposed, comp1 or comp2 (acr_flight.learn.networks.SCHEMES)")
    p.add_argument("--config", default=str(PAPER_CONFIG), help="mission config YAML (default: the paper's)")
    p.add_argument("--out", required=True, help="run folder (made if missing)")
    p.add_argument("--resume", action="store_true", default=False, help="continue from OUT/checkpoint.pt")
    for f in flag_fields():
        kind = f.metadata["type"]
        p.add_argument(
            f"--{f.name.replace('_', '-')}",
            **({"action": argparse.BooleanOptionalAction} if kind is bool else {"type": kind}),
            help=f"{f.metadata['help']} (default {default_text(f)})",
        )
    p.add_argument("--tensorboard", action="store_true", default=False, help="also write TensorBoard events into OUT")
    p.add_argument("--no-progress", action="store_true", default=False, help="no tqdm bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from acr_flight.actor import SCHEMES
    from acr_flight.learn.args import TrainArgs

    if args.scheme not in SCHEMES:
        raise ConfigError(f"unknown scheme {args.scheme!r}; choose one of {', '.join(SCHEMES)}")
    load_config(args.config)
    flags = {f.name for f in flag_fields()}
    try:
        targs = TrainArgs(scheme=args.scheme, **{k: v for k, v in vars(args).items() if k in flags})
    except ValueError as e:
        raise ConfigError(str(e)) from None
    out = output_dir(args.out)
    from acr_flight.learn.run import train  # torch: only once the input is known to be good

    try:
        card = train(
            targs, args.config, out, resume=args.resume, progress=not args.no_progress, tensorboard=args.tensorboard
        )
    except KeyboardInterrupt:
        print(f"acr: interrupted; checkpoint saved in {args.out}/checkpoint.pt (continue with --resume)")
        return 130
    print(
        json.dumps(
            {
                "policy": str(Path(args.out) / "policy.pt"),
                "iterations": card.iterations,
                "training_wall_time_s": card.training_wall_time_s,
                "support_rate_mean_t20_40": round(card.test_protocol.support_rate_mean_t20_40, 3),
            }
        )
    )
    return 0
