"""Training speed: per-iteration cost of both trainers, and MAPPO's time to the support target.

Part 1 times one iteration (one VectorEnv step of num_envs worlds, plus that trainer's share of
its updates) of Algorithm 1 and of MAPPO, interleaved in rounds so that a drift of this shared
host's speed hits both alike, and gives the wall time of the paper's 100,000 Algorithm 1 iterations
beside that of MAPPO's default run.

Part 2 (``--to-target``) trains MAPPO on one thread and validates the greedy actor every
``eval_every`` iterations on ``--worlds`` random worlds (seed 10,000 + seed, as training's
selection does): it prints the wall time at which the mean support over t = 20..T first reaches
``--target`` (issue 14: 0.80 within 5 minutes), or the best figure reached within ``--budget-s``.

    python bench/train_speed.py [--scheme proposed] [--threads 1] [--to-target] [--budget-s 300]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from _interleave import time_interleaved

from acr_flight.config import load_config
from acr_flight.learn import algorithm1, mappo
from acr_flight.learn.args import TrainArgs


def per_iteration(a: argparse.Namespace, cfg) -> None:
    for threads in a.threads:
        torch.set_num_threads(threads)
        trainers = {}
        for s in a.scheme:
            trainers[f"paper {s}"] = algorithm1.Trainer(TrainArgs(scheme=s, learning_starts=100, threads=threads), cfg)
            trainers[f"mappo {s}"] = mappo.Trainer(TrainArgs(scheme=s, algorithm="mappo", threads=threads), cfg)
        for trainer in trainers.values():
            for _ in range(200):  # past learning_starts, through several MAPPO updates; warms the allocator
                trainer.step()
        # 80 iterations a round: two whole MAPPO rollouts, updates included
        seconds = time_interleaved({n: t.step for n, t in trainers.items()}, a.rounds, calls=80)
        for name, dts in seconds.items():
            med = float(np.median(dts))
            run = 100_000 if name.startswith("paper") else TrainArgs(algorithm="mappo").iterations
            print(
                f"{name:16} threads={threads}  {med * 1e3:6.2f} ms/it median  "
                f"default run ({run:,} iterations): {run * med / 60:5.1f} min",
                flush=True,
            )


def to_target(a: argparse.Namespace, cfg) -> None:
    torch.set_num_threads(1)
    for scheme in a.scheme:
        args = TrainArgs(scheme=scheme, algorithm="mappo", seed=a.seed, validation_episodes=a.worlds)
        trainer = mappo.Trainer(args, cfg)
        t0, best, reached = time.perf_counter(), 0.0, None
        while time.perf_counter() - t0 < a.budget_s:
            trainer.step()
            if trainer.iteration % args.eval_every == 0:
                spent = time.perf_counter() - t0  # validation time is counted too: training pays it
                score = trainer.validate()
                best = max(best, score)
                print(f"  {scheme:9} it {trainer.iteration:6d}  {spent:6.1f} s  validation {score:.3f}", flush=True)
                if score >= a.target:
                    reached = time.perf_counter() - t0
                    break
        verdict = f"reached {a.target} in {reached:.0f} s" if reached else f"best {best:.3f} in {a.budget_s:.0f} s"
        print(f"{scheme:9} mappo to target (1 thread, {a.worlds} validation worlds): {verdict}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--threads", type=int, nargs="+", default=[1])
    ap.add_argument("--scheme", nargs="+", default=["proposed"])
    ap.add_argument("--config", default=None, help="mission config (default: the paper's)")
    ap.add_argument("--to-target", action="store_true", help="also train MAPPO to the support target")
    ap.add_argument("--target", type=float, default=0.80)
    ap.add_argument("--budget-s", type=float, default=300.0)
    ap.add_argument("--worlds", type=int, default=25)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    cfg = load_config(a.config)
    per_iteration(a, cfg)
    if a.to_target:
        to_target(a, cfg)


if __name__ == "__main__":
    main()
