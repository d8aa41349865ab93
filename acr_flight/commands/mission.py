"""``acr mission run``: fly one paper mission through MAVLink, on the simulator or given endpoints."""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

from acr_flight import resources
from acr_flight.config import PAPER_CONFIG, ConfigError, load_config
from acr_flight.launch import free_base_port, start_simulator, stop_process


def register(sub) -> None:
    mission = sub.add_parser("mission", help="fly a surveillance mission through MAVLink")
    msub = mission.add_subparsers(dest="mission_command", metavar="ACTION")
    msub.required = True
    run = msub.add_parser("run", help="fly one mission; starts the simulator unless --endpoints are given")
    run.add_argument("config", nargs="?", default=str(PAPER_CONFIG), help="mission config (YAML)")
    run.add_argument("--scheme", choices=("proposed", "comp1", "comp2"), default="proposed")
    run.add_argument(
        "--policy", help="policy file, or an `acr export --onnx` folder for onnxruntime (default: policies/<scheme>.pt)"
    )
    run.add_argument("--out", required=True, help="output folder for mission.rrd and summary.json")
    run.add_argument("--endpoints", help="comma-separated MAVLink URLs of the agents (default: start the simulator)")
    run.add_argument("--watch", help="comma-separated URLs of the non-agent UAVs (read-only)")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument(
        "--autopilot", choices=("px4", "ardupilot"), default="px4", help="flavour of the simulator this command starts"
    )
    run.add_argument("--base-port", type=int, default=None, help="simulator base port (default: a free one)")
    run.add_argument(
        "--distributed",
        action="store_true",
        help="one `acr agent` process per UAV, the leader link crossing between them over MAVLink "
        "(the simulator then runs free at --speedup)",
    )
    run.add_argument("--speedup", type=float, default=40.0, help="sim seconds per wall second with --distributed")
    run.set_defaults(func=run_command)


def run_command(args: argparse.Namespace) -> int:
    from acr_flight.actor import load_actor
    from acr_flight.bridge.mission import Mission, write_summary
    from acr_flight.bridge.vehicle_link import LinkError
    from acr_flight.replay.tlog import read_mission_flight

    cfg = load_config(args.config)
    policy = load_actor(args.policy or resources.shipped_policy(args.scheme), cfg)
    if policy.scheme != args.scheme:
        raise ConfigError(f"{args.policy}: the policy is for scheme {policy.scheme!r}, not {args.scheme!r}")
    if args.distributed and args.endpoints:
        raise ConfigError("--distributed starts its own simulator; give no --endpoints")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.distributed:  # before any simulator starts: it starts its own, free-running
        return _run_distributed(args, cfg, policy.scheme, out)
    m, k = cfg.fleet.num_agents, cfg.fleet.num_non_agents
    sim = None
    if args.endpoints:
        agents = args.endpoints.split(",")
        watch = args.watch.split(",") if args.watch else []
        lockstep = False
    else:
        base = args.base_port or free_base_port(m + k)
        sim = start_simulator(args.config, base, args.seed, args.autopilot)
        agents = [f"udpin:127.0.0.1:{base + i}" for i in range(m)]
        watch = [f"udpin:127.0.0.1:{base + m + i}" for i in range(k)]
        lockstep = True
    recorder = _recorder(args, cfg, out)
    mission = None
    t0 = time.monotonic()
    try:
        mission = Mission(cfg, policy, agents, watch, lockstep=lockstep, seed=args.seed, recorder=recorder)
        result = mission.run()
    except LinkError as e:
        print(f"acr mission: {e}", file=sys.stderr)
        if mission is not None:
            write_summary(mission.result, out, {"error": str(e), "scheme": args.scheme})
        return 1
    except KeyboardInterrupt:
        print("acr mission: interrupted; returning the fleet home", file=sys.stderr)
        if mission is not None:
            mission.event("interrupted by the operator: RTL")
            mission.land()
            write_summary(mission.result, out, {"scheme": args.scheme, "interrupted": True})
        return 130
    finally:
        if mission is not None:
            mission.close()  # the links first: their .tlogs complete
        recorder.close(read_mission_flight(out, cfg))
        if sim is not None:
            stop_process(sim)
    _report(result, out, args, time.monotonic() - t0)
    return 0


