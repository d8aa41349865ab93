"""``acr evaluate``: the paper's test protocol for the three schemes and the baselines (acr_flight.evaluation)."""

from __future__ import annotations

from acr_flight.commands.common import output_dir


def register(subparsers) -> None:
    from acr_flight.config import PAPER_CONFIG
    from acr_flight.resources import shipped_policies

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
        default=str(shipped_policies()),
        help="folder with proposed.pt, comp1.pt, comp2.pt; missing ones are skipped (default: the shipped policies)",
    )
    p.add_argument("--episodes", type=int, default=25)
    p.add_argument("--out", required=True, help="output folder (made if missing)")
    p.add_argument("--seed", type=int, default=0)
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
    p.add_argument("--no-progress", action="store_true", help="no tqdm bar")
    p.set_defaults(func=run)


def run(args) -> int:
    """Bad arguments raise EvaluationError (a ConfigError), which ``acr`` turns into one line and exit 2."""
    from acr_flight.evaluation.evaluate import evaluate

    out = output_dir(args.out)
    results, meta = evaluate(
        args.config,
        args.policies,
        args.episodes,
        out,
        args.seed,
        args.training_runs,
        progress=not args.no_progress,
        through_mavlink=args.through_mavlink,
    )
    print(
        f"acr evaluate: {meta['episodes']} episodes x {len(results)} controllers in {meta['wall_time_s']} s; "
        f"wrote {out / 'report.md'}, results.json and figures"
    )
    return 0
