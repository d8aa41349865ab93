"""Agent-steps per second of VectorEnv at B = 1, 64, 1024, 4096, beside VMAS and PettingZoo MPE.

    python bench/env_throughput.py [--seconds S]

All three run in this one process, one after another, with random actions, so
their ratio is what to read on a shared, noisy machine. Targets (issue 2):
>= 1,000,000 agent-steps/s at B = 4096 and >= 1.5x VMAS simple_spread.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def _rate(step, agents_per_step: int, seconds: float) -> float:
    step()  # warm up caches and lazy imports
    n, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        step()
        n += 1
    return n * agents_per_step / elapsed


def acr(num_envs: int, seconds: float) -> float:
    from acr_flight.env import VectorEnv

    env = VectorEnv(num_envs=num_envs, seed=0)
    env.reset()
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 10, (64, num_envs, env.num_agents))
    i = [0]

    def step():
        env.step(actions[i[0] % 64])
        i[0] += 1

    return _rate(step, num_envs * env.num_agents, seconds)


def vmas_simple_spread(seconds: float) -> float:
    import torch
    import vmas

    torch.set_num_threads(1)
    env = vmas.make_env("simple_spread", num_envs=1024, device="cpu", continuous_actions=False,
                        n_agents=4, seed=0)
    env.reset()
    acts = [torch.randint(0, 5, (1024, 1)) for _ in range(4)]
    return _rate(lambda: env.step(acts), 1024 * 4, seconds)


def mpe2_simple_spread(seconds: float) -> float:
    from mpe2 import simple_spread_v3

    env = simple_spread_v3.parallel_env(N=4, max_cycles=10**9)
    env.reset(seed=0)
    rng = np.random.default_rng(0)

    def step():
        env.step({a: int(rng.integers(0, 5)) for a in env.agents})

    return _rate(step, 4, seconds)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="time per measurement")
    args = ap.parse_args()
    rows = [(f"acr VectorEnv B={b}", acr(b, args.seconds)) for b in (1, 64, 1024, 4096)]
    vmas_rate = vmas_simple_spread(args.seconds)
    rows.append(("VMAS simple_spread (4 agents, 1024 envs, 1 thread)", vmas_rate))
    rows.append(("PettingZoo MPE simple_spread (mpe2, 4 agents)", mpe2_simple_spread(args.seconds)))
    print(f"{'environment':55s} {'agent-steps/s':>14s} {'x VMAS':>8s}")
    for name, rate in rows:
        print(f"{name:55s} {rate:14,.0f} {rate / vmas_rate:8.2f}")
    b4096 = rows[3][1]
    print(f"\ntarget B=4096 >= 1,000,000: {'met' if b4096 >= 1e6 else 'NOT met'} ({b4096:,.0f})")
    print(f"target B=4096 >= 1.5x VMAS: {'met' if b4096 >= 1.5 * vmas_rate else 'NOT met'} "
          f"({b4096 / vmas_rate:.2f}x)")


if __name__ == "__main__":
    main()
