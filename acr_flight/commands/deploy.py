"""``acr deploy``: fly the mission loop (``bridge.mission.Mission``) on real PX4 or ArduPilot
vehicles, one MAVLink URL each, with the bridge's failsafes, optional MAVLink signing and a
dry-run mode. The leader link travels on the radio mesh: ``--mesh URL`` (a simulator's hub,
``acr mesh``), or a hub this process runs for its own agents.

Exit codes: 0 flown and every agent it still commands landed; 1 failed mid-mission (the fleet
was held and sent home); 2 refused before arming anything (bad input, vehicle missing or not
ready, preflight); 3 flown, but an agent is unaccounted for (not seen landed); 130 stopped by
Ctrl-C or SIGTERM (every agent held, then brought home).

The pilot in command wins: a vehicle that changes mode when the bridge did not ask (an RC
switch, another ground station, its own failsafe), disarms in the air or reports EMERGENCY is
handed over for the rest of the mission. The bridge sends it nothing more, on any path, and it
is not unaccounted for; the others fly on.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import yaml

from acr_flight.actor import SCHEMES
from acr_flight.bridge.waits import CONNECT_TIMEOUT_S, LOST_GRACE_S, READY_TIMEOUT_S
from acr_flight.commands.common import MISSION_WRITERS, check_mission_out, piloted, plot_mission_png, require
from acr_flight.config import PAPER_CONFIG, ConfigError, load_config, yaml_problem
from acr_flight.flags import POSITIVE, SEED, add_signing_key_file, number
from acr_flight.launch import sigterm_interrupts

log = logging.getLogger(__name__)


def register(sub) -> None:
    p = sub.add_parser(
        "deploy",
        help="fly a mission on real PX4 / ArduPilot vehicles, with failsafes",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--config", default=str(PAPER_CONFIG), help="mission config (YAML)")
    p.add_argument(
        "--endpoints",
        required=True,
        help="comma-separated MAVLink URLs of the agents, one per vehicle (udpin:0.0.0.0:14540 or "
        "udpin://0.0.0.0:14540; URL#SYSID picks one of several vehicles on one link)",
    )
    p.add_argument(
        "--autopilot",
        choices=("px4", "ardupilot"),
        default=None,
        help="an override, checked against each vehicle's HEARTBEAT "
        "(default: each is flown as the autopilot its HEARTBEAT names)",
    )
    p.add_argument("--policy", required=True, help="policy file")
    p.add_argument("--scheme", choices=SCHEMES, default=None, help="scheme (default: the policy's)")
    p.add_argument("--watch", help="comma-separated URLs of the non-agent UAVs (read-only)")
    p.add_argument(
        "--briefing",
        help='YAML or JSON {"users": [[x_m, y_m], ...]} in map metres (default: the ground station\'s, on the mesh)',
    )
    p.add_argument("--mesh", help="MAVLink URL of the radio mesh's hub (default: a hub run by this process)")
    p.add_argument("--out", default="deploy-out", help="folder for summary.json, mission.rrd, setpoints.json, *.tlog")
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="connect, preflight, run the policy once, log the commands it would send; send none",
    )
    p.add_argument("--require-camera", action="store_true", help="refuse to fly an agent without a MAVLink camera")
    add_signing_key_file(p)
    p.add_argument(
        "--sim-lockstep", action="store_true", help="the endpoints are `acr sim --lockstep`: the bridge drives sim time"
    )
    p.add_argument(
        "--connect-timeout", type=POSITIVE, default=CONNECT_TIMEOUT_S, help="wall seconds to wait for every heartbeat"
    )
    p.add_argument(
        "--ready-timeout",
        type=POSITIVE,
        default=READY_TIMEOUT_S,
        help="seconds of each vehicle's own time to wait for its GPS fix, EKF and home",
    )
    p.add_argument(
        "--lost-grace",
        type=number(float, low=0),
        default=LOST_GRACE_S,
        help="seconds of the landed agents' own time a lost agent is still sent RTL, once the rest are down, "
        "before it is reported unaccounted for",
    )
    p.add_argument("--seed", type=SEED, default=0, help="leader draw")
    p.set_defaults(func=run_command)


def urls(text: str | None) -> list[str]:
    """Comma-separated MAVLink URLs (``URL#SYSID`` picks one vehicle of several on a link), each
    checked (a bad one is a one-line error, exit 2)."""
    from acr_flight.bridge.wire import normalise_url

    out = [u.strip() for u in (text or "").split(",") if u.strip()]
    for u in out:
        normalise_url(u)
    return out


def vehicle_urls(endpoints: str | None, watch: str | None) -> tuple[list[str], list[str]]:
    """The agents' and the watched vehicles' URLs, checked together: a link shared by several
    entries needs a distinct ``#SYSID`` on each (one-line error, exit 2)."""
    from acr_flight.bridge.wire import check_endpoints

    agents, watched = urls(endpoints), urls(watch)
    check_endpoints(agents + watched)
    return agents, watched


def load_briefing(path: str, cfg) -> list[tuple[float, float]]:
    """``--briefing``: every user of the config, each where the map has it (in map metres)."""
    try:
        data = yaml.safe_load(Path(path).read_text())  # YAML is a superset of JSON
    except OSError as e:
        raise ConfigError(f"{path}: cannot read the briefing ({e.strerror})") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not YAML or JSON: {yaml_problem(e)}") from None
    users = data.get("users") if isinstance(data, dict) else None
    shape = f'{path}: expected {{"users": [[x_m, y_m], ...]}}'
    if not isinstance(users, list):
        raise ConfigError(shape)
    try:
        briefing = [(float(x), float(y)) for x, y in users]
    except (TypeError, ValueError):
        raise ConfigError(shape) from None
    if len(briefing) != cfg.users.num_users:
        raise ConfigError(f"{path}: the config has {cfg.users.num_users} users but the briefing lists {len(briefing)}")
    w, h = cfg.map.width_m, cfg.map.height_m
    outside = [i for i, (x, y) in enumerate(briefing) if not (0 <= x <= w and 0 <= y <= h)]
    if outside:
        x, y = briefing[outside[0]]
        raise ConfigError(
            f"{path}: {len(outside)} users outside the map (0..{w:g} x 0..{h:g} m), "
            f"the first user {outside[0]} at ({x:g}, {y:g})"
        )
    return briefing


def run_command(args: argparse.Namespace) -> int:
    from acr_flight.commands.common import load_actor
    from acr_flight.mavlink.signing import load_signing_key

    agents, watch = vehicle_urls(args.endpoints, args.watch)
    if args.mesh:
        urls(args.mesh)
    check_mission_out(args.out)
    cfg = load_config(args.config)
    if len(agents) != cfg.fleet.num_agents:
        raise ConfigError(f"the config has {cfg.fleet.num_agents} agents but {len(agents)} endpoints were given")
    if len(watch) not in (0, cfg.fleet.num_non_agents):
        raise ConfigError(f"the config has {cfg.fleet.num_non_agents} non-agent UAVs but {len(watch)} --watch URLs")
    key = load_signing_key(args.signing_key_file)
    briefing = load_briefing(args.briefing, cfg) if args.briefing else None
    require(*MISSION_WRITERS)  # before anything flies
    policy = load_actor(args.policy, cfg)
    scheme = args.scheme or policy.scheme
    if policy.scheme != scheme:
        raise ConfigError(f"{args.policy}: the policy is for scheme {policy.scheme!r}, not {scheme!r}")
    sigterm_interrupts()
    return Deployment(cfg, policy, scheme, args, agents, watch, key, briefing).run()


class Deployment:
    """One ``acr deploy`` run: the mission, its recording and its output files."""

    def __init__(self, cfg, policy, scheme, args, agents, watch, key, briefing):
        self.cfg, self.policy, self.scheme, self.args = cfg, policy, scheme, args
        self.agents, self.watch, self.key, self.briefing = agents, watch, key, briefing
        self.out = Path(args.out)
        self.extra = {
            "scheme": scheme,
            "autopilot": args.autopilot,
            "dry_run": bool(args.dry_run),
            "signed": key is not None,
        }
        self.flown = False  # a mission flown to its end: mission.png is drawn once its .tlogs are complete

    def say(self, text: str) -> None:
        print(f"acr deploy: {text}", file=sys.stderr, flush=True)

    def run(self) -> int:
        from acr_flight.bridge import lifecycle
        from acr_flight.bridge.mission import Endpoints, FlightRules, Mission
        from acr_flight.bridge.wire import LinkError
        from acr_flight.model import MdpParams
        from acr_flight.replay.recording import MissionRecorder

        self.out.mkdir(parents=True, exist_ok=True)
        recorder = MissionRecorder(
            self.out / "mission.rrd",
            MdpParams.from_config(self.cfg),
            mission_id=f"deploy-{self.scheme}-{self.args.seed}",
        )
        try:
            a = self.args
            endpoints = Endpoints(
                self.agents,
                self.watch,
                a.mesh,
                a.sim_lockstep,
                a.autopilot,
                signing_key=self.key.secret if self.key is not None else None,
                tlog_dir=self.out,
            )
            rules = FlightRules(
                require_camera=a.require_camera, ready_timeout_s=a.ready_timeout, lost_grace_s=a.lost_grace
            )
            m = Mission(self.cfg, self.policy, endpoints, rules, seed=a.seed, scheme=self.scheme, recorder=recorder)
        except LinkError as e:
            recorder.close()
            self.say(f"refused, nothing armed: {e}")
            return lifecycle.EXIT_REFUSED  # the links would not open
        m.events.subscribe(lambda e: self.say(f"{e.uav}: {e.text}") if e.kind == "taken_over" else None)
        try:
            return self._run(m)
        finally:
            from acr_flight.replay.tlog import read_mission_flight

            m.close()  # the links first: their .tlogs complete
            recorder.close(read_mission_flight(self.out, self.cfg))
            if self.flown:
                plot_mission_png(m.summary(), self.extra, self.cfg, self.out)

    def _run(self, m) -> int:
        from acr_flight.bridge import lifecycle

        outcome = lifecycle.fly(
            m,
            briefing=self.briefing,
            connect_timeout_s=self.args.connect_timeout,
            dry_run=self.args.dry_run,
            say=self.say,
        )
        self._finish(m, outcome.record())
        if outcome.exit_code not in (lifecycle.EXIT_FLOWN, lifecycle.EXIT_UNACCOUNTED) or self.args.dry_run:
            return outcome.exit_code
        self.flown = True
        if m.failsafes.piloted:
            records = [k.record() for k in m.failsafes.piloted]
            self.say(f"the pilot in command has {piloted(records)}: the bridge left them alone")
        if m.unaccounted:
            self.say(f"unaccounted for (not seen landed): {', '.join(m.unaccounted)}")
        else:
            files = ", ".join(f"{self.out}/{name}" for name in ("summary.json", "mission.rrd", "mission.png"))
            self.say(f"{m.result.steps} steps -> {files}")
        return outcome.exit_code

    def _finish(self, m, extra: dict) -> None:
        from acr_flight.bridge.record import write_setpoints, write_summary

        self.extra["setpoints_sent"] = sum(1 for s in m.fence.log if s.via != "dry-run")
        write_summary(m.summary(), self.out, {**self.extra, **extra})
        write_setpoints(m.fence.log, self.out)
