"""``acr mission run``: fly one paper mission through MAVLink, on the simulator or given endpoints."""

from __future__ import annotations

import argparse
import logging
import signal
import subprocess
import sys
import time
from pathlib import Path

from acr_flight import resources
from acr_flight.actor import SCHEMES, Scheme
from acr_flight.commands.common import MISSION_WRITERS, check_mission_out, piloted, plot_mission_png, require
from acr_flight.config import PAPER_CONFIG, ConfigError, load_config
from acr_flight.flags import PORT, POSITIVE, SEED, add_signing_key_file
from acr_flight.launch import (
    ProcessOwner,
    check_base_port,
    free_base_port,
    sim_mesh_url,
    start_simulator,
    unblock_stop_signals,
)

log = logging.getLogger(__name__)


def register(sub) -> None:
    mission = sub.add_parser("mission", help="fly a surveillance mission through MAVLink")
    msub = mission.add_subparsers(dest="mission_command", metavar="ACTION")
    msub.required = True
    run = msub.add_parser("run", help="fly one mission; starts the simulator unless --endpoints are given")
    run.add_argument("config", nargs="?", default=str(PAPER_CONFIG), help="mission config (YAML)")
    run.add_argument("--scheme", choices=SCHEMES, default=Scheme.PROPOSED)
    run.add_argument(
        "--policy", help="policy file, or an `acr export --onnx` folder for onnxruntime (default: policies/<scheme>.pt)"
    )
    run.add_argument("--out", required=True, help="output folder for mission.rrd, summary.json and the .tlogs")
    run.add_argument("--endpoints", help="comma-separated MAVLink URLs of the agents (default: start the simulator)")
    run.add_argument("--watch", help="comma-separated URLs of the non-agent UAVs (read-only)")
    run.add_argument(
        "--mesh",
        help="MAVLink URL of the radio mesh's hub "
        "(default: the started simulator's; with --endpoints a hub run by this process)",
    )
    run.add_argument(
        "--briefing",
        help='YAML or JSON {"users": [[x_m, y_m], ...]} in map metres (default: the ground station\'s)',
    )
    run.add_argument("--seed", type=SEED, default=0)
    run.add_argument(
        "--autopilot",
        choices=("px4", "ardupilot"),
        default=None,
        help="with --endpoints an override, checked against each vehicle's HEARTBEAT (default: the autopilot "
        "its HEARTBEAT names); without, the flavour of the simulator this command starts (default px4)",
    )
    run.add_argument("--base-port", type=PORT, default=None, help="simulator base port (default: a free one)")
    run.add_argument(
        "--distributed",
        action="store_true",
        help="one `acr agent` process per UAV, the leader link crossing between them over the radio mesh "
        "(the simulator then runs free at --speedup)",
    )
    run.add_argument("--speedup", type=POSITIVE, default=40.0, help="sim seconds per wall second with --distributed")
    add_signing_key_file(run, "; the simulator and agents this command starts sign with it too")
    run.set_defaults(func=run_command)


def run_command(args: argparse.Namespace) -> int:
    """Everything that can be checked is, before anything starts; then one owner holds every
    process the mission starts, and stops each on any way out (Ctrl-C and SIGTERM included)."""
    from acr_flight.commands.common import load_actor
    from acr_flight.commands.deploy import load_briefing, urls, vehicle_urls
    from acr_flight.mavlink.signing import load_signing_key

    if args.distributed and args.endpoints:
        raise ConfigError("--distributed starts its own simulator; give no --endpoints")
    agents, watch = vehicle_urls(args.endpoints, args.watch)
    if args.mesh:
        urls(args.mesh)
    out = check_mission_out(args.out)
    cfg = load_config(args.config)
    if args.endpoints and len(agents) != cfg.fleet.num_agents:
        raise ConfigError(f"the config has {cfg.fleet.num_agents} agents but {len(agents)} endpoints were given")
    if args.base_port is not None:
        check_base_port(args.base_port, cfg.num_uavs)
    briefing = load_briefing(args.briefing, cfg) if args.briefing else None
    key = load_signing_key(args.signing_key_file)
    secret = key.secret if key is not None else None
    require(*MISSION_WRITERS)
    policy = load_actor(args.policy or resources.shipped_policy(args.scheme), cfg)
    if policy.scheme != args.scheme:
        raise ConfigError(f"{args.policy}: the policy is for scheme {policy.scheme!r}, not {args.scheme!r}")
    out.mkdir(parents=True, exist_ok=True)
    with ProcessOwner() as owner:
        if args.distributed:  # it starts its own simulator, free-running
            return _run_distributed(args, cfg, policy.scheme, out, owner, secret)
        return _run_central(args, cfg, policy, out, agents, watch, briefing, owner, secret)


