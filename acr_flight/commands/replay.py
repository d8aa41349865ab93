"""``acr replay``: a mission recording (.rrd) or MAVLink flight logs (.tlog) in rerun's viewer.

    acr replay runs/quick/mission.rrd                 the native viewer (needs a display)
    acr replay runs/quick/mission.rrd --web           rerun's web viewer: prints the URL to open
    acr replay uav_*.tlog non_agent_*.tlog --config C  the same layout from flight logs
    acr replay FLIGHT.tlog ... --save OUT.rrd         write the recording instead of viewing it

The .tlog files come one per vehicle (the bridge's, QGroundControl's, MAVProxy's or an
autopilot's telemetry stream), agents first; ``--config`` puts them on the mission's map
with its users and names.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from acr_flight.commands.common import output_file
from acr_flight.config import ConfigError, load_config
from acr_flight.launch import ProcessOwner


def register(sub) -> None:
    p = sub.add_parser(
        "replay",
        help="view a mission recording (.rrd) or flight logs (.tlog) in rerun, natively or in a browser",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("files", nargs="+", metavar="FILE", help="one mission.rrd, or one or more .tlog files")
    p.add_argument("--web", action="store_true", help="serve rerun's web viewer instead of opening its window")
    p.add_argument(
        "--port", type=int, default=9090, help="web viewer port; the recording goes out on PORT+1 (default 9090)"
    )
    p.add_argument(
        "--bind", default="127.0.0.1", help="address the web viewer listens on (default 127.0.0.1: this machine only)"
    )
    p.add_argument("--config", help="mission config for .tlog files: the mission's map, users and UAV names")
    p.add_argument("--save", metavar="OUT.rrd", help="write the recording made from .tlog files, do not view it")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from acr_flight.replay import viewer

    files = [Path(f) for f in args.files]
    for f in files:
        if not f.is_file():
            raise ConfigError(f"{f}: {'a folder, not a recording or a log' if f.is_dir() else 'no such file'}")
    kinds = {f.suffix.lower() for f in files}
    if kinds == {".rrd"}:
        if len(files) > 1:
            raise ConfigError("give one .rrd recording (or any number of .tlog files)")
        if args.save or args.config:
            raise ConfigError("--save and --config take .tlog files; a .rrd is viewed as it is")
    elif kinds != {".tlog"}:
        raise ConfigError(f"expected one .rrd or .tlog files, got {', '.join(sorted(str(f) for f in files))}")
    if not 0 < args.port < 65535:
        raise ConfigError(f"--port {args.port}: not a port (1-65534; the recording uses PORT+1)")
    if args.save and args.web:
        raise ConfigError("--save writes the recording; --web views one: give one of them")
    if args.save:
        if Path(args.save).suffix.lower() != ".rrd":
            raise ConfigError(f"--save {args.save}: the recording must end in .rrd")
        output_file(args.save, "--save")
    with tempfile.TemporaryDirectory(prefix="acr-replay-") as tmp, ProcessOwner() as owner:
        path = files[0] if kinds == {".rrd"} else _from_tlogs(files, args, Path(tmp))
        if path is None:
            return 0
        try:
            if not args.web:
                return viewer.open_native(path, owner)
            return _serve(viewer.WebViewer(path, owner, bind=args.bind, port=args.port))
        except viewer.ViewerError as e:
            raise ConfigError(str(e)) from None


def _from_tlogs(files: list[Path], args, tmp: Path) -> Path | None:
    """The recording made from the logs: at ``--save`` (then None: nothing to view), else in ``tmp``."""
    from acr_flight.replay.recording import write_flight_recording
    from acr_flight.replay.tlog import TlogError, read_flight

    cfg = load_config(args.config) if args.config else None
    try:
        flight = read_flight(files, cfg)
    except TlogError as e:
        raise ConfigError(str(e)) from None
    out = Path(args.save) if args.save else tmp / "flight.rrd"
    write_flight_recording(out, flight, recording_id="flight-" + "-".join(f.stem for f in files)[:80])
    names = ", ".join(f"{v.name} ({v.source}, {len(v.t_s)} fixes)" for v in flight.vehicles)
    if args.save:
        print(f"acr replay: wrote {out}: {names}")
        return None
    print(f"acr replay: {names}", file=sys.stderr)
    return out


def _serve(web) -> int:
    try:
        web.start()
        print(f"serving {web.path.name}: open {web.url}", flush=True)
        if web.bind not in ("127.0.0.1", "::1", "localhost"):
            print(
                f"  (listening on {web.bind}, ports {web.port} and {web.file_port}: anyone who reaches them sees it)",
                flush=True,
            )
        print("Ctrl-C to stop", flush=True)
        code = web.wait()
        print(f"acr replay: the viewer exited ({code})", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("stopped", flush=True)
        return 0
    finally:
        web.stop()
