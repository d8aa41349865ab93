"""The ``acr`` command line. Each subcommand lives with the code it drives and registers here."""

from __future__ import annotations

import argparse
import sys

from acr_flight.config import ConfigError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="acr",
        description="Train, simulate, fly and replay cooperative CommNet multi-UAV surveillance (ACR).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for register in _registrars():
        register(sub)
    return parser


def _registrars():
    """Each module exposes ``register(subparsers)`` and imports what it runs only when it runs,
    so ``acr --help`` stays fast."""
    from importlib import import_module

    return [import_module(name).register for name in _COMMAND_MODULES]


_COMMAND_MODULES = (
    "acr_flight.commands.train",
    "acr_flight.commands.evaluate",
    "acr_flight.commands.flops",
    "acr_sim.cli",
    "acr_flight.commands.mission",
    "acr_flight.commands.agent",
    "acr_flight.commands.replay",
    "acr_flight.commands.deploy",
    "acr_flight.commands.mesh",
)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ConfigError as e:
        print(f"acr: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("acr: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
