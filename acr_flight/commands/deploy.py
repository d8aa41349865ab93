"""``acr deploy``: fly the mission loop (``bridge.mission.Mission``) on real PX4 or ArduPilot
endpoints, with the bridge's failsafes, optional MAVLink signing and a dry-run mode.

Exit codes: 0 flown, 1 a link failed mid-mission (the fleet was sent home), 2 refused
before arming anything (bad config or policy, vehicle missing, preflight), 130 stopped by
Ctrl-C or SIGTERM (every vehicle held, then sent home).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from pathlib import Path

import yaml

from acr_flight.config import PAPER_CONFIG, ConfigError, load_config

EXIT_LINK_FAILED, EXIT_REFUSED, EXIT_INTERRUPTED = 1, 2, 130


def register(sub) -> None:
    p = sub.add_parser(
        "deploy",
        help="fly a mission on real PX4 / ArduPilot vehicles, with failsafes",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--config", default=str(PAPER_CONFIG), help="mission config (YAML)")
    p.add_argument("--endpoints", required=True, help="comma-separated MAVLink URLs of the agents (pymavlink)")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), required=True)
    p.add_argument("--policy", required=True, help="policy file")
    p.add_argument(
        "--scheme", choices=("proposed", "comp1", "comp2"), default=None, help="scheme (default: the policy's)"
    )
    p.add_argument("--watch", help="comma-separated URLs of the non-agent UAVs (read-only)")
    p.add_argument("--briefing", help='YAML or JSON {"users": [[x_m, y_m], ...]} in map metres')
    p.add_argument("--out", default="deploy-out", help="folder for summary.json, mission.rrd, setpoints.json")
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="connect, preflight, run the policy once, log the commands it would send; send none",
    )
    p.add_argument(
        "--signing-key-file", help="file holding the 64-hex MAVLink 2 signing key (default: $ACR_SIGNING_KEY if set)"
    )
    p.add_argument(
        "--control",
        choices=("mavsdk", "mavlink"),
        default=None,
        help="PX4: MAVSDK offboard setpoints (default) or pymavlink DO_REPOSITION; "
        "ArduPilot: always pymavlink GUIDED + SET_POSITION_TARGET_GLOBAL_INT",
    )
    p.add_argument(
        "--mavsdk-endpoints",
        help="PX4 with MAVSDK: one MAVSDK URL per agent (a second port of each vehicle, e.g. udpout://127.0.0.1:15540)",
    )
    p.add_argument(
        "--setpoint-hz",
        type=float,
        default=10.0,
        help="offboard stream rate, wall clock (> 2 Hz, and > 2 x speedup against a sped-up sim)",
    )
    p.add_argument(
        "--sim-lockstep", action="store_true", help="the endpoints are `acr sim --lockstep`: the bridge drives sim time"
    )
    p.add_argument("--connect-timeout", type=float, default=15.0, help="seconds to wait for every vehicle")
    p.add_argument("--seed", type=int, default=0, help="leader draw")
    p.set_defaults(func=run_command)


def _urls(text: str | None) -> list[str]:
    return [u for u in (text or "").split(",") if u]


def load_briefing(path: str) -> list[tuple[float, float]]:
    try:
        data = yaml.safe_load(Path(path).read_text())  # YAML is a superset of JSON
    except OSError as e:
        raise ConfigError(f"{path}: cannot read the briefing ({e.strerror})") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not YAML or JSON ({e.__class__.__name__})") from None
    users = data.get("users") if isinstance(data, dict) else None
    try:
        return [(float(x), float(y)) for x, y in users]
    except (TypeError, ValueError):
        raise ConfigError(f'{path}: expected {{"users": [[x_m, y_m], ...]}}') from None


def _terminate(*_) -> None:
    """SIGTERM takes the Ctrl-C path: hold, then RTL."""
    raise KeyboardInterrupt


def run_command(args: argparse.Namespace) -> int:
    from acr_flight.bridge.keys import load_signing_key
    from acr_flight.learn.policy import load_policy

    cfg = load_config(args.config)
    key = load_signing_key(args.signing_key_file)
    policy = load_policy(args.policy, cfg)
    scheme = args.scheme or policy.scheme
    if policy.scheme != scheme:
        raise ConfigError(f"{args.policy}: the policy is for scheme {policy.scheme!r}, not {scheme!r}")
    agents, watch = _urls(args.endpoints), _urls(args.watch)
    if len(agents) != cfg.fleet.num_agents:
        raise ConfigError(f"the config has {cfg.fleet.num_agents} agents but {len(agents)} endpoints were given")
    if len(watch) not in (0, cfg.fleet.num_non_agents):
        raise ConfigError(f"the config has {cfg.fleet.num_non_agents} non-agent UAVs but {len(watch)} --watch URLs")
    control = args.control or ("mavsdk" if args.autopilot == "px4" else "mavlink")
    if args.autopilot == "ardupilot" and control == "mavsdk":
        raise ConfigError("--control mavsdk flies PX4 only; ArduPilot is flown through pymavlink")
    mavsdk_urls = _urls(args.mavsdk_endpoints)
    if control == "mavsdk":
        if key is not None:
            raise ConfigError("MAVSDK-Python cannot sign MAVLink: with a signing key use --control mavlink")
        if len(mavsdk_urls) != len(agents):
            raise ConfigError(f"--control mavsdk needs --mavsdk-endpoints, one per agent ({len(agents)})")
        if args.sim_lockstep:
            raise ConfigError(
                "an offboard setpoint stream cannot run against a lockstep simulator: "
                "run `acr sim --speedup S` and --setpoint-hz above 2 x S"
            )
        if args.setpoint_hz <= 2.0:
            raise ConfigError("--setpoint-hz must be above 2 (PX4 leaves OFFBOARD below that)")
    briefing = load_briefing(args.briefing) if args.briefing else None
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate)
    return Deployment(cfg, policy, scheme, args, agents, watch, key, control, mavsdk_urls, briefing).run()


class Deployment:
    """One ``acr deploy`` run: the mission, its recording and its output files."""

    def __init__(self, cfg, policy, scheme, args, agents, watch, key, control, mavsdk_urls, briefing):
        from acr_flight.bridge.mission import Mission
        from acr_flight.model import MdpParams
        from acr_flight.replay.recording import MissionRecorder

        self.cfg, self.policy, self.scheme, self.args = cfg, policy, scheme, args
        self.control, self.mavsdk_urls, self.briefing = control, mavsdk_urls, briefing
        self.out = Path(args.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.recorder = MissionRecorder(
            self.out / "mission.rrd", MdpParams.from_config(cfg), mission_id=f"deploy-{scheme}-{args.seed}"
        )
        self.mission = Mission(
            cfg,
            policy,
            agents,
            watch,
            lockstep=args.sim_lockstep,
            seed=args.seed,
            scheme=scheme,
            recorder=self.recorder,
            signing_key=key.secret if key is not None else None,
        )
        if args.autopilot == "ardupilot":
            for link in self.mission.agents:
                link.use_setpoints = True
        self.extra = {
            "scheme": scheme,
            "autopilot": args.autopilot,
            "control": control,
            "dry_run": bool(args.dry_run),
            "signed": key is not None,
        }

    def say(self, text: str) -> None:
        print(f"acr deploy: {text}", file=sys.stderr, flush=True)

    def run(self) -> int:
        from acr_flight.bridge.vehicle_link import LinkError

        m = self.mission
        t0 = time.monotonic()
        try:
            try:
                m.connect(self.args.connect_timeout)
                self._settle()
                if self.briefing is not None:
                    for uid, xy in enumerate(self.briefing):
                        m.users.observe(uid, xy, m.clock.now_s())
                    m.event(f"briefing: {len(self.briefing)} users from {self.args.briefing}")
                m.preflight()
                self._users_known()
            except LinkError as e:
                self.say(f"refused, nothing armed: {e}")
                self._finish({"error": str(e), "refused": True})
                return EXIT_REFUSED
            if self.args.dry_run:
                self._dry_run()
                self._finish({})
                return 0
            return self._fly(t0)
        except KeyboardInterrupt:
            self._home("interrupted by the operator")
            self._finish({"interrupted": True, "wall_time_s": time.monotonic() - t0})
            return EXIT_INTERRUPTED
        finally:
            from acr_flight.replay.tlog import read_mission_flight

            m.close()  # the links first: their .tlogs complete
            self.recorder.close(read_mission_flight(self.out, self.cfg))

    def _users_known(self) -> None:
        from acr_flight.bridge.vehicle_link import LinkError

        try:
            self.mission.users.positions(self.mission.p.num_users)
        except RuntimeError as e:
            raise LinkError(f"preflight failed: {e}: give --briefing FILE, or wait for the ground station") from None

    def _settle(self, sim_s: float = 3.0) -> None:
        """GPS_RAW_INT and BATTERY_STATUS come at 1 Hz: give every agent a few seconds to report
        a fix before preflight judges it."""
        from acr_flight.bridge.vehicle_link import LinkError

        m = self.mission
        try:
            m._wait(
                lambda: all(l.telemetry.fix_type >= 3 and l.telemetry.energy_consumed_wh is not None for l in m.agents),
                "position fix",
                sim_s,
                tick_s=0.5,
            )
        except LinkError:
            pass  # preflight names what is missing

    def _fly(self, t0: float) -> int:
        from acr_flight.bridge.vehicle_link import LinkError

        m = self.mission
        try:
            if self.control == "mavsdk":
                from acr_flight.bridge.px4_offboard import Px4Offboard

                m.control = Px4Offboard(self.mavsdk_urls, m.fence, rate_hz=self.args.setpoint_hz)
            m.take_off()
            self.say(f"airborne, flying {m.p.num_steps} steps ({self.scheme}, {self.control})")
            m.fly()
            m.land()
        except LinkError as e:
            self.say(f"link failed: {e}; sending the fleet home")
            self._home(f"link failure: {e}")
            self._finish({"error": str(e), "wall_time_s": time.monotonic() - t0})
            return EXIT_LINK_FAILED
        self._finish({"wall_time_s": time.monotonic() - t0})
        self.say(f"{m.result.steps} steps -> {self.out}/summary.json, {self.out}/mission.rrd")
        return 0

    def _home(self, why: str) -> None:
        """Every agent holds where it is, then returns to launch; landing is watched (a second
        Ctrl-C stops watching, the vehicles keep flying home on their own)."""
        from acr_flight.bridge.vehicle_link import LinkError

        m = self.mission
        m.event(f"{why}: hold, then RTL")
        self.say(f"{why}: every vehicle holds, then returns to launch")
        for i, link in enumerate(m.agents):
            if m.lost[i] or link.telemetry.failed or not link.telemetry.armed:
                continue
            try:
                if m.control is not None:
                    m.control.hold(i)
                else:
                    link.set_mode("LOITER", pump=m.pump)
                m.failsafes.expect(i, "LOITER")
            except LinkError as e:
                m.event(f"uav_{i}: hold not acknowledged ({e})")
        try:
            m.land()
        except KeyboardInterrupt:
            m.event("stopped watching the return home")

    def _dry_run(self) -> None:
        """The first decision, computed on the policy locally (no leader-link frames either)
        and logged as the commands it would send."""
        import numpy as np

        from acr_flight import model

        m, p = self.mission, self.mission.p
        snap = m.snapshot(0, model.Energy.zeros(1, p.num_agents))
        snap.holder = model.allocate_world(p, snap)
        obs = model.observe(p, snap)
        leader = np.array([int(m.rng.integers(p.num_agents)) if self.scheme != "comp2" else 0])  # (B,) index
        actions = self.policy.act(obs, snap.agent_alive, leader)[0]
        targets, res, _ = model.apply_actions(p, snap.agent_xy, snap.res_idx, snap.agent_alive, actions[None])
        would = []
        for i in range(p.num_agents):
            alt = self.cfg.survey_altitude_of(i)
            would.append(f"uav_{i}: arm, take off to {alt:.0f} m")
            if actions[i] >= 8:
                would.append(f"uav_{i}: camera to {p.resolutions_p[res[0, i]]}p (action {actions[i]})")
            else:
                fenced = m.fence.admit(i, *targets[0, i], alt, "dry-run")
                would.append(
                    f"uav_{i}: setpoint ({fenced[0]:.1f}, {fenced[1]:.1f}) m at {fenced[2]:.0f} m (action {actions[i]})"
                )
        for line in would:
            m.event(f"dry run, not sent: {line}")
            self.say(f"dry run, would send: {line}")
        self.extra["would_send"] = would

    def _finish(self, extra: dict) -> None:
        from acr_flight.bridge.mission import write_summary

        m = self.mission
        self.extra["rejected_signature"] = sum(link.rejected_signature for link in m.links)
        self.extra["setpoints_sent"] = sum(1 for s in m.fence.log if s.via != "dry-run")
        if m.control is not None:
            self.extra["offboard_streamed"] = list(m.control.streamed)
        write_summary(m.result, self.out, {**self.extra, **extra})
        (self.out / "setpoints.json").write_text(json.dumps([s.__dict__ for s in m.fence.log]))
