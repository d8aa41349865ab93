"""Held-out figures of issue 14: every controller on random worlds that no training or selection saw.

Prints, per controller, the mean support rate over t = 20..T with a 95 % interval over worlds,
the fraction of agents whose battery emptied before T, the mean resolution (over t and worlds,
live agents) and its highest value over t, the share of agent-held users held above 720p, and
the users a leader and a member hold per step (Fig. 6). The row ``proposed-unheard`` is the
proposed scheme with its leader's CommNet mean zeroed: what the message is worth.
Seeds: training draws from 0.., validation from 10,000 + seed, the training card's held-out
check from 20,000 + seed; this uses 50,000 unless told otherwise.

    python bench/heldout.py [--config mission_configs/clustered.yaml] [--worlds 200] [--seed 50000]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from acr_flight import resources
from acr_flight.config import load_config
from acr_flight.evaluation.baselines import baseline_controllers
from acr_flight.evaluation.evaluate import scheme_controllers
from acr_flight.evaluation.protocol import ActFnController, rollout
from acr_flight.learn.policy import load_policy


def _users(value: float | None) -> str:
    return f"{'-':>6}" if value is None else f"{value:6.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=None)
    ap.add_argument("--worlds", type=int, default=200)
    ap.add_argument("--seed", type=int, default=50_000)
    ap.add_argument("--policies", default=str(resources.shipped_policies()))
    ap.add_argument("--json", default=None, help="also write the figures to this file")
    a = ap.parse_args()
    cfg = load_config(a.config)
    schemes, _ = scheme_controllers(a.policies, cfg)
    proposed = load_policy(f"{a.policies}/proposed.pt", cfg)
    schemes.append(ActFnController("proposed-unheard", proposed.act_leader_unheard))
    rows = {}
    print(f"config {a.config or 'paper'}, {a.worlds} worlds from seed {a.seed}")
    print(
        f"{'controller':16} {'support t20-T':>22} {'empty':>6} {'res mean':>9} {'res max':>8} {'>720p':>6}"
        f" {'leader':>6} {'member':>6} {'s':>6}"
    )
    for c in schemes + baseline_controllers():
        t0 = time.perf_counter()
        r = rollout(c, cfg, a.worlds, a.seed, fixed_layout=False)
        late = np.asarray(r["support_rate_late"])
        half = 1.96 * late.std(ddof=1) / np.sqrt(len(late))
        rows[c.name] = {
            "support_t20_T": float(late.mean()),
            "support_t20_T_ci95": [float(late.mean() - half), float(late.mean() + half)],
            "agents_empty": float(np.mean(r["agents_empty"])),
            "mean_resolution": float(np.mean(r["mean_resolution"])),
            "mean_resolution_max_over_t": float(np.max(r["mean_resolution"])),
            "held_above_lowest": float(np.mean(r["held_above_lowest"])),
            "leader_users": None if r["leader_users"] is None else float(np.mean(r["leader_users"])),
            "member_users": None if r["member_users"] is None else float(np.mean(r["member_users"])),
            "seconds": round(time.perf_counter() - t0, 1),
        }
        x = rows[c.name]
        print(
            f"{c.name:16} {x['support_t20_T']:8.3f}"
            f" [{x['support_t20_T_ci95'][0]:.3f}, {x['support_t20_T_ci95'][1]:.3f}]"
            f" {x['agents_empty']:6.1%} {x['mean_resolution']:9.0f} {x['mean_resolution_max_over_t']:8.0f}"
            f" {x['held_above_lowest']:6.1%} {_users(x['leader_users'])} {_users(x['member_users'])}"
            f" {x['seconds']:6.1f}",
            flush=True,
        )
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"config": a.config, "worlds": a.worlds, "seed": a.seed, "controllers": rows}, f, indent=1)


if __name__ == "__main__":
    main()
