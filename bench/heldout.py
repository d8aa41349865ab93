"""Held-out figures of issue 14: every controller on random worlds that no training or selection saw.

Prints, per controller, the mean support rate over t = 20..T with a 95 % interval over worlds,
the fraction of agents whose battery emptied before T, the mean resolution (over t and worlds,
live agents) and its highest value over t, the share of agent-held users held above 720p, and
the users a leader and a member hold per step (Fig. 6). The row ``proposed-unheard`` is the
proposed scheme with its leader's CommNet mean zeroed: what the message is worth.
Seeds: training draws from 0.., validation from 10,000 + seed, the training card's held-out
check from 20,000 + seed; this uses 50,000 unless told otherwise.

    python bench/heldout.py [--config mission_configs/clustered.yaml] [--worlds 200] [--seed 50000]
    python bench/heldout.py --sweep runs/sweep [--clustered mission_configs/clustered.yaml]

With ``--sweep`` every finished run of an ``acr sweep`` folder is scored the same way, with
its per-seed figures and, per scheme, the mean over seeds with a 95 % interval; the planner
and greedy run beside them on the same worlds.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from acr_flight import resources
from acr_flight.config import load_config
from acr_flight.evaluation.baselines import baseline_controllers
from acr_flight.evaluation.evaluate import scheme_controllers
from acr_flight.intervals import mean_interval
from acr_flight.learn.policy import load_policy
from acr_flight.learn.sweep import done_runs, load_manifest, run_config, split_settings
from acr_flight.model.protocol import ActFnController, rollout

#: The figures of one controller on the held-out worlds, as ``figures`` returns them.
KEYS = ("support", "empty", "res_mean", "above_720p", "leader", "member", "unheard", "clustered_above_720p")


def _users(value: float | None) -> str:
    return f"{'-':>6}" if value is None else f"{value:6.2f}"


def figures(act, cfg, worlds: int, seed: int, unheard=None, clustered=None) -> dict[str, float | None]:
    """One controller's held-out figures; with ``unheard`` also the proposed scheme's support
    with the leader's mean zeroed, with ``clustered`` (a config) its share held above 720p there."""
    r = rollout(act, cfg, worlds, seed, fixed_layout=False)
    out = {
        "support": float(np.mean(r["support_rate_late"])),
        "empty": float(np.mean(r["agents_empty"])),
        "res_mean": float(np.mean(r["mean_resolution"])),
        "above_720p": float(np.mean(r["held_above_lowest"])),
        "leader": None if r["leader_users"] is None else float(np.mean(r["leader_users"])),
        "member": None if r["member_users"] is None else float(np.mean(r["member_users"])),
        "unheard": None,
        "clustered_above_720p": None,
    }
    if unheard is not None:
        u = rollout(unheard, cfg, worlds, seed, fixed_layout=False)
        out["unheard"] = float(np.mean(u["support_rate_late"]))
    if clustered is not None:
        c = rollout(act, clustered, worlds, seed, fixed_layout=False)
        out["clustered_above_720p"] = float(np.mean(c["held_above_lowest"]))
    return out


def header(first: str, extra: str = "") -> None:
    """The column names of ``row``."""
    print(f"{first:22} " + " ".join(f"{k[:7]:>7}" for k in KEYS) + extra)


def row(name: str, figs: dict[str, float | None], extra: str = "") -> None:
    """One controller's ``figures`` as a line of the table ``header`` heads."""
    cells = " ".join(f"{'-':>7}" if figs[k] is None else f"{figs[k]:7.3f}" for k in KEYS)
    print(f"{name:22} {cells}{extra}", flush=True)


def sweep_main(a: argparse.Namespace) -> None:
    """Per run and per scheme (mean and 95 % interval over seeds) on the held-out worlds."""
    sweep_dir = Path(a.sweep)
    manifest = load_manifest(sweep_dir)
    cfg = load_config(manifest["spec"]["config"])
    print(f"sweep {sweep_dir}, {a.worlds} held-out worlds from seed {a.seed}; clustered: {a.clustered}")
    header("run")
    per_run: dict[str, dict] = {}
    by_variant: dict[str, list[str]] = {}
    for run_id, run in sorted(done_runs(manifest).items()):
        run_cfg = run_config(sweep_dir, run_id)
        _, overrides = split_settings(run["settings"])
        run_clustered = load_config(a.clustered, **overrides) if a.clustered else None
        policy = load_policy(sweep_dir / run_id / "policy.pt", run_cfg)
        unheard = policy.act_leader_unheard if policy.scheme == "proposed" else None
        per_run[run_id] = figures(policy.act, run_cfg, a.worlds, a.seed, unheard, run_clustered)
        by_variant.setdefault(run["variant"], []).append(run_id)
        row(run_id, per_run[run_id])
    for c in baseline_controllers():
        if c.name in ("planner", "greedy"):
            per_run[c.name] = figures(c, cfg, a.worlds, a.seed)
            row(c.name, per_run[c.name])
    summary = {}
    print("\nper variant, mean [95 % interval] over seeds")
    for variant, ids in by_variant.items():
        summary[variant] = {"runs": ids}
        for k in KEYS:
            values = [per_run[i][k] for i in ids if per_run[i][k] is not None]
            if values:
                mean, low, high = mean_interval(values)
                summary[variant][k] = {"mean": float(mean), "ci95": [float(low), float(high)], "per_seed": values}
        line = " ".join(
            f"{k}={v['mean']:.3f} [{v['ci95'][0]:.3f}, {v['ci95'][1]:.3f}]"
            for k, v in summary[variant].items()
            if k != "runs"
        )
        print(f"{variant:10} {line}", flush=True)
    if a.json:
        blob = {"sweep": str(sweep_dir), "worlds": a.worlds, "seed": a.seed, "runs": per_run, "variants": summary}
        Path(a.json).write_text(json.dumps(blob, indent=1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=None)
    ap.add_argument("--worlds", type=int, default=200)
    ap.add_argument("--seed", type=int, default=50_000)
    ap.add_argument("--policies", default=str(resources.shipped_policies()))
    ap.add_argument("--json", default=None, help="also write the figures to this file")
    ap.add_argument("--sweep", default=None, help="an acr sweep folder: score every finished run")
    ap.add_argument("--clustered", default=None, help="with --sweep: also the resolution on this config")
    a = ap.parse_args()
    if a.sweep:
        sweep_main(a)
        return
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
