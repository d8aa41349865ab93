"""``acr evaluate``: the paper's section IV in one run, beside the baselines and the planner.

Every controller (the three learned schemes, random, hover, greedy, the one-step oracle
and the full-knowledge episode planner, the upper reference) runs the
test protocol (``protocol.rollout``): 25 episodes on one fixed world. ``evaluate(...)``
runs them all and writes report.md (``report``), the figures (``figures``) and
results.json (docs/interfaces.md).
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from acr_flight.actor import SCHEMES
from acr_flight.config import ConfigError, MissionConfig, load_config
from acr_flight.evaluation.baselines import baseline_controllers
from acr_flight.evaluation.figures import SNAPSHOT_TIMES, write_figures
from acr_flight.evaluation.report import render_report
from acr_flight.learn.policy import Policy, common_architecture, load_policy
from acr_flight.model.protocol import ActFnController, Controller, rollout

log = logging.getLogger(__name__)

#: The simulator flavours (and bridge backends) ``--through-mavlink`` can fly, as ``acr sim --autopilot``.
AUTOPILOTS = ("px4", "ardupilot")


class EvaluationError(ConfigError):
    """Arguments the evaluation cannot run with; like a bad config, the CLI exits 2 with the message."""


class SchemeController(ActFnController):
    """A learned scheme's policy as a Controller; it keeps the policy, which --through-mavlink flies."""

    def __init__(self, policy: Policy):
        super().__init__(policy.scheme, policy.act)
        self.policy = policy


def scheme_controllers(policies: str | Path, config: MissionConfig) -> tuple[list[Controller], list[str]]:
    """The learned schemes whose ``<scheme>.pt`` is in ``policies``, and a warning per missing one."""
    root = Path(policies)
    if not root.is_dir():
        raise EvaluationError(f"--policies {root}: not a directory (expected proposed.pt, comp1.pt, comp2.pt)")
    found: list[Controller] = []
    missing: list[str] = []
    for scheme in SCHEMES:
        path = root / f"{scheme}.pt"
        if not path.is_file():
            missing.append(f"{scheme}: no {path}; scheme skipped")
            log.warning(missing[-1])
            continue
        policy = load_policy(path, config)
        if policy.scheme != scheme:
            raise EvaluationError(f"{path}: holds a {policy.scheme} policy, not {scheme}")
        found.append(SchemeController(policy))
    return found, missing


