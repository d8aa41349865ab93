"""Timing several workloads interleaved in rounds, the way every benchmark here compares them.

This host is shared and its speed drifts by up to 2x within a minute, so measuring
one workload after another would skew their ratio. Each round runs every workload
in turn; a drift then hits them alike, and the ratio within a round is what to read.
"""

from __future__ import annotations

import time
from collections.abc import Callable


def time_interleaved(
    tasks: dict[str, Callable[[], object]], rounds: int, *, seconds: float | None = None, calls: int | None = None
) -> dict[str, list[float]]:
    """Seconds per call of each task in each round: every round calls each task in turn,
    for ``seconds`` (over all rounds) or ``calls`` times (per round)."""
    if (seconds is None) == (calls is None):
        raise ValueError("give exactly one of seconds and calls")
    per_call: dict[str, list[float]] = {name: [] for name in tasks}
    for _ in range(rounds):
        for name, task in tasks.items():
            n, start = 0, time.perf_counter()
            while True:
                task()
                n += 1
                elapsed = time.perf_counter() - start
                if (calls is not None and n >= calls) or (seconds is not None and elapsed >= seconds / rounds):
                    break
            per_call[name].append(elapsed / n)
    return per_call
