"""Training speed: iterations per second of Algorithm 1 and the wall time of the paper's 100,000.

One iteration = one VectorEnv step of num_envs worlds + one critic/actor update
+ one soft target update (acr_flight.train). Run: python bench/train_speed.py
[--iterations 2000] [--rounds 5] [--threads 1 2] [--scheme proposed comp1 comp2].

The schemes are timed interleaved, --iterations / --rounds at a time each, so a
drift in this shared host's speed hits them alike; each row gives the median
round and the fastest (the host's speed when nothing else is running on it).
Target (issue 3): 100,000 iterations in at most 10 minutes.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from _interleave import time_interleaved

from acr_flight.config import load_config
from acr_flight.learn.algorithm1 import TrainArgs, Trainer


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--iterations", type=int, default=2000, help="per scheme, over all rounds")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--scheme", nargs="+", default=["proposed", "comp1", "comp2"])
    ap.add_argument("--config", default="mission_configs/paper.yaml")
    a = ap.parse_args()
    cfg = load_config(a.config)
    per_round = max(a.iterations // a.rounds, 1)
    for threads in a.threads:
        torch.set_num_threads(threads)
        trainers = {s: Trainer(TrainArgs(scheme=s, learning_starts=100, threads=threads), cfg) for s in a.scheme}
        for trainer in trainers.values():
            for _ in range(200):  # fill the buffer past learning_starts, warm the allocator
                trainer.step()
        seconds = time_interleaved({s: t.step for s, t in trainers.items()}, a.rounds, calls=per_round)
        for s, dts in seconds.items():
            med, best = float(np.median(dts)), min(dts)
            print(
                f"{s:9} threads={threads}  {med * 1e3:6.2f} ms/it median ({best * 1e3:5.2f} fastest round)  "
                f"100,000 iterations: {1e5 * med / 60:5.1f} min ({1e5 * best / 60:4.1f})",
                flush=True,
            )


if __name__ == "__main__":
    main()
