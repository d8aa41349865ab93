"""``acr evaluate --sweep DIR``: the test protocol for every finished run of a sweep, across seeds.

Each run's shipped policy runs the same test protocol (``protocol.rollout``: the same fixed
world, episodes and malfunction draws for every run), so runs of one variant differ only by
their training seed. Per variant (a scheme, or a scheme at one grid point) every per-t figure is
the mean over seeds with a 95 % interval (``intervals``); the baselines run once beside them.
The figures are ``acr evaluate``'s (``figures``), drawn with bands, the training curves
(Fig. 4) come from the runs' metrics.csv, and report.md sets each figure beside the paper's
(``report.render_sweep_report``).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from acr_flight.config import load_config
from acr_flight.evaluation.baselines import baseline_controllers
from acr_flight.evaluation.evaluate import (
    EvaluationError,
    SchemeController,
    _add_summaries,
    protocol_meta,
    summarise,
    write_outputs,
)
from acr_flight.evaluation.figures import write_figures
from acr_flight.evaluation.report import render_sweep_report
from acr_flight.intervals import mean_interval
from acr_flight.learn.curves import plot_training, read_metrics
from acr_flight.learn.policy import Policy, common_architecture, load_policy
from acr_flight.learn.sweep import done_runs, load_manifest, run_config
from acr_flight.model.protocol import rollout

log = logging.getLogger(__name__)

#: Rollout keys that are lists over t (averaged across seeds, with a band); the rest are per episode.
PER_STEP = (
    "support_rate",
    "mean_resolution",
    "users_per_uav",
    "users_surveilled",
    "users_surveilled_by_agents",
    "leader_users",
    "member_users",
    "objective",
    "omega",
    "overlap_ok",
)
PER_EPISODE = ("total_reward", "objective_sum")

#: The end of training, for the paper's converged reward (Fig. 4a): the last tenth of metrics.csv.
FINAL_FRACTION = 0.1


def evaluate_sweep(
    sweep_dir: str | Path, out: str | Path, episodes: int = 25, seed: int = 0, progress: bool = True
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Evaluate every done run of the sweep in ``sweep_dir``; write report.md, the figures,
    results.json (per variant and baseline, as ``acr evaluate``'s, plus ``seeds``, ``interval``,
    ``per_seed`` and ``summary_interval``) and meta.json into ``out``. Returns (results, meta)."""
    from tqdm import tqdm

    if episodes < 1:
        raise EvaluationError(f"--episodes must be at least 1, got {episodes}")
    sweep_dir, out = Path(sweep_dir), Path(out)
    manifest = load_manifest(sweep_dir)
    done = done_runs(manifest)
    if not done:
        raise EvaluationError(f"--sweep {sweep_dir}: no run is done yet (acr sweep --resume {sweep_dir})")
    cfg = load_config(manifest["spec"]["config"], protocol__fixed_layout=True)
    baselines = baseline_controllers(seed)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the nets see 25 rows a step: extra threads only contend on a shared CPU
    t0 = time.perf_counter()
    per_run: dict[str, dict[str, Any]] = {}
    policies: list[Policy] = []
    results: dict[str, Any] = {}
    try:
        with tqdm(
            total=(len(done) + len(baselines)) * cfg.episode.num_steps,
            desc="acr evaluate --sweep",
            disable=not progress,
            dynamic_ncols=True,
            mininterval=0.5,
        ) as bar:
            for run_id in done:
                bar.set_postfix_str(run_id)
                run_cfg = run_config(sweep_dir, run_id, protocol__fixed_layout=True)
                policy = load_policy(sweep_dir / run_id / "policy.pt", run_cfg)
                policies.append(policy)
                per_run[run_id] = rollout(
                    SchemeController(policy), run_cfg, episodes, seed, on_step=lambda: bar.update(1)
                )
            for c in baselines:
                bar.set_postfix_str(c.name)
                results[c.name] = rollout(c, cfg, episodes, seed, on_step=lambda: bar.update(1))
    finally:
        torch.set_num_threads(threads)
    variants: dict[str, list[str]] = {}
    for run_id, run in done.items():
        variants.setdefault(run["variant"], []).append(run_id)
    aggregated = {name: _across_seeds(ids, done, per_run, cfg) for name, ids in variants.items()}
    results = aggregated | results
    _add_summaries(results, cfg)
    training = {name: [sweep_dir / i / "metrics.csv" for i in ids] for name, ids in variants.items()}
    for name, r in aggregated.items():
        r["training_final"] = _training_final(training[name])
    meta = {
        "sweep": str(sweep_dir),
        **protocol_meta(cfg, episodes, seed),
        "interval": "95 % Student-t interval of the mean over seeds",
        "runs": {
            run_id: {k: run[k] for k in ("variant", "seed", "attempts", "result")} for run_id, run in done.items()
        },
        "not_done": sorted(set(manifest["runs"]) - set(done)),
        "sweep_sessions": manifest["sessions"],
        "architecture": common_architecture(policies),
        "wall_time_s": round(time.perf_counter() - t0, 2),
    }
    out.mkdir(parents=True, exist_ok=True)
    figures = write_figures(results, cfg, out, [])
    figures["training"] = [p.name for p in plot_training(training, out)]
    write_outputs(out, results, meta, render_sweep_report(results, cfg, meta, figures))
    return results, meta


