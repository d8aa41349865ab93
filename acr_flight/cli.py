"""The ``acr`` command line. Each subcommand lives with the code it drives and registers here."""

from __future__ import annotations

import argparse
import logging
import sys
from typing import NoReturn

from acr_flight.config import ConfigError


class _Parser(argparse.ArgumentParser):
    """Bad arguments in one line, as every other bad input is reported (docs/interfaces.md): the
    usage, many lines for some commands, is what ``--help`` is for. Subcommands' parsers are of
    this class too (argparse makes them of their parent's)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="acr",
        description="Train, simulate, fly and replay cooperative CommNet multi-UAV surveillance (ACR).",
    )
    parser.add_argument("--version", action="version", version=f"acr-flight {_version()}")
    loud = parser.add_mutually_exclusive_group()
    loud.add_argument(
        "-v", "--verbose", action="count", default=0, help="log progress (-v) or debug detail (-vv) to stderr"
    )
    loud.add_argument("-q", "--quiet", action="store_true", help="log errors only (default: warnings and errors)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for register in _registrars():
        register(sub)
    return parser


def _version() -> str:
    """The installed distribution's version (a source tree that is not installed says so)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("acr-flight")
    except PackageNotFoundError:
        return "(not installed)"


def _registrars():
    """Each module exposes ``register(subparsers)`` and imports what it runs only when it runs, so
    ``acr --help`` stays fast, an install without an extra still lists every command, and ``acr
    agent`` never imports torch."""
    from importlib import import_module

    return [import_module(name).register for name in _COMMAND_MODULES]


_COMMAND_MODULES = (
    "acr_flight.commands.train",
    "acr_flight.commands.sweep",
    "acr_flight.commands.evaluate",
    "acr_flight.commands.flops",
    "acr_sim.cli",
    "acr_flight.commands.mission",
    "acr_flight.commands.agent",
    "acr_flight.commands.replay",
    "acr_flight.commands.deploy",
    "acr_flight.commands.mesh",
    "acr_flight.commands.export",
)

#: The pyproject extra that installs each optional package a command may need.
EXTRAS = {
    "torch": "train",
    "gymnasium": "train",
    "pettingzoo": "train",
    "tqdm": "train",
    "matplotlib": "viz",
    "rerun": "viz",
    "rerun_cli": "viz",
    "onnx": "export",
    "onnxruntime": "onboard",
    "pyarrow": "viz",  # rerun-sdk's, imported by the recordings (replay/recording.py)
    "ray": "sweep",
    "tensorboardX": "sweep",
}

#: Commands whose own extra holds everything they import: it is the one to name.
COMMAND_EXTRAS = {"export": "export", "sweep": "sweep"}


def missing_extra(command: str, module: str) -> str | None:
    """The extra to install for a command that failed to import ``module`` (None: not ours)."""
    extra = EXTRAS.get(module.partition(".")[0])
    return None if extra is None else COMMAND_EXTRAS.get(command, extra)


def configure_logging(verbose: int, quiet: bool) -> None:
    """One stderr handler on the root logger, set once per process: warnings by default, -v info,
    -vv debug, -q errors only. Only our own packages get more detailed than warnings, so -vv is
    not drowned in third-party debug output."""
    level = logging.ERROR if quiet else {0: logging.WARNING, 1: logging.INFO}.get(verbose, logging.DEBUG)
    logging.basicConfig(level=max(level, logging.WARNING), format="%(levelname)s %(name)s: %(message)s")
    for ours in ("acr_flight", "acr_sim"):
        logging.getLogger(ours).setLevel(level)


def main(argv: list[str] | None = None) -> int:
    """``acr``: its exit status, returned (argparse's, for bad flags or ``--help``, too)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:
        return int(e.code or 0)
    configure_logging(args.verbose, args.quiet)
    try:
        return int(args.func(args) or 0)
    except ConfigError as e:
        print(f"acr: {e}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as e:
        extra = missing_extra(args.command, e.name or "")
        if extra is None:
            raise
        print(f"acr {args.command}: needs {e.name}, not installed: pip install 'acr-flight[{extra}]'", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("acr: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
