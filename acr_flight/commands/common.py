"""What several subcommands share: the checks of their input, made before anything starts, each
a one-line error (ConfigError, or argparse's for a flag's ``type=``), exit 2."""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from importlib import import_module
from pathlib import Path

from acr_flight import actor
from acr_flight.config import ConfigError, MissionConfig

#: What ``acr mission run`` and ``acr deploy`` write into ``--out`` besides the .tlogs, and the
#: modules that write the recording and the figure (the ``viz`` extra).
MISSION_FILES = ("summary.json", "mission.rrd", "mission.png", "setpoints.json")
MISSION_WRITERS = ("acr_flight.replay.recording", "acr_flight.replay.mission_png")


def number(kind: type = float, low: float | None = None, high: float | None = None, above: float | None = None):
    """An argparse ``type=``: a finite ``kind`` (int or float) at least ``low``, at most ``high``
    and over ``above``; anything else is argparse's one-line error naming the flag."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not {'an integer' if kind is int else 'a number'}: {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
        if above is not None and not value > above:
            raise argparse.ArgumentTypeError(f"must be over {above:g}, got {text}")
        if low is not None and value < low:
            raise argparse.ArgumentTypeError(f"must be at least {low:g}, got {text}")
        if high is not None and value > high:
            raise argparse.ArgumentTypeError(f"must be at most {high:g}, got {text}")
        return value

    parse.__name__ = kind.__name__  # argparse names the type in its own messages
    return parse


#: A seed of numpy's generators: a non-negative integer.
SEED: Callable[[str], int] = number(int, low=0)
#: A UDP or TCP port.
PORT: Callable[[str], int] = number(int, low=1, high=65535)
#: A speedup, a timeout: a number over zero.
POSITIVE: Callable[[str], float] = number(float, above=0)


def output_dir(path: str | Path, flag: str = "--out") -> Path:
    """``--out``: the folder, made with its parents if missing; a file in its place (or in place
    of a folder above it) is bad input, reported in one line instead of a traceback."""
    out = check_output_dir(path, flag)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"{flag} {out}: cannot make the folder: {e.strerror}") from None
    return out


def check_output_dir(path: str | Path, flag: str = "--out") -> Path:
    """A folder a command will write in, checked without making it: a folder already, or one that
    can be made (the nearest existing folder above is a folder, and writable)."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{flag} {out}: a file is in the way (expected a folder)")
    _writable_above(out, flag, out)
    return out


def check_mission_out(path: str | Path) -> Path:
    """``--out`` of a mission (``acr mission run``, ``acr deploy``), checked without making it:
    a folder that can be written, with no folder where one of ``MISSION_FILES`` goes."""
    out = check_output_dir(path)
    for name in MISSION_FILES:
        output_file(out / name, "--out", given=out)
    return out


def output_file(path: str | Path, flag: str, given: str | Path | None = None) -> Path:
    """A file a command will write, checked before it starts anything: no folder in its place,
    and its folder one that is, or can be made, and written. ``given``: what the flag said, where
    that is the folder the file goes in."""
    target, given = Path(path), given or path
    if target.is_dir():
        raise ConfigError(f"{flag} {given}: {target} is a folder (expected a file there)")
    if target.exists() and not os.access(target, os.W_OK):
        raise ConfigError(f"{flag} {given}: {target} cannot be written")
    _writable_above(target.parent, flag, given)
    return target


def _writable_above(folder: Path, flag: str, given: str | Path) -> None:
    """The nearest existing path at or above ``folder`` is a writable folder."""
    near = folder
    while not near.exists() and near != near.parent:
        near = near.parent
    if not near.is_dir():
        raise ConfigError(f"{flag} {given}: {near} is a file, not a folder")
    if not os.access(near, os.W_OK | os.X_OK):
        raise ConfigError(f"{flag} {given}: {near} cannot be written")


def require(*modules: str) -> None:
    """Import what a command will need later, before it starts anything: a missing optional
    package is then ``acr``'s one line naming the extra to install, not a failure mid-run."""
    for name in modules:
        import_module(name)


def piloted(takeovers: list[dict]) -> str:
    """'uav_1 (mode RTL), uav_3 (mode LOITER)': the vehicles handed over to the pilot in command
    (summary.json's ``taken_over`` records), each in the mode it was in then."""
    return ", ".join(f"{k['uav']} (mode {k['mode']})" for k in takeovers)


def plot_mission_png(summary: dict, extra: dict, cfg, out: Path) -> Path | None:
    """``out/mission.png`` of a flown mission, from its summary and the vehicles' own .tlogs (the
    same picture for ``acr mission run`` and ``acr deploy``); None when no step was flown."""
    from acr_flight.replay.mission_png import plot_mission
    from acr_flight.replay.tlog import read_mission_flight

    if not summary["steps"]:
        return None
    flight = read_mission_flight(out, cfg)
    return plot_mission({**summary, **extra}, cfg.map.width_m, cfg.map.height_m, out / "mission.png", flight)


def load_actor(path: str | Path, config: str | Path | MissionConfig | None = None) -> actor.Actor:
    """``--policy``: an export folder or a ``.onnx`` file in one gives ``OnnxActor`` (no torch); anything
    else is a torch policy file (``load_policy``). With a config, refuse one that does not fit it."""
    path = Path(path)
    if not (path.is_dir() or path.suffix == ".onnx"):
        from acr_flight.learn.policy import load_policy  # torch, imported only here

        return load_policy(path, config)
    if not path.exists():
        raise actor.PolicyMismatch(f"{path}: no such file")
    return actor.OnnxActor(path if path.is_dir() else path.parent, config)
