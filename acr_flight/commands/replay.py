"""``acr replay FILE.rrd``: open a mission recording in the rerun viewer (shipped in rerun-sdk)."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from acr_flight.config import ConfigError


def register(sub) -> None:
    p = sub.add_parser("replay", help="open a mission recording (.rrd) in the rerun viewer")
    p.add_argument("recording", help="path to mission.rrd")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import rerun  # noqa: F401  (the viewer's package: missing, ``acr`` names the extra that brings it)

    path = Path(args.recording)
    if not path.is_file():
        raise ConfigError(f"{path}: no such recording")
    return subprocess.call([sys.executable, "-m", "rerun", str(path)])