def _key_args(args) -> tuple[str, ...]:
    """What the processes this command starts are told of the signing key: its file, if one was
    given (else they read the same $ACR_SIGNING_KEY); never the key itself."""
    return ("--signing-key-file", str(Path(args.signing_key_file).resolve())) if args.signing_key_file else ()


def _extra(args, secret: bytes | None) -> dict:
    """What summary.json says of how the mission was asked for, central or distributed."""
    return {"scheme": args.scheme, "seed": args.seed, "autopilot": args.autopilot, "signed": secret is not None}


def _run_central(args, cfg, policy, out: Path, agents: list[str], watch: list[str], briefing, owner, secret) -> int:
    from acr_flight.bridge import lifecycle
    from acr_flight.bridge.mission import Endpoints, Mission
    from acr_flight.bridge.record import write_setpoints
    from acr_flight.bridge.wire import LinkError
    from acr_flight.replay.tlog import read_mission_flight

    m, k = cfg.fleet.num_agents, cfg.fleet.num_non_agents
    t0 = time.monotonic()
    recorder = _recorder(args, cfg, out)
    sim = mission = None
    extra = _extra(args, secret)
    try:
        if not agents:
            base = args.base_port or free_base_port(m + k)
            sim = owner.own(start_simulator(args.config, base, args.seed, args.autopilot or "px4", _key_args(args)))
            agents = [f"udpin:127.0.0.1:{base + i}" for i in range(m)]
            watch = [f"udpin:127.0.0.1:{base + m + i}" for i in range(k)]
        mesh_url = args.mesh or (sim_mesh_url(base) if sim is not None else None)
        try:
            links = Endpoints(agents, watch, mesh_url, sim is not None, args.autopilot, secret, tlog_dir=out)
            mission = Mission(cfg, policy, links, seed=args.seed, recorder=recorder)
        except LinkError as e:
            print(f"acr mission: refused, nothing armed: {e}", file=sys.stderr)
            return lifecycle.EXIT_REFUSED
        if sim is not None:
            sim.wait_ready()  # the links listen: a simulator that cannot run says why at once
        mission.events.subscribe(_say_takeover)
        outcome = lifecycle.fly(mission, briefing=briefing, say=_say)
    finally:
        if mission is not None:
            write_setpoints(mission.fence.log, out)
            mission.close()  # the links first: their .tlogs complete
        recorder.close(read_mission_flight(out, cfg) if mission is not None else None)
        owner.stop()  # done with: not left running while the report is made
    return _finish(mission.summary(), out, extra, outcome, cfg, t0)


def _finish(summary: dict, out: Path, extra: dict, outcome, cfg, t0: float) -> int:
    """summary.json with how the mission ended (``lifecycle.Outcome``), and for a mission flown
    mission.png and the table: what every ``acr mission run`` writes last; returns the exit code."""
    from acr_flight.bridge import lifecycle
    from acr_flight.bridge.record import write_summary

    extra = extra | outcome.record() | {"wall_time_s": round(time.monotonic() - t0, 2)}
    if outcome.exit_code not in (lifecycle.EXIT_FLOWN, lifecycle.EXIT_UNACCOUNTED):
        write_summary(summary, out, extra)
        return outcome.exit_code
    _report(summary, out, extra, cfg)
    return outcome.exit_code


def _say(text: str) -> None:
    if not text.startswith("airborne"):
        print(f"acr mission: {text}", file=sys.stderr, flush=True)


