"""``acr evaluate``: the paper's test protocol for the three schemes and the baselines (acr_flight.evaluation)."""

from __future__ import annotations

import time

from acr_flight.commands.common import SEED, number, output_dir
from acr_flight.config import PAPER_CONFIG, ConfigError
from acr_flight.resources import shipped_policies


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "evaluate",
        help="reproduce section IV: schemes vs random/hover/greedy/oracle on the test protocol",
        description="Run the paper's test protocol (fixed users and non-agent UAVs, EPISODES episodes) for the "
        "schemes whose policy files are in --policies and for the baselines; write OUT/report.md, "
        "OUT/results.json and the figures.",
    )
    p.add_argument("--config", default=str(PAPER_CONFIG), help="mission config YAML (default: the paper's)")
    p.add_argument(
        "--policies",
        help="folder with proposed.pt, comp1.pt, comp2.pt; missing ones are skipped "
        f"(default: the shipped policies, {shipped_policies()})",
    )
    p.add_argument(
        "--sweep",
        metavar="DIR",
        help="an `acr sweep` folder: evaluate every finished run and aggregate across seeds (mean and 95 %% "
        "interval per scheme) instead of --policies",
    )
    p.add_argument("--episodes", type=number(int, low=1), default=25)
    p.add_argument("--out", required=True, help="output folder (made if missing)")
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument(
        "--training-runs",
        nargs="*",
        default=[],
        metavar="DIR",
        help="`acr train` out dirs (or metrics.csv files) for the training figure",
    )
    p.add_argument(
        "--through-mavlink",
        action="store_true",
        help="also fly every scheme's episodes through the simulator and the MAVLink bridge, "
        "and report both and their difference (about 6 s per episode)",
    )
    p.add_argument(
        "--autopilot",
        choices=("px4", "ardupilot"),
        help="with --through-mavlink: the autopilot the simulator plays and the bridge flies (default px4)",
    )
    p.add_argument("--no-progress", action="store_true", help="no tqdm bar")
    p.set_defaults(func=run)


def run(args) -> int:
    """Bad arguments raise ConfigError, which ``acr`` turns into one line and exit 2: those of the
    flags alone before torch loads."""
    t0 = time.monotonic()  # the command's own wall time is what it prints, loading and figures included
    if args.autopilot is not None and not args.through_mavlink:
        raise ConfigError("--autopilot says which autopilot --through-mavlink flies: give --through-mavlink too")
    not_of_a_sweep = args.policies or args.training_runs or args.through_mavlink or args.config != str(PAPER_CONFIG)
    if args.sweep is not None and not_of_a_sweep:
        raise ConfigError(
            "--sweep takes its runs, config and training curves from the sweep: "
            "no --policies, --config, --training-runs or --through-mavlink"
        )
    out = output_dir(args.out)
    if args.sweep is not None:
        from acr_flight.evaluation.across_seeds import evaluate_sweep

        results, meta = evaluate_sweep(args.sweep, out, args.episodes, args.seed, progress=not args.no_progress)
        print(
            f"acr evaluate: {len(meta['runs'])} runs of {args.sweep} x {meta['episodes']} episodes in "
            f"{time.monotonic() - t0:.1f} s; wrote {out / 'report.md'}, results.json and figures"
        )
        return 0
    from acr_flight.evaluation.evaluate import evaluate

    results, meta = evaluate(
        args.config,
        args.policies or shipped_policies(),
        args.episodes,
        out,
        args.seed,
        args.training_runs,
        progress=not args.no_progress,
        through_mavlink=args.through_mavlink,
        autopilot=args.autopilot or "px4",
    )
    print(
        f"acr evaluate: {meta['episodes']} episodes x {len(results)} controllers in {time.monotonic() - t0:.1f} s; "
        f"wrote {out / 'report.md'}, results.json and figures"
    )
    return 0
