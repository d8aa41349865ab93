"""``acr agent``: one UAV's onboard agent (its companion computer), as its own process."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from acr_flight.commands.common import output_file
from acr_flight.config import PAPER_CONFIG, ConfigError, load_config
from acr_flight.flags import add_signing_key_file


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
    p.add_argument("--mesh-tlog", help="write the mesh link's MAVLink telemetry log here (the leader link, briefings)")
    add_signing_key_file(p, "; the vehicle's link and the mesh's")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """The agent's own process (its log lines go to the CLI's stderr handler); SIGTERM takes the
    Ctrl-C path, as ``acr deploy``'s: hold, then home."""
    from acr_flight.bridge import lifecycle
    from acr_flight.bridge.onboard import OnboardAgent
    from acr_flight.bridge.wire import LinkError, normalise_url
    from acr_flight.commands.common import load_actor
    from acr_flight.launch import sigterm_interrupts
    from acr_flight.mavlink.signing import load_signing_key

    normalise_url(args.endpoint)
    normalise_url(args.mesh)
    output_file(args.report, "--report")
    if args.tlog:
        output_file(args.tlog, "--tlog")
    cfg = load_config(args.config)
    for flag, index in (("--uav", args.uav), ("--leader", args.leader)):
        if not 0 <= index < cfg.fleet.num_agents:
            raise ConfigError(f"{flag} {index} is not an agent of this config (0..{cfg.fleet.num_agents - 1})")
    key = load_signing_key(args.signing_key_file)
    actor = load_actor(args.policy, cfg)
    try:
        agent = OnboardAgent(
            cfg,
            actor,
            args.uav,
            args.endpoint,
            mesh_url=args.mesh,
            autopilot=args.autopilot,
            leader=args.leader,
            report=Path(args.report),
            tlog=Path(args.tlog) if args.tlog else None,
            mesh_tlog=Path(args.mesh_tlog) if args.mesh_tlog else None,
            signing_key=key.secret if key is not None else None,
        )
    except LinkError as e:
        print(f"acr agent: {e}", file=sys.stderr)
        return 2
    sigterm_interrupts()
    try:
        return lifecycle.fly(agent, say=lambda text: print(f"acr agent: {text}", file=sys.stderr, flush=True)).exit_code
    finally:
        agent.close()
