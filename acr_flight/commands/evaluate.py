"""``acr evaluate``: the paper's test protocol for the three schemes and the baselines (see acr_flight.evaluate)."""

from __future__ import annotations


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "evaluate",
        help="reproduce section IV: schemes vs random/hover/greedy/oracle on the test protocol",
        description="Run the paper's test protocol (fixed users and non-agent UAVs, EPISODES episodes) for the "
        "schemes whose policy files are in --policies and for the baselines; write OUT/report.md, "
        "OUT/results.json and the figures.",
    )
    p.add_argument("--config", required=True, help="mission config YAML")
    p.add_argument(
        "--policies", required=True, help="folder with proposed.pt, comp1.pt, comp2.pt (missing ones are skipped)"
    )
    p.add_argument("--episodes", type=int, default=25)
    p.add_argument("--out", required=True, help="output folder")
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
    from acr_flight.evaluation.evaluate import main_args

    return main_args(args)
