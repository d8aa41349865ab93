"""``acr sim``: run the MAVLink world from a mission config until Ctrl-C (or --duration)."""

from __future__ import annotations

import argparse
import sys
import time

from acr_flight.config import PAPER_CONFIG, load_config
from acr_flight.flags import PORT, POSITIVE, SEED, add_signing_key_file, number
from acr_flight.launch import sigterm_interrupts


def _pair(text: str, n: int) -> tuple[float, ...]:
    parts = text.split(":")
    try:
        if len(parts) != n:
            raise ValueError
        return tuple(float(x) for x in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {n} numbers separated by ':', got {text!r}") from None


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sim",
        help="run the kinematic multirotor simulator that speaks MAVLink 2 (PX4 or ArduPilot)",
        description=(
            "Vehicle i (system id i+1) sends to 127.0.0.1:(P+i); agents first, then non-agent UAVs. "
            "The radio mesh (leader link, ground-station briefings) is a UDP hub of its own."
        ),
    )
    p.add_argument("--config", default=str(PAPER_CONFIG), help="mission config YAML (default: the paper's)")
    clock = p.add_mutually_exclusive_group()
    clock.add_argument("--speedup", type=POSITIVE, default=1.0, help="sim seconds per wall second (default 1)")
    clock.add_argument("--lockstep", action="store_true", help="time advances only on ACR_SIM_CONTROL")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    p.add_argument("--base-port", type=PORT, default=14540, help="vehicle i sends to 127.0.0.1:(P+i)")
    p.add_argument("--local-base-port", type=PORT, default=None, help="vehicle i binds 127.0.0.1:(L+i); default P+1000")
    p.add_argument(
        "--one-port",
        action="store_true",
        help="every vehicle sends to 127.0.0.1:P, as PX4 instances 10 and above do (a client tells them "
        "apart by system id: udpin:127.0.0.1:P#SYSID)",
    )
    p.add_argument("--mesh-port", type=PORT, default=None, help="the mesh hub's UDP port; default P+2000")
    key = p.add_mutually_exclusive_group()
    add_signing_key_file(key)
    key.add_argument(
        "--signing-key",
        default=None,
        metavar="HEX",
        help="the key itself, 64 hex characters (shows in ps and shell history: prefer the file or the variable)",
    )
    p.add_argument("--seed", type=SEED, default=0, help="world seed (users, failures), as the env's")
    p.add_argument("--duration", type=number(float, low=0), default=None, help="stop after this many sim seconds")
    p.add_argument(
        "--packet-loss", type=number(float, low=0, high=100), default=None, help="percent of frames lost on every link"
    )
    p.add_argument(
        "--mesh-loss",
        type=number(float, low=0, high=100),
        default=None,
        metavar="PCT",
        help="percent of datagrams the mesh hub loses (each copy to each member on its own)",
    )
    p.add_argument("--latency-ms", type=number(float, low=0), default=None, help="added one-way latency, sim ms")
    p.add_argument(
        "--link-cut",
        action="append",
        default=[],
        metavar="I:T",
        type=lambda s: _pair(s, 2),
        help="cut vehicle I's link at sim time T s",
    )
    p.add_argument(
        "--battery-fault",
        action="append",
        default=[],
        metavar="I:T:WH",
        type=lambda s: _pair(s, 3),
        help="vehicle I loses WH at sim time T s",
    )
    p.add_argument(
        "--gps-fix-loss",
        action="append",
        default=[],
        metavar="I:T",
        type=lambda s: _pair(s, 2),
        help="vehicle I's GPS loses its fix at sim time T s",
    )
    p.set_defaults(func=run)


def _overrides(args) -> dict:
    sim: dict = {}
    if args.packet_loss is not None:
        sim["packet_loss_pct"] = args.packet_loss
    if args.mesh_loss is not None:
        sim["mesh_loss_pct"] = args.mesh_loss
    if args.latency_ms is not None:
        sim["latency_ms"] = args.latency_ms
    if args.link_cut:
        sim["link_cuts"] = [{"vehicle": int(i), "at_s": t} for i, t in args.link_cut]
    if args.battery_fault:
        sim["battery_faults"] = [{"vehicle": int(i), "at_s": t, "drop_wh": wh} for i, t, wh in args.battery_fault]
    if args.gps_fix_loss:
        sim["gps_fix_losses"] = [{"vehicle": int(i), "at_s": t} for i, t in args.gps_fix_loss]
    return {"sim": sim} if sim else {}


def run(args) -> int:
    from acr_flight.mavlink.signing import load_signing_key, parse_key

    from .mavlink_link import SimError
    from .simulator import Simulator

    try:
        key = (
            parse_key(args.signing_key, "--signing-key")
            if args.signing_key
            else load_signing_key(args.signing_key_file)
        )
        cfg = load_config(args.config, **_overrides(args))
        world = Simulator(
            cfg,
            autopilot=args.autopilot,
            base_port=args.base_port,
            local_base_port=args.local_base_port,
            one_port=args.one_port,
            mesh_port=args.mesh_port,
            lockstep=args.lockstep,
            speedup=args.speedup,
            seed=args.seed,
            signing_key=key.secret if key is not None else None,
        )
    except SimError as e:
        print(f"acr sim: error: {e}", file=sys.stderr)
        return 2
    *vehicles, mesh = world.endpoints()
    for v in vehicles:
        print(
            f"sysid {v['sysid']:3d} {v['role']:<9} {v['flavour']:<9} sends to 127.0.0.1:{v['port']} "
            f"from 127.0.0.1:{v['local_port']}{'' if v['camera'] else ' (no camera)'}",
            flush=True,
        )
    print(
        f"mesh hub on 127.0.0.1:{mesh['port']}: join with udpout:127.0.0.1:{mesh['port']}; "
        f"ground station sysid {mesh['sysid']} briefs there",
        flush=True,
    )
    clock = "lockstep" if args.lockstep else f"speedup {args.speedup:g}x"
    sigterm_interrupts()  # a parent process stopping the sim: as clean an exit as Ctrl-C
    try:
        world.start()  # before the line that says it runs: a Ctrl-C after that line is a clean stop
        print(f"acr sim: {clock}, signing {'on' if key else 'off'}; Ctrl-C to stop", flush=True)
        while args.duration is None or world.now_s < args.duration:
            time.sleep(0.05)
    except KeyboardInterrupt:
        pass
    finally:
        world.stop()
    print(f"acr sim: stopped at sim time {world.now_s:.1f} s", flush=True)
    return 0
