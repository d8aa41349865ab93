"""``report.md`` of ``acr evaluate``: our figures beside the paper's, every controller, FLOPs."""

from __future__ import annotations

from typing import Any

import numpy as np

from acr_flight.config import MissionConfig
from acr_flight.learn.networks import SCHEMES

#: Section IV-C: users surveilled on average over the test (Fig. 5 a-c), and the range the
#: total reward converges to in training (Fig. 4 a).
PAPER_USERS = {"proposed": (12, 15), "comp1": (12, 14), "comp2": (11, 13)}


PAPER_REWARD = {"proposed": (540, 580), "comp1": (540, 580), "comp2": (300, 580)}


def _flops_rows(cfg: MissionConfig) -> list[str]:
    from acr_flight import model
    from acr_flight.learn import flops

    ours = flops.flops_table(model.obs_dim(model.MdpParams.from_config(cfg)), cfg.fleet.num_agents)
    rows = ["| policy / scheme | ours [FLOPs per step] | paper | ours / paper |", "|---|---:|---:|---:|"]
    for k in ("commnet", "dnn", "proposed", "comp1", "comp2"):
        rows.append(f"| {k} | {ours[k]:,} | {flops.PAPER[k]:,} | {ours[k] / flops.PAPER[k]:.2f} |")
    return rows


def _compare(ours: tuple[float, float], paper: tuple[float, float], unit: str, mean: float) -> str:
    """Where our range (and mean) lies against the paper's range, in words."""
    lo, hi = ours
    where = "inside" if paper[0] <= mean <= paper[1] else ("below" if mean < paper[0] else "above")
    if lo >= paper[0] and hi <= paper[1]:
        return "within the paper's range"
    if hi < paper[0]:
        return f"below it: our highest ({hi:.1f}) is {paper[0] - hi:.1f}{unit} under the paper's lowest"
    if lo > paper[1]:
        return f"above it: our lowest ({lo:.1f}) is {lo - paper[1]:.1f}{unit} over the paper's highest"
    ends = [f"{gap:.1f}{unit} {side}" for gap, side in ((paper[0] - lo, "below"), (hi - paper[1], "above")) if gap > 0]
    return f"overlaps it, reaching {' and '.join(ends)} it; our mean is {where} it"