def _recorder(args: argparse.Namespace, cfg, out: Path):
    from acr_flight.model import MdpParams
    from acr_flight.replay.recording import MissionRecorder

    return MissionRecorder(out / "mission.rrd", MdpParams.from_config(cfg), mission_id=f"{args.scheme}-{args.seed}")


def _report(result, out: Path, args: argparse.Namespace, wall: float) -> None:
    from acr_flight.bridge.mission import write_summary
    from acr_flight.replay.mission_png import plot_mission
    from acr_flight.replay.tlog import read_mission_flight

    extra = {"scheme": args.scheme, "seed": args.seed, "wall_time_s": wall}
    write_summary(result, out, extra)
    if result.steps:
        cfg = load_config(args.config)
        flight = read_mission_flight(out, cfg)
        plot_mission({**result.summary(), **extra}, cfg.map.width_m, cfg.map.height_m, out / "mission.png", flight)
    print(
        f"mission: {args.scheme}, {result.steps} steps, {wall:.1f} s wall -> {out}/summary.json, "
        f"{out}/mission.rrd, {out}/mission.png"
    )
    print(f"{'t':>3} {'support':>8} {'res (p)':>8}  users per agent")
    for t in range(0, result.steps, max(1, result.steps // 8)):
        print(f"{t + 1:3d} {result.support_rate[t]:8.2f} {result.mean_resolution[t]:8.0f}  {result.users_per_agent[t]}")
    for e in result.events:
        print(f"  event: {e}")


def _run_distributed(args, cfg, scheme: str, out: Path) -> int:
    """Start the simulator free-running and one ``acr agent`` per UAV, then score their reports."""
    import numpy as np

    from acr_flight.bridge.onboard import merge_reports

    m, k = cfg.fleet.num_agents, cfg.fleet.num_non_agents
    base = args.base_port or free_base_port(m + k)
    leader = int(np.random.default_rng(args.seed).integers(m))
    policy = args.policy or str(resources.shipped_policy(scheme))
    reports = [out / f"agent_{i}.jsonl" for i in range(m)]
    t0 = time.monotonic()
    sim = start_simulator(args.config, base, args.seed, args.autopilot, speedup=args.speedup)
    agents = []
    try:
        for i in range(m):
            agents.append(
                subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "acr_flight.cli",
                        "agent",
                        "--uav",
                        str(i),
                        "--endpoint",
                        f"udpin:127.0.0.1:{base + i}",
                        "--policy",
                        policy,
                        "--config",
                        args.config,
                        "--leader",
                        str(leader),
                        "--report",
                        str(reports[i]),
                    ],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.PIPE,
                    text=True,
                )
            )
        failed = []
        for i, proc in enumerate(agents):
            _, err = proc.communicate(timeout=120 + 4 * cfg.episode.num_steps * cfg.episode.step_s / args.speedup)
            if proc.returncode != 0:
                failed.append(f"uav_{i}: {err.strip().splitlines()[-1] if err.strip() else proc.returncode}")
    except KeyboardInterrupt:
        print("acr mission: interrupted", file=sys.stderr)
        return 130
    finally:
        for proc in agents:
            if proc.poll() is None:
                stop_process(proc)
        stop_process(sim)
    recorder = _recorder(args, cfg, out)
    result = merge_reports(cfg, [r for r in reports if r.exists()], recorder)
    recorder.close()
    result.events.append(f"step 0: leader is uav_{leader}")
    result.events.extend(f"agent failed: {f}" for f in failed)
    _report(result, out, args, time.monotonic() - t0)
    return 1 if failed else 0
