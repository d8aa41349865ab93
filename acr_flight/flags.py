"""The types of the command line's numeric flags (argparse ``type=``), shared by ``acr`` and ``acr
sim``: a value out of range is argparse's one-line error naming the flag, exit 2, before a
command runs."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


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


def add_signing_key_file(parser, also: str = "") -> None:
    """``--signing-key-file``, the same on every command that talks MAVLink: the key is read from
    a file or ``$ACR_SIGNING_KEY``, never given on the command line, where ``ps`` would show it."""
    parser.add_argument(
        "--signing-key-file",
        default=None,
        metavar="FILE",
        help=f"file holding the 64-hex MAVLink 2 signing key (default: $ACR_SIGNING_KEY if set; else unsigned){also}",
    )
