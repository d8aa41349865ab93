"""``acr sweep``: training runs across schemes, seeds and settings on Ray (acr_flight.learn.sweep)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from acr_flight.config import PAPER_CONFIG, ConfigError, load_config


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="train schemes x seeds (x settings) as Ray tasks, resumable; then `acr evaluate --sweep`",
        description="Train every combination of --algorithms, --schemes, --grid point and --seeds, one Ray task "
        "per run, each in OUT/<run id>/ as `acr train --out` writes it, plus TensorBoard events. A failed or "
        "killed run is reported and the others go on; `acr sweep --resume OUT` continues the runs not done, "
        "from their checkpoints. Ctrl-C checkpoints the running runs and stops.",
    )
    p.add_argument("--out", help="sweep folder (made if missing; must not hold a sweep already)")
    p.add_argument(
        "--resume",
        metavar="DIR",
        help="continue the sweep in DIR (its runs not done); with --seeds, add those seeds to it first",
    )
    p.add_argument("--schemes", default="proposed,comp1,comp2", help="comma-separated (default: all three)")
    p.add_argument(
        "--seeds",
        help="comma-separated seeds or a range A-B (default: 0-4); with --resume, seeds to add to the sweep",
    )
    p.add_argument("--algorithms", default="mappo", help="comma-separated: paper (Algorithm 1), mappo")
    p.add_argument(
        "--iterations",
        type=int,
        help="iterations per run (default: each algorithm's own: 100,000 for paper, 6,000 for mappo)",
    )
    p.add_argument("--config", default=str(PAPER_CONFIG), help="mission config YAML (default: the paper's)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a setting of every run: a TrainArgs field (num_envs=4) or a config field (users.num_users=30)",
    )
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2",
        help="a setting to sweep: every run is trained at each value (lr=1e-3,3e-4)",
    )
    p.add_argument("--address", help="an existing Ray cluster (default: a local instance, stopped at the end)")
    p.add_argument("--num-cpus", type=int, help="CPUs of the local Ray instance (default: this machine's)")
    p.add_argument("--no-progress", action="store_true", help="no tqdm bar")
    p.set_defaults(func=run)


def _seeds(text: str) -> tuple[int, ...]:
    try:
        if "-" in text.strip("-"):
            a, b = text.split("-", 1)
            seeds = tuple(range(int(a), int(b) + 1))
        else:
            seeds = tuple(int(s) for s in text.split(","))
    except ValueError:
        raise ConfigError(f"--seeds {text}: expected seeds like 0,1,2 or a range 0-4") from None
    if not seeds or min(seeds) < 0:
        raise ConfigError(f"--seeds {text}: expected seeds of at least 0, at least one (0,1,2 or a range 0-4)")
    return seeds


def _pair(text: str, flag: str) -> tuple[str, str]:
    key, eq, value = text.partition("=")
    if not eq or not key or not value:
        raise ConfigError(f"{flag} {text}: expected KEY=VALUE")
    return key, value


def run(args: argparse.Namespace) -> int:
    from acr_flight.commands.common import output_dir, require

    require("ray", "tensorboardX", "torch")  # before a sweep folder is made: a missing extra writes nothing
    from acr_flight.learn import sweep

    if (args.out is None) == (args.resume is None):
        raise ConfigError("give either --out DIR (a new sweep) or --resume DIR")
    if args.num_cpus is not None and (args.num_cpus < 1 or args.address):
        raise ConfigError("--num-cpus must be at least 1, and sizes only a local instance (not with --address)")
    if args.resume:
        out = Path(args.resume)
        sweep.load_manifest(out)
        if args.seeds is not None:
            added = sweep.add_seeds(out, _seeds(args.seeds))
            print(f"acr sweep: {len(added)} runs added: {', '.join(added) or 'none (those seeds are there)'}")
    else:
        load_config(args.config)
        settings: dict = dict(_pair(s, "--set") for s in args.set)
        if args.iterations is not None:
            if args.iterations < 1:
                raise ConfigError("--iterations must be at least 1")
            settings["iterations"] = args.iterations
        grid = {k: v.split(",") for k, v in (_pair(g, "--grid") for g in args.grid)}
        spec = sweep.SweepSpec(
            schemes=tuple(args.schemes.split(",")),
            seeds=_seeds(args.seeds or "0-4"),
            config=args.config,
            algorithms=tuple(args.algorithms.split(",")),
            settings=settings,
            grid=grid,
        )
        out = output_dir(args.out)
        sweep.create(out, spec)
    try:
        manifest = sweep.run_sweep(out, args.address, args.num_cpus, progress=not args.no_progress)
    except sweep.SweepInterrupted:
        print(f"acr sweep: interrupted; checkpoints kept; continue with: acr sweep --resume {out}", file=sys.stderr)
        return 130
    runs = manifest["runs"]
    not_done = {run_id: r for run_id, r in runs.items() if r["status"] != "done"}
    print(f"acr sweep: {len(runs) - len(not_done)} of {len(runs)} runs done in {out}")
    if not_done:
        for run_id, r in not_done.items():
            e = r["errors"][-1] if r["errors"] else {"type": r["status"], "at_iteration": "?"}
            print(f"acr sweep: {run_id} {r['status']} at iteration {e['at_iteration']} ({e['type']})", file=sys.stderr)
        print(f"acr sweep: continue with: acr sweep --resume {out}", file=sys.stderr)
        return 1
    print(f"acr sweep: next: acr evaluate --sweep {out} --out {out}/evaluation")
    return 0
