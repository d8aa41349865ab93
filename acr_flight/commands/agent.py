"""``acr agent``: one UAV's onboard agent (its companion computer), as its own process."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from acr_flight.config import PAPER_CONFIG, ConfigError, load_config


def register(sub) -> None:
    p = sub.add_parser("agent", help="run one UAV's onboard agent against its vehicle's MAVLink endpoint")
    p.add_argument(
        "--uav", type=int, required=True, help="agent index I (its survey altitude, its place in the scheme)"
    )
    p.add_argument("--endpoint", required=True, help="MAVLink URL of this UAV's vehicle")
    p.add_argument("--mesh", required=True, help="MAVLink URL of the radio mesh's hub (e.g. udpout:127.0.0.1:P)")
    p.add_argument(
        "--autopilot",
        choices=("px4", "ardupilot"),
        default=None,
        help="an override, checked against the vehicle's HEARTBEAT (default: the autopilot it names)",
    )
    p.add_argument(
        "--policy",
        required=True,
        help="policy file (.pt, runs on torch) or an `acr export --onnx` folder or .onnx file in it (onnxruntime)",
    )
    p.add_argument("--config", default=str(PAPER_CONFIG), help="mission config (YAML)")
    p.add_argument("--leader", type=int, default=0, help="the mission's leader agent (drawn by the mission)")
    p.add_argument("--report", required=True, help="where this agent writes its per-step JSON lines")
    p.add_argument("--tlog", help="write the vehicle link's MAVLink telemetry log here")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """The agent's own process (its log lines go to the CLI's stderr handler)."""
    from acr_flight.bridge import lifecycle
    from acr_flight.bridge.onboard import OnboardAgent
    from acr_flight.bridge.wire import LinkError, normalise_url
    from acr_flight.commands.common import load_actor

    cfg = load_config(args.config)
    if not 0 <= args.uav < cfg.fleet.num_agents:
        raise ConfigError(f"--uav {args.uav} is not an agent of this config (0..{cfg.fleet.num_agents - 1})")
    normalise_url(args.endpoint)
    normalise_url(args.mesh)
    try:
        agent = OnboardAgent(
            cfg,
            load_actor(args.policy, cfg),
            args.uav,
            args.endpoint,
            mesh_url=args.mesh,
            autopilot=args.autopilot,
            leader=args.leader,
            report=Path(args.report),
            tlog=Path(args.tlog) if args.tlog else None,
        )
    except LinkError as e:
        print(f"acr agent: {e}", file=sys.stderr)
        return 2
    try:
        return lifecycle.fly(agent, say=lambda text: print(f"acr agent: {text}", file=sys.stderr, flush=True)).exit_code
    finally:
        agent.close()