def _recorder(args: argparse.Namespace, cfg, out: Path):
    from acr_flight.model import MdpParams
    from acr_flight.replay.recording import MissionRecorder

    return MissionRecorder(out / "mission.rrd", MdpParams.from_config(cfg), mission_id=f"{args.scheme}-{args.seed}")


def _report(summary: dict, out: Path, extra: dict, cfg) -> None:
    from acr_flight.bridge.record import write_summary

    write_summary(summary, out, extra)
    plot_mission_png(summary, extra, cfg, out)
    print(
        f"mission: {extra['scheme']}, {summary['steps']} steps, {extra.get('wall_time_s', 0):.1f} s wall -> "
        f"{out}/summary.json, {out}/mission.rrd, {out}/mission.png"
    )
    print(f"{'t':>3} {'support':>8} {'res (p)':>8}  users per agent")
    for t in range(0, summary["steps"], max(1, summary["steps"] // 8)):
        print(
            f"{t + 1:3d} {summary['support_rate'][t]:8.2f} {summary['mean_resolution'][t]:8.0f}  "
            f"{summary['users_per_agent'][t]}"
        )
    for e in summary["events"]:
        print(f"  event: {_event_line(e)}")
    if summary.get("taken_over"):
        print(f"  the pilot in command has: {piloted(summary['taken_over'])}")
    if summary.get("unaccounted"):
        print(f"  unaccounted for (not seen landed): {', '.join(summary['unaccounted'])}")


def _say_takeover(e) -> None:
    if e.kind == "taken_over":
        print(f"acr mission: {e.uav}: {e.text}", file=sys.stderr, flush=True)


def _event_line(e: dict) -> str:
    where = " ".join(x for x in (f"step {e['step']}" if e.get("step") is not None else "", e.get("uav") or "") if x)
    return f"{where}: {e['text']}" if where else e["text"]


def _run_distributed(args, cfg, scheme: str, out: Path, owner, secret) -> int:
    """Start the simulator free-running (with its mesh hub) and one ``acr agent`` per UAV, and
    hear the non-agent UAVs read-only as the central run's ``--watch`` does (their .tlogs give
    mission.rrd their tracks); then write the central run's files from the agents' reports
    (``merge_reports``). Ctrl-C or SIGTERM: every agent holds, then comes home (a second one stops
    watching), and the files are written as the central run writes them, exit 130."""
    import numpy as np

    from acr_flight.bridge import lifecycle
    from acr_flight.bridge.fleet import Fleet
    from acr_flight.bridge.onboard import distributed_outcome, merge_reports
    from acr_flight.bridge.record import links_record, write_setpoints
    from acr_flight.bridge.vehicle import watched_vehicle
    from acr_flight.bridge.waits import CONNECT_TIMEOUT_S
    from acr_flight.bridge.wire import Refusal
    from acr_flight.replay.tlog import read_mission_flight

    m, k = cfg.fleet.num_agents, cfg.fleet.num_non_agents
    base = args.base_port or free_base_port(m + k)
    leader = int(np.random.default_rng(args.seed).integers(m)) if Scheme(scheme).has_leader else None
    reports = [out / f"agent_{i}.jsonl" for i in range(m)]
    for report in reports:  # an earlier mission's report in this folder is not this one's
        report.unlink(missing_ok=True)
    t0 = time.monotonic()
    recorder = _recorder(args, cfg, out)  # before the simulator: a recording that cannot open starts nothing
    watched = [
        watched_vehicle(cfg, j, f"udpin:127.0.0.1:{base + m + j}", out, link_id=m + j, signing_key=secret)
        for j in range(k)
    ]
    watch = Fleet([], watched, lockstep=False)
    budget_s = 300 + 4 * cfg.episode.num_steps * cfg.episode.step_s / args.speedup
    sim = None
    agents: list[subprocess.Popen] = []
    late: list[int] = []
    interrupted, refused = False, ""
    try:
        try:
            sim = owner.own(
                start_simulator(args.config, base, args.seed, args.autopilot or "px4", _key_args(args), args.speedup)
            )
            sim.wait_ready()
            watch.connect(CONNECT_TIMEOUT_S)
            watch.request_streams()
            for i in range(m):
                agents.append(owner.start(lambda i=i: _start_agent(args, i, base, scheme, leader, out)))
            late = _await_agents(agents, watch, budget_s)
        except Refusal as e:
            refused = str(e)
            _say(f"refused, nothing armed: {e}")
        except KeyboardInterrupt:
            interrupted = True
            _say("interrupted by the operator: every agent holds, then comes home")
            for proc in agents:
                proc.terminate()  # SIGTERM: the agent's Ctrl-C path
            try:
                _await_agents(agents, watch, budget_s)
            except KeyboardInterrupt:
                _say("stopped watching the return home")
    finally:
        watch.close()
        owner.stop()  # the agents still running, then the simulator
    try:
        merged = merge_reports(
            cfg, [r for r in reports if r.exists()], recorder, leader=leader, links=[links_record([], watched)]
        )
        write_setpoints(merged.setpoints, out)
    finally:
        recorder.close(read_mission_flight(out, cfg))
    codes = {f"uav_{i}": proc.returncode for i, proc in enumerate(agents)}
    why = {}  # each failed agent's last word (after Ctrl-C every agent was stopped: none failed)
    for i, proc in enumerate(agents if not interrupted else []):
        if i in late:
            why[f"uav_{i}"] = f"still flying after {budget_s:.0f} s: stopped"
        elif proc.returncode not in (lifecycle.EXIT_FLOWN, lifecycle.EXIT_UNACCOUNTED):
            why[f"uav_{i}"] = _last_line(out / f"agent_{i}.log") or f"exit status {proc.returncode}"
    for name, text in why.items():
        _say(f"{name}: {text}")
    if refused:
        outcome = lifecycle.Outcome(lifecycle.EXIT_REFUSED, error=refused, refused=True)
    else:
        outcome = distributed_outcome(codes, why, interrupted, merged.result.unaccounted)
    extra = _extra(args, secret) | {"distributed": True}
    return _finish(merged.summary(), out, extra, outcome, cfg, t0)


def _start_agent(args, i: int, base: int, scheme: str, leader: int | None, out: Path) -> subprocess.Popen:
    """``acr agent`` for UAV ``i``, its links' .tlogs named as the central run's, its log lines in
    ``agent_I.log``. It ignores SIGINT: the operator's Ctrl-C at a terminal reaches it through this
    process only, once (SIGTERM, its Ctrl-C path), while it stays in this process's group."""
    cmd = [sys.executable, "-m", "acr_flight.cli", "agent", "--uav", str(i), "--config", args.config]
    cmd += ["--endpoint", f"udpin:127.0.0.1:{base + i}", "--mesh", args.mesh or sim_mesh_url(base)]
    cmd += ["--policy", args.policy or str(resources.shipped_policy(scheme)), "--leader", str(leader or 0)]
    cmd += ["--report", str(out / f"agent_{i}.jsonl"), "--tlog", str(out / f"uav_{i}.tlog")]
    cmd += ["--mesh-tlog", str(out / f"mesh_uav_{i}.tlog")]
    cmd += ["--autopilot", args.autopilot] if args.autopilot else []
    cmd += _key_args(args)
    with (out / f"agent_{i}.log").open("w") as log_file:
        return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=log_file, preexec_fn=_ignore_sigint)


def _ignore_sigint() -> None:
    """Run in an agent's process before it starts: the operator's Ctrl-C is this process's to pass
    on; SIGTERM, held back while the agent was being started, reaches it again."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    unblock_stop_signals()


def _await_agents(agents: list[subprocess.Popen], watch, budget_s: float) -> list[int]:
    """Hear the watched links until every agent has exited, for at most ``budget_s`` of wall time;
    returns the indices of the agents still running then."""
    end = time.monotonic() + budget_s
    while any(proc.poll() is None for proc in agents) and time.monotonic() < end:
        watch.pump()
        time.sleep(0.05)
    return [i for i, proc in enumerate(agents) if proc.poll() is None]


def _last_line(path: Path) -> str:
    """The last line a process wrote to its log (empty if none)."""
    lines = path.read_text(errors="replace").strip().splitlines() if path.exists() else []
    return lines[-1] if lines else ""