def _across_seeds(ids: list[str], runs: dict, per_run: dict, cfg) -> dict[str, Any]:
    """One variant: per-t means with their bands, the episodes of all seeds pooled, and each
    summary scalar's mean and interval over seeds. The behaviour figure shows the median seed."""
    rollouts = [per_run[i] for i in ids]
    merged: dict[str, Any] = {"scheme": runs[ids[0]]["scheme"], "seeds": [runs[i]["seed"] for i in ids], "interval": {}}
    for key in PER_STEP:
        if any(r[key] is None for r in rollouts):
            merged[key] = None
            continue
        mean, lo, hi = mean_interval([r[key] for r in rollouts])
        merged[key] = mean.tolist()
        merged["interval"][key] = [lo.tolist(), hi.tolist()]
    for key in PER_EPISODE:
        merged[key] = [v for r in rollouts for v in r[key]]
    summaries = {runs[i]["seed"]: summarise(r, cfg) for i, r in zip(ids, rollouts)}
    merged["per_seed"] = summaries
    merged["summary_interval"] = {
        k: [float(v) for v in mean_interval([s[k] for s in summaries.values()])]
        for k in next(iter(summaries.values()))
        if all(s[k] is not None for s in summaries.values())
    }
    support = [np.mean(r["support_rate"]) for r in rollouts]
    median = ids[int(np.argsort(support)[len(support) // 2])]
    merged["trajectory"] = per_run[median]["trajectory"] | {"run": median}
    return merged


def _training_final(paths: list[Path]) -> dict[str, list[float]]:
    """Mean over the last tenth of each seed's metrics.csv, then mean and interval over seeds:
    the reward (summed over agents and per agent) and the critic loss the training ends at."""
    finals: dict[str, list[float]] = {"episode_reward_total": [], "reward_per_agent": [], "critic_loss": []}
    for path in paths:
        d = read_metrics(path)
        n = len(d.get("iteration", []))
        if n == 0:
            continue
        tail = slice(n - max(1, int(round(n * FINAL_FRACTION))), n)
        agents = [k for k in d if k.startswith("episode_reward_agent")]
        finals["episode_reward_total"].append(float(np.mean(d["episode_reward_total"][tail])))
        finals["reward_per_agent"].append(float(np.mean(d["episode_reward_total"][tail])) / max(len(agents), 1))
        finals["critic_loss"].append(float(np.mean(d["critic_loss"][tail])))
    return {k: [float(x) for x in mean_interval(v)] for k, v in finals.items() if v}
