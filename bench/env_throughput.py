"""Agent-steps per second of VectorEnv at B = 1, 64, 1024, 4096, beside VMAS and PettingZoo MPE.

    python bench/env_throughput.py [--seconds S] [--rounds R]

All of them run in this one process with random actions, interleaved: each round
measures every environment for S / R seconds in turn, and the table gives each
one's median over the rounds. A shared host's speed drifts by up to 2x within a
minute, so measuring them one after another would skew their ratio; interleaved,
the ratio is what to read. Targets (issue 2): >= 1,000,000 agent-steps/s at
B = 4096 and >= 1.5x VMAS simple_spread.
"""

from __future__ import annotations

import argparse

import numpy as np
from _interleave import time_interleaved


def acr(num_envs: int):
    from acr_flight.model.env import VectorEnv

    env = VectorEnv(num_envs=num_envs, seed=0)
    env.reset()
    actions = np.random.default_rng(0).integers(0, 10, (64, num_envs, env.num_agents))
    i = [0]

    def step():
        env.step(actions[i[0] % 64])
        i[0] += 1

    return step, num_envs * env.num_agents


def vmas_simple_spread():
    import torch
    import vmas

    torch.set_num_threads(1)
    env = vmas.make_env("simple_spread", num_envs=1024, device="cpu", continuous_actions=False, n_agents=4, seed=0)
    env.reset()
    acts = [torch.randint(0, 5, (1024, 1)) for _ in range(4)]
    return lambda: env.step(acts), 1024 * 4


def mpe2_simple_spread():
    from mpe2 import simple_spread_v4

    env = simple_spread_v4.parallel_env(N=4, max_cycles=10**9)
    env.reset(seed=0)
    rng = np.random.default_rng(0)

    def step():
        env.step({a: int(rng.integers(0, 5)) for a in env.agents})

    return step, 4


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="time per environment, over all rounds")
    ap.add_argument("--rounds", type=int, default=10, help="interleaved rounds")
    args = ap.parse_args()
    vmas_name = "VMAS simple_spread (4 agents, 1024 envs, 1 thread)"
    envs = {f"acr VectorEnv B={b}": acr(b) for b in (1, 64, 1024, 4096)}
    envs[vmas_name] = vmas_simple_spread()
    envs["PettingZoo MPE simple_spread (mpe2, 4 agents)"] = mpe2_simple_spread()
    for step, _ in envs.values():
        step()  # warm up caches and lazy imports
    per_step = time_interleaved({name: step for name, (step, _) in envs.items()}, args.rounds, seconds=args.seconds)
    rates = {name: [agents / dt for dt in per_step[name]] for name, (_, agents) in envs.items()}
    median = {name: float(np.median(r)) for name, r in rates.items()}
    vmas_rate = median[vmas_name]
    print(f"{'environment':55s} {'agent-steps/s':>14s} {'x VMAS':>8s}  (median of {args.rounds} interleaved rounds)")
    for name, rate in median.items():
        print(f"{name:55s} {rate:14,.0f} {rate / vmas_rate:8.2f}")
    b4096 = median["acr VectorEnv B=4096"]
    ratios = np.array(rates["acr VectorEnv B=4096"]) / np.array(rates[vmas_name])
    print(f"\nB=4096 / VMAS per round: {', '.join(f'{x:.2f}' for x in ratios)} (median {np.median(ratios):.2f})")
    print(f"target B=4096 >= 1,000,000: {'met' if b4096 >= 1e6 else 'NOT met'} ({b4096:,.0f})")
    print(f"target B=4096 >= 1.5x VMAS: {'met' if b4096 >= 1.5 * vmas_rate else 'NOT met'} ({b4096 / vmas_rate:.2f}x)")


if __name__ == "__main__":
    main()
