"""Real-time factor of the simulator with 10, 50 and 100 vehicles streaming telemetry.

Each world runs flat out (speedup far above what it can reach) in this process, on one core,
with its default streams (positions, local position and attitude at 10 Hz, the rest at 1 Hz);
a separate process drains every vehicle's port. Prints sim seconds per wall second.
Usage: python bench/sim_scale.py [--seconds S]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import random
import selectors
import socket
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from acr_flight.config import load_config  # noqa: E402
from acr_sim import Simulator  # noqa: E402

_ALL_CORES = set(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else set()


def _drain(ports: list[int], ready, stop, counts) -> None:
    if hasattr(os, "sched_setaffinity") and len(os.sched_getaffinity(0) | _ALL_CORES) > 1:
        os.sched_setaffinity(0, _ALL_CORES - {min(_ALL_CORES)})  # the client off the world's core
    sel = selectors.DefaultSelector()
    socks = []
    for p in ports:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        s.bind(("127.0.0.1", p))
        s.setblocking(False)
        sel.register(s, selectors.EVENT_READ)
        socks.append(s)
    ready.set()
    n = 0
    while not stop.is_set():
        for key, _ in sel.select(0.05):
            try:
                while True:
                    key.fileobj.recv(65535)
                    n += 1
            except BlockingIOError:
                pass
    counts.value = n


def measure(n: int, seconds: float) -> tuple[float, float]:
    cfg = load_config(fleet__num_agents=n, fleet__num_non_agents=0)
    base = random.randrange(20000, 40000)
    ready, stop, counts = mp.Event(), mp.Event(), mp.Value("q", 0)
    drain = mp.Process(target=_drain, args=(list(range(base, base + n)), ready, stop, counts))
    drain.start()
    ready.wait(10)
    world = Simulator(cfg, base_port=base, speedup=10_000.0)
    world.start()
    time.sleep(0.5)
    t0, s0 = time.monotonic(), world.now_s
    time.sleep(seconds)
    rtf = (world.now_s - s0) / (time.monotonic() - t0)
    world.stop()
    stop.set()
    drain.join(10)
    return rtf, counts.value / max(world.now_s, 1e-9) / n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=4.0)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(_ALL_CORES)})  # the world on one core
    print(f"{'vehicles':>8} {'real-time factor':>17} {'datagrams/vehicle/sim-s':>19}")
    for n in (10, 50, 100):
        rtf, rate = measure(n, args.seconds)
        print(f"{n:>8} {rtf:>16.1f}x {rate:>19.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