def evaluate(
    config: str | Path | None,
    policies: str | Path,
    episodes: int = 25,
    out: str | Path = "evaluation",
    seed: int = 0,
    training_runs: list[str | Path] | None = None,
    progress: bool = True,
    through_mavlink: bool = False,
    autopilot: str = "px4",
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Run every scheme and baseline under the test protocol; write report.md, the figures,
    results.json (one entry per controller, docs/interfaces.md) and meta.json (the run's
    provenance and timings). ``autopilot``: the flavour (px4 or ardupilot) ``through_mavlink``
    flies. Returns (results, meta)."""
    from acr_flight.learn.policy import PolicyMismatch

    if episodes < 1:
        raise EvaluationError(f"--episodes must be at least 1, got {episodes}")
    if autopilot not in AUTOPILOTS:
        raise EvaluationError(f"--autopilot must be one of {', '.join(AUTOPILOTS)}, got {autopilot!r}")
    cfg = load_config(config, protocol__fixed_layout=True)
    try:
        schemes, warns = scheme_controllers(policies, cfg)
    except PolicyMismatch as e:
        raise EvaluationError(str(e)) from None
    controllers = schemes + baseline_controllers(seed)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the nets see 100 rows a step: extra threads only contend on a shared CPU
    try:
        flavour = autopilot if through_mavlink else None
        return _evaluate(controllers, warns, cfg, episodes, Path(out), seed, training_runs or [], progress, flavour)
    finally:
        torch.set_num_threads(threads)


def _evaluate(controllers, warns, cfg, episodes, out, seed, training_runs, progress, through_mavlink=None):
    """Roll every controller out, then write the figures, results.json and report.md.
    ``through_mavlink``: the autopilot flavour to fly the schemes through MAVLink on (None: not)."""
    from tqdm import tqdm

    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {}
    seconds: dict[str, float] = {}
    t_all = time.perf_counter()
    with tqdm(
        total=len(controllers) * cfg.episode.num_steps,
        desc="acr evaluate",
        disable=not progress,
        dynamic_ncols=True,
        mininterval=0.5,
    ) as bar:
        for c in controllers:
            bar.set_postfix_str(c.name)
            t0 = time.perf_counter()
            results[c.name] = rollout(c, cfg, episodes, seed, on_step=lambda: bar.update(1))
            seconds[c.name] = round(time.perf_counter() - t0, 2)
            log.info("%s: %d episodes in %.2f s", c.name, episodes, seconds[c.name])
    if through_mavlink:
        _fly_schemes(controllers, results, cfg, episodes, seed, seconds, progress, through_mavlink)
    wall = round(time.perf_counter() - t_all, 2)
    _add_summaries(results, cfg)
    meta = {
        **protocol_meta(cfg, episodes, seed),
        "wall_time_s": wall,
        "seconds_per_controller": seconds,
        "skipped": warns,
        "architecture": common_architecture([c.policy for c in controllers if isinstance(c, SchemeController)]),
        "through_mavlink_autopilot": through_mavlink,
    }
    figures = write_figures(results, cfg, out, training_runs)
    write_outputs(out, results, meta, render_report(results, cfg, meta, figures))
    return results, meta


def protocol_meta(cfg: MissionConfig, episodes: int, seed: int) -> dict[str, Any]:
    """What meta.json says of the test protocol a report was made under."""
    return {
        "episodes": episodes,
        "seed": seed,
        "config_digest": cfg.digest(),
        "layout_seed": cfg.protocol.layout_seed,
        "num_agents": cfg.fleet.num_agents,
        "num_non_agents": cfg.fleet.num_non_agents,
        "num_users": cfg.users.num_users,
        "num_steps": cfg.episode.num_steps,
    }


def write_outputs(out: Path, results: dict[str, Any], meta: dict[str, Any], report_md: str) -> None:
    """results.json (each trajectory's frames kept at the behaviour figure's snapshots only),
    meta.json and report.md, once the figures are drawn."""
    for r in results.values():
        r["trajectory"] = {k: v for k, v in r["trajectory"].items() if k != "frames"} | {
            "frames": [f for t, f in enumerate(r["trajectory"]["frames"]) if t in SNAPSHOT_TIMES]
        }
    (out / "results.json").write_text(json.dumps(results, indent=1))
    (out / "meta.json").write_text(json.dumps(meta, indent=1))
    (out / "report.md").write_text(report_md)
    log.info("wrote %s: report.md, results.json, meta.json and the figures", out)


def _fly_schemes(controllers, results, cfg, episodes, seed, seconds, progress, autopilot: str = "px4") -> None:
    """--through-mavlink: each learned scheme's episodes again, through the simulator (its
    ``autopilot`` flavour) and the bridge."""
    from tqdm import tqdm

    from acr_flight.evaluation.through_mavlink import rollout_through_mavlink

    schemes = [c for c in controllers if isinstance(c, SchemeController)]
    with tqdm(total=len(schemes) * episodes, desc="through MAVLink", disable=not progress, dynamic_ncols=True) as bar:
        for c in schemes:
            bar.set_postfix_str(c.name)
            t0 = time.perf_counter()
            wire = rollout_through_mavlink(
                cfg, c.policy, episodes, seed, on_episode=lambda: bar.update(1), autopilot=autopilot
            )
            difference = wire.difference(results[c.name]["support_rate"])
            results[c.name]["through_mavlink"] = wire.record() | {"support_rate_difference": difference}
            seconds[f"{c.name} through MAVLink"] = round(time.perf_counter() - t0, 2)
            log.info(
                "%s: %d episodes through MAVLink in %.2f s", c.name, episodes, seconds[f"{c.name} through MAVLink"]
            )


def summarise(r: dict[str, Any], cfg: MissionConfig) -> dict[str, Any]:
    """The scalars of one rollout (``protocol.rollout``'s keys): what report.md and results.json show."""
    leader = r.get("leader_users")
    agents_held = float(np.sum(r["users_surveilled_by_agents"]))
    return {
        "objective_per_episode": float(np.mean(r["objective_sum"])),
        "support_rate_mean": float(np.mean(r["support_rate"])),
        "support_rate_first": float(r["support_rate"][0]),
        "support_rate_final": float(r["support_rate"][-1]),
        "overlap_ok_mean": float(np.mean(r["overlap_ok"])),
        "mean_resolution_mean": float(np.mean(r["mean_resolution"])),
        "mean_resolution_final": float(r["mean_resolution"][-1]),
        "users_surveilled_min": float(np.min(r["users_surveilled"])),
        "users_surveilled_max": float(np.max(r["users_surveilled"])),
        "users_surveilled_mean": float(np.mean(r["users_surveilled"])),
        "users_surveilled_by_agents_mean": float(np.mean(r["users_surveilled_by_agents"])),
        "total_reward_mean": float(np.mean(r["total_reward"])),
        "total_reward_min": float(np.min(r["total_reward"])),
        "total_reward_max": float(np.max(r["total_reward"])),
        "reward_per_agent_mean": float(np.mean(r["total_reward"])) / cfg.fleet.num_agents,
        # Fig. 6: the share of the agents' users the leader holds (1/M if it were any agent).
        "leader_share": float(np.sum(leader)) / agents_held if leader is not None and agents_held > 0 else None,
    }


def _add_summaries(results: dict[str, Any], cfg: MissionConfig) -> None:
    """Scalars per controller, and each as a fraction of the planner's (the upper reference)."""
    for r in results.values():
        r["summary"] = summarise(r, cfg)
    planner = results["planner"]["summary"]
    for r in results.values():
        s = r["summary"]
        by_metric = {
            k: (s[k] / planner[k] if planner[k] else None)
            for k in ("support_rate_mean", "objective_per_episode", "mean_resolution_mean")
        }
        r["fraction_of_planner"] = by_metric["support_rate_mean"]
        r["fraction_of_planner_by_metric"] = by_metric
