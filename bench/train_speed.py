"""Training speed: iterations per second of Algorithm 1 and the wall time of the paper's 100,000.

One iteration = one VectorEnv step of num_envs worlds + one critic/actor update
+ one soft target update (acr_flight.train). Run: python bench/train_speed.py
[--iterations 2000] [--threads 1] [--scheme proposed comp1 comp2].
"""

from __future__ import annotations

import argparse
import time

import torch

from acr_flight.config import load_config
from acr_flight.train import TrainArgs, Trainer


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--iterations", type=int, default=2000)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--scheme", nargs="+", default=["proposed", "comp1", "comp2"])
    ap.add_argument("--config", default="mission_configs/paper.yaml")
    a = ap.parse_args()
    cfg = load_config(a.config)
    for threads in a.threads:
        torch.set_num_threads(threads)
        for scheme in a.scheme:
            trainer = Trainer(TrainArgs(scheme=scheme, learning_starts=100, threads=threads), cfg)
            for _ in range(200):  # fill the buffer past learning_starts, warm the allocator
                trainer.step()
            t0 = time.perf_counter()
            for _ in range(a.iterations):
                trainer.step()
            dt = (time.perf_counter() - t0) / a.iterations
            print(f"{scheme:9} threads={threads}  {1 / dt:7.1f} it/s  {dt * 1e3:6.2f} ms/it  "
                  f"100,000 iterations: {1e5 * dt / 60:5.1f} min", flush=True)


if __name__ == "__main__":
    main()