def render_report(results: dict[str, Any], cfg: MissionConfig, meta: dict[str, Any], figures: dict[str, Any]) -> str:
    n = cfg.users.num_users
    lines = [
        "# acr evaluate: the paper's section IV",
        "",
        f"Test protocol: {meta['episodes']} episodes on one fixed world (layout seed {meta['layout_seed']}), "
        f"T = {meta['num_steps']}, N = {n}, M = {meta['num_agents']}, K = {meta['num_non_agents']}; "
        f"seed {meta['seed']}; config digest {meta['config_digest']}. Wall time {meta['wall_time_s']} s "
        f"({', '.join(f'{k} {v} s' for k, v in meta['seconds_per_controller'].items())}).",
        "",
    ]
    if meta["skipped"]:
        lines += ["**Warnings:**", ""] + [f"- {w}" for w in meta["skipped"]] + [""]
    lines += [
        "## Ours beside the paper",
        "",
        "Users surveilled: users held by any UAV (agents and non-agents), averaged over episodes, "
        "min-max over t = 1..T. Total reward: eq. 13 summed over agents and steps, per test episode, "
        "min-max over episodes (the paper's range is its training curve's, Fig. 4a).",
        "",
        "| scheme | users surveilled (ours) | paper | difference | total reward (ours) | paper | difference |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in SCHEMES:
        if name not in results:
            lines.append(
                f"| {name} | not run (no policy) | {PAPER_USERS[name][0]}-{PAPER_USERS[name][1]} | | | "
                f"[{PAPER_REWARD[name][0]}, {PAPER_REWARD[name][1]}] | |"
            )
            continue
        s = results[name]["summary"]
        u = (s["users_surveilled_min"], s["users_surveilled_max"])
        rw = (s["total_reward_min"], s["total_reward_max"])
        lines.append(
            f"| {name} | {u[0]:.1f}-{u[1]:.1f} (mean {s['users_surveilled_mean']:.1f}) | "
            f"{PAPER_USERS[name][0]}-{PAPER_USERS[name][1]} | "
            f"{_compare(u, PAPER_USERS[name], ' users', s['users_surveilled_mean'])} | "
            f"[{rw[0]:.0f}, {rw[1]:.0f}] (mean {s['total_reward_mean']:.0f}) | "
            f"[{PAPER_REWARD[name][0]}, {PAPER_REWARD[name][1]}] | "
            f"{_compare(rw, PAPER_REWARD[name], '', s['total_reward_mean'])} |"
        )
    lines += [
        "",
        "The paper does not give its reward's scale. Ours is dominated by r^c = log q * users held "
        "(about 7 per user per step), so an episode holding 12-15 users earns several thousand, and an "
        "episode whose agents stay stacked (omega >= omega_th) or hold few users earns a few hundred or less.",
        "",
        "## Every controller, and its fraction of the oracle",
        "",
        "J = sum over agents of log q times users held when omega < omega_th, else 0 (per step); "
        "the oracle maximises it exactly one step at a time (`acr_flight.evaluation.baselines.OracleController`), so "
        "fractions compare trajectories: a controller may exceed 1 where myopia costs the oracle.",
        "",
        "| controller | J per episode | fraction of oracle (J) | support rate (mean over t) | fraction | "
        "mean resolution [p] | steps with omega < omega_th | users surveilled (min-max over t) | total reward (mean) |",
        "|---|---:|---:|---:|---:|---:|---:|---|---:|",
    ]
    for name, r in results.items():
        s, f = r["summary"], r["fraction_of_oracle_by_metric"]
        fmt = lambda v: "n/a" if v is None else f"{v:.2f}"  # noqa: E731
        lines.append(
            f"| {name} | {s['objective_per_episode']:.0f} | {fmt(f['objective_per_episode'])} | "
            f"{s['support_rate_mean']:.3f} | {fmt(f['support_rate_mean'])} | {s['mean_resolution_mean']:.0f} | "
            f"{s['overlap_ok_mean']:.0%} | "
            f"{s['users_surveilled_min']:.1f}-{s['users_surveilled_max']:.1f} | {s['total_reward_mean']:.0f} |"
        )
    wired = [n for n, r in results.items() if "through_mavlink" in r]
    if wired:
        lines += [
            "",
            "## Through MAVLink",
            "",
            "The same protocol flown through the simulator and the bridge (lockstep, one fresh simulator "
            "per episode, seeded seed + episode). Its malfunction draws and leaders are its own, so the "
            "figures differ by chance as well as by what the wire adds (take-off energy, fix "
            "quantisation, the leader link); the twin test (tests/bridge) shows that with the same draws "
            "and actions the two agree exactly.",
            "",
            "| scheme | support rate, env (mean over t) | through MAVLink | difference | largest per-t difference | "
            "mean resolution, env | through MAVLink |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        for name in wired:
            r, w = results[name], results[name]["through_mavlink"]
            diff = np.asarray(w["support_rate_difference"])
            lines.append(
                f"| {name} | {np.mean(r['support_rate']):.3f} | {np.mean(w['support_rate']):.3f} | "
                f"{diff.mean():+.3f} | {diff[np.argmax(np.abs(diff))]:+.3f} | "
                f"{np.mean(r['mean_resolution']):.0f} | {np.mean(w['mean_resolution']):.0f} |"
            )
        lines += ["", f"![env vs MAVLink]({figures['through_mavlink']})"]
    lines += [
        "",
        "## The baselines",
        "",
        "- random: uniform actions. hover: action 8 (res- at 720p) every step, so the agents stay "
        "stacked at the map centre at 720p (omega = 1, so J = 0 throughout).",
        "- greedy: an agent that holds no user heads (best of the 8 moves) for the nearest uncovered "
        "user it can still reach on its battery, agents claiming targets in index order; an agent that "
        "holds users takes the action maximising its own next-step r^c with the other UAVs fixed "
        "(the resolution that maximises r^c, or a move that holds more). It ignores energy and omega.",
        "- oracle: full knowledge of the state; each step it evaluates all 10^M joint actions exactly "
        "(allocation C1-C3 and omega) and takes the one with the largest J (ties: fewer moving agents); "
        "if none meets omega < omega_th, the one with the least omega. Exact for the step, myopic "
        "over the episode; the realised J can differ only when a non-agent UAV fails in that step.",
    ]
    lines += [
        "",
        "## Figures",
        "",
        f"- Test figure (a-c), users surveilled per UAV over t, one panel per controller: "
        f"![users]({figures['users_per_uav']})",
        f"- Test figure (d, e), mean resolution and support rate: ![d-e]({figures['resolution_support']})",
        f"- Behaviour figure, episode 0 at t = 5, 10, ..., 40 (red x: failed UAV): "
        f"![behaviour]({figures['behaviour']})",
    ]
    if figures["training"]:
        lines += ["- Training figure: " + ", ".join(f"![{p}]({p})" for p in figures["training"])]
    else:
        lines += ["- Training figure: no --training-runs given."]
    lines += ["", "## FLOPs (Table III)", ""]
    try:
        lines += _flops_rows(cfg)
    except ImportError as e:
        lines += [f"acr_flight.flops is not available: {e}"]
    return "\n".join(lines) + "\n"
