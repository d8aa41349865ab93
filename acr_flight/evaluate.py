"""``acr evaluate``: the paper's section IV in one run, beside baselines and a one-step oracle.

Every controller (the three learned schemes, random, hover, greedy, oracle) runs
the test protocol: 25 episodes on one fixed world (fixed users and non-agent UAVs,
``protocol.fixed_layout``), all of them as one ``VectorEnv`` batch without
auto-reset, so a decision step is one vectorized step for all episodes.

``rollout(controller, config, episodes, seed)`` gives one controller's figures as a
dict; ``evaluate(...)`` runs them all and writes report.md, the figures and
results.json (design.md section 4).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from acr_flight.baselines import ActFnController, Controller, baseline_controllers, step_objective  # noqa: E402
from acr_flight.config import ConfigError, MissionConfig, load_config  # noqa: E402
from acr_flight.env import VectorEnv  # noqa: E402
from acr_flight.policy import SCHEMES, load_policy  # noqa: E402

BASELINES = ("random", "hover", "greedy", "oracle")
#: Section IV-C: users surveilled on average over the test (Fig. 5 a-c), and the range the
#: total reward converges to in training (Fig. 4 a).
PAPER_USERS = {"proposed": (12, 15), "comp1": (12, 14), "comp2": (11, 13)}
PAPER_REWARD = {"proposed": (540, 580), "comp1": (540, 580), "comp2": (300, 580)}
SNAPSHOT_TIMES = (5, 10, 15, 20, 25, 30, 35, 40)


class EvaluationError(ConfigError):
    """Arguments the evaluation cannot run with; like a bad config, the CLI exits 2 with the message."""


# ---------------------------------------------------------------- one controller


def rollout(controller: Controller, config: MissionConfig | str | None = None, episodes: int = 25,
            seed: int = 0, on_step=None) -> dict[str, Any]:
    """Run the test protocol for one controller; lists over t = 1..T averaged over episodes.

    Keys: ``support_rate``, ``mean_resolution`` (over live agents, 0 when none is live,
    as ``evaluation_core.rollout_protocol``), ``users_per_uav`` (per t, per UAV, agents
    first), ``users_surveilled``, ``objective`` (the per-step J of ``baselines``),
    ``omega``, ``overlap_ok`` (fraction of episodes with omega < omega_th); per episode ``total_reward`` (eq. 13 summed over agents and steps) and
    ``objective_sum``; ``trajectory`` of episode 0 for the behaviour figure.
    """
    cfg = load_config(config, protocol__fixed_layout=True)
    env = VectorEnv(cfg, num_envs=episodes, seed=seed, autoreset=False)
    p, s = env.params, env.state
    obs = env.reset()
    controller.reset(env)
    leader = getattr(controller, "leader", None)
    frames = [_frame(env)]
    cols: dict[str, list] = {k: [] for k in ("support_rate", "mean_resolution", "users_per_uav", "objective", "omega",
                                             "overlap_ok")}
    total_reward = np.zeros(episodes)
    for _ in range(p.num_steps):
        obs, rew, _, info = env.step(controller.act(obs, env))
        alive = info["alive"]
        held = info["users_per_uav"][:, : p.num_agents]
        live_res = (info["resolution_p"] * alive).sum(1) / np.maximum(alive.sum(1), 1)
        cols["support_rate"].append(info["support_rate"])
        cols["mean_resolution"].append(live_res)
        cols["users_per_uav"].append(info["users_per_uav"])
        cols["objective"].append(step_objective(p, info["resolution_p"], held, info["omega"]))
        cols["omega"].append(info["omega"])
        cols["overlap_ok"].append(info["omega"] < p.overlap_threshold)
        total_reward += rew.sum(1)
        frames.append(_frame(env))
        if on_step is not None:
            on_step()
    s = env.state
    mean = {k: np.mean(v, axis=1) for k, v in cols.items()}
    return {
        "support_rate": mean["support_rate"].tolist(),
        "mean_resolution": mean["mean_resolution"].tolist(),
        "users_per_uav": np.round(mean["users_per_uav"], 4).tolist(),
        "users_surveilled": (mean["support_rate"] * p.num_users).tolist(),
        "objective": mean["objective"].tolist(),
        "omega": mean["omega"].tolist(),
        "overlap_ok": mean["overlap_ok"].tolist(),
        "total_reward": total_reward.tolist(),
        "objective_sum": np.sum(cols["objective"], axis=0).tolist(),
        "trajectory": {"user_xy": s.user_xy[0].tolist(), "non_agent_xy": s.non_agent_xy[0].tolist(),
                       "leader": int(leader[0]) if leader is not None else None, "frames": frames},
    }


def _frame(env: VectorEnv) -> dict[str, list]:
    """Episode 0 at one t: what the behaviour figure draws."""
    s, p = env.state, env.params
    return {"agent_xy": s.agent_xy[0].tolist(), "radius_m": p.coverage_radius_m[s.res_idx[0]].tolist(),
            "alive": s.agent_alive[0].tolist(), "non_agent_alive": s.non_agent_alive[0].tolist(),
            "holder": s.holder[0].tolist()}


# ---------------------------------------------------------------- all of them


def scheme_controllers(policies: str | Path, config: MissionConfig, seed: int = 0) -> tuple[list[Controller], list[str]]:
    """The learned schemes whose ``<scheme>.pt`` is in ``policies``, and a warning per missing one."""
    root = Path(policies)
    if not root.is_dir():
        raise EvaluationError(f"--policies {root}: not a directory (expected proposed.pt, comp1.pt, comp2.pt)")
    found, missing = [], []
    for scheme in SCHEMES:
        path = root / f"{scheme}.pt"
        if not path.is_file():
            missing.append(f"{scheme}: no {path}; scheme skipped")
            continue
        policy = load_policy(path, config)
        if policy.scheme != scheme:
            raise EvaluationError(f"{path}: holds a {policy.scheme} policy, not {scheme}")
        controller = ActFnController(scheme, policy.act, seed)
        controller.policy = policy
        found.append(controller)
    return found, missing


def evaluate(config: str | Path | None, policies: str | Path, episodes: int = 25, out: str | Path = "evaluation",
             seed: int = 0, training_runs: list[str | Path] | None = None,
             progress: bool = True, through_mavlink: bool = False) -> tuple[dict[str, Any], dict[str, Any]]:
    """Run every scheme and baseline under the test protocol; write report.md, the figures,
    results.json (one entry per controller, design.md section 4) and meta.json (the run's
    provenance and timings). Returns (results, meta)."""
    from acr_flight.policy import PolicyMismatch

    if episodes < 1:
        raise EvaluationError(f"--episodes must be at least 1, got {episodes}")
    cfg = load_config(config, protocol__fixed_layout=True)
    try:
        schemes, warns = scheme_controllers(policies, cfg, seed)
    except PolicyMismatch as e:
        raise EvaluationError(str(e)) from None
    controllers = schemes + baseline_controllers(seed)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the nets see 100 rows a step: extra threads only contend on a shared CPU
    try:
        return _evaluate(controllers, warns, cfg, episodes, Path(out), seed, training_runs or [], progress,
                         through_mavlink)
    finally:
        torch.set_num_threads(threads)


def _evaluate(controllers, warns, cfg, episodes, out, seed, training_runs, progress, through_mavlink=False):
    """Roll every controller out, then write the figures, results.json and report.md."""
    from tqdm import tqdm

    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {}
    seconds: dict[str, float] = {}
    t_all = time.perf_counter()
    with tqdm(total=len(controllers) * cfg.episode.num_steps, desc="acr evaluate", disable=not progress,
              dynamic_ncols=True, mininterval=0.5) as bar:
        for c in controllers:
            bar.set_postfix_str(c.name)
            t0 = time.perf_counter()
            results[c.name] = rollout(c, cfg, episodes, seed, on_step=lambda: bar.update(1))
            seconds[c.name] = round(time.perf_counter() - t0, 2)
    if through_mavlink:
        _fly_schemes(controllers, results, cfg, episodes, seed, seconds, progress)
    wall = round(time.perf_counter() - t_all, 2)
    _add_summaries(results, cfg)
    meta = {"episodes": episodes, "seed": seed, "config_digest": cfg.digest(), "layout_seed": cfg.protocol.layout_seed,
            "num_agents": cfg.fleet.num_agents, "num_non_agents": cfg.fleet.num_non_agents,
            "num_users": cfg.users.num_users, "num_steps": cfg.episode.num_steps, "wall_time_s": wall,
            "seconds_per_controller": seconds, "skipped": warns}
    figures = write_figures(results, cfg, out, training_runs)
    for name, r in results.items():
        r["trajectory"] = {k: v for k, v in r["trajectory"].items() if k != "frames"} | {
            "frames": [f for t, f in enumerate(r["trajectory"]["frames"]) if t in SNAPSHOT_TIMES]}
    (out / "results.json").write_text(json.dumps(results, indent=1))
    (out / "meta.json").write_text(json.dumps(meta, indent=1))
    (out / "report.md").write_text(render_report(results, cfg, meta, figures))
    return results, meta


def _fly_schemes(controllers, results, cfg, episodes, seed, seconds, progress) -> None:
    """--through-mavlink: each learned scheme's episodes again, through the simulator and the bridge."""
    from tqdm import tqdm

    from acr_flight.bridge.protocol import rollout_through_mavlink

    schemes = [c for c in controllers if getattr(c, "policy", None) is not None]
    with tqdm(total=len(schemes) * episodes, desc="through MAVLink", disable=not progress, dynamic_ncols=True) as bar:
        for c in schemes:
            bar.set_postfix_str(c.name)
            t0 = time.perf_counter()
            wire = rollout_through_mavlink(cfg, c.policy, episodes, seed, on_episode=lambda: bar.update(1))
            env_sr, wire_sr = np.asarray(results[c.name]["support_rate"]), np.asarray(wire["support_rate"])
            wire["support_rate_difference"] = (wire_sr - env_sr).tolist()
            results[c.name]["through_mavlink"] = wire
            seconds[f"{c.name} through MAVLink"] = round(time.perf_counter() - t0, 2)


def _add_summaries(results: dict[str, Any], cfg: MissionConfig) -> None:
    """Scalars per controller, and each as a fraction of the oracle."""
    for r in results.values():
        r["summary"] = {
            "objective_per_episode": float(np.mean(r["objective_sum"])),
            "support_rate_mean": float(np.mean(r["support_rate"])),
            "overlap_ok_mean": float(np.mean(r["overlap_ok"])),
            "mean_resolution_mean": float(np.mean(r["mean_resolution"])),
            "users_surveilled_min": float(np.min(r["users_surveilled"])),
            "users_surveilled_max": float(np.max(r["users_surveilled"])),
            "users_surveilled_mean": float(np.mean(r["users_surveilled"])),
            "total_reward_mean": float(np.mean(r["total_reward"])),
            "total_reward_min": float(np.min(r["total_reward"])),
            "total_reward_max": float(np.max(r["total_reward"])),
        }
    oracle = results["oracle"]["summary"]
    for r in results.values():
        s = r["summary"]
        by_metric = {k: (s[k] / oracle[k] if oracle[k] else None)
                     for k in ("objective_per_episode", "support_rate_mean", "mean_resolution_mean")}
        r["fraction_of_oracle"] = by_metric["objective_per_episode"]
        r["fraction_of_oracle_by_metric"] = by_metric


# ---------------------------------------------------------------- figures


def write_figures(results: dict[str, Any], cfg: MissionConfig, out: Path, training_runs: list) -> dict[str, Any]:
    """The test figure (a-c, d-e), the behaviour figure and the training figure as PNGs."""
    figures = {"users_per_uav": "users_per_uav.png", "resolution_support": "resolution_support.png",
               "behaviour": "behaviour.png"}
    if any("through_mavlink" in r for r in results.values()):
        figures["through_mavlink"] = "through_mavlink.png"
        _plot_through_mavlink(results, out / figures["through_mavlink"])
    _plot_users_per_uav(results, cfg, out / figures["users_per_uav"])
    _plot_resolution_support(results, out / figures["resolution_support"])
    _plot_behaviour(results, cfg, out / figures["behaviour"])
    figures["training"] = _plot_training_runs(training_runs, out)
    return figures


def _plot_users_per_uav(results, cfg, path):
    """Test figure (a-c): one panel per scheme on the first row, the baselines on the second."""
    m, k = cfg.fleet.num_agents, cfg.fleet.num_non_agents
    rows = [r for r in ([n for n in results if n not in BASELINES], [n for n in results if n in BASELINES]) if r]
    ncols = max(len(r) for r in rows)
    fig, axes = plt.subplots(len(rows), ncols, figsize=(3.4 * ncols, 3.0 * len(rows)), sharey=True, squeeze=False)
    labels = [f"b{i + 1}" for i in range(m)] + [f"non-agent {j + 1}" for j in range(k)]
    for ax_row, names in zip(axes, rows):
        for ax in ax_row[len(names):]:
            ax.axis("off")
        for ax, name in zip(ax_row, names):
            u = np.asarray(results[name]["users_per_uav"])
            t = np.arange(1, len(u) + 1)
            for j in range(u.shape[1]):
                ax.plot(t, u[:, j], label=labels[j], ls="-" if j < m else ":")
            ax.plot(t, u.sum(1), "k--", label="all UAVs")
            ax.set(title=name, xlabel="t")
        ax_row[0].set_ylabel("users surveilled")
    axes[0, len(rows[0]) - 1].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_through_mavlink(results, path):
    """Support rate over t for each scheme: the env (solid) against the same episodes flown through MAVLink."""
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for name, r in results.items():
        if "through_mavlink" not in r:
            continue
        t = np.arange(1, len(r["support_rate"]) + 1)
        (line,) = ax.plot(t, r["support_rate"], lw=2, label=f"{name} (env)")
        ax.plot(t, r["through_mavlink"]["support_rate"], ls="--", color=line.get_color(), label=f"{name} (MAVLink)")
    ax.set(title="Support rate: env vs through MAVLink", xlabel="t", ylabel="users held / N", ylim=(0, 1))
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_resolution_support(results, path):
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for name, r in results.items():
        style = {"ls": "--", "lw": 1} if name in BASELINES else {"lw": 2}
        t = np.arange(1, len(r["support_rate"]) + 1)
        axes[0].plot(t, r["mean_resolution"], label=name, **style)
        axes[1].plot(t, r["support_rate"], label=name, **style)
    axes[0].set(title="(d) Resolution", xlabel="t", ylabel="mean resolution of live agents [p]")
    axes[1].set(title="(e) Support rate", xlabel="t", ylabel="users held by any UAV / N", ylim=(0, 1))
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_behaviour(results, cfg, path):
    """One row per scheme (then greedy and oracle), one column per snapshot t, as the paper's
    behaviour figure: users (squares, green when held), agents (stars: CommNet purple, DNN and
    baselines blue) with their coverage circles, non-agent UAVs (triangles), failed UAVs (red x)."""
    rows = [n for n in results if n not in BASELINES] + ["greedy", "oracle"]
    w, h = cfg.map.width_m, cfg.map.height_m
    from acr_flight.mdp import MdpParams

    na_r = MdpParams.from_config(cfg).non_agent_radius_m
    fig, axes = plt.subplots(len(rows), len(SNAPSHOT_TIMES), figsize=(2 * len(SNAPSHOT_TIMES), 2.1 * len(rows)),
                             squeeze=False)
    for i, name in enumerate(rows):
        traj = results[name]["trajectory"]
        users, na = np.asarray(traj["user_xy"]), np.asarray(traj["non_agent_xy"])
        for j, t in enumerate(SNAPSHOT_TIMES):
            ax = axes[i, j]
            f = traj["frames"][min(t, len(traj["frames"]) - 1)]
            held = np.asarray(f["holder"]) >= 0
            ax.scatter(users[:, 0], users[:, 1], marker="s", s=8, c=np.where(held, "tab:green", "lightgrey"))
            for xy, up in zip(na, f["non_agent_alive"]):
                ax.scatter(*xy, marker="^" if up else "x", c="tab:orange" if up else "red", s=25)
                if up:
                    ax.add_patch(plt.Circle(xy, na_r, fill=False, ec="tab:orange", ls=":", lw=0.6))
            commnet = [name == "comp1" or (name == "proposed" and a == traj["leader"]) for a in range(len(f["alive"]))]
            for xy, r, up, cn in zip(f["agent_xy"], f["radius_m"], f["alive"], commnet):
                colour = "purple" if cn else "tab:blue"
                ax.scatter(*xy, marker="*" if up else "x", c=colour if up else "red", s=40)
                if up:
                    ax.add_patch(plt.Circle(xy, r, fill=False, ec=colour, lw=0.8))
            ax.set(xlim=(0, w), ylim=(0, h), xticks=[], yticks=[], aspect="equal")
            if i == 0:
                ax.set_title(f"t={t}", fontsize=8)
            if j == 0:
                ax.set_ylabel(name)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def _plot_training_runs(training_runs: list, out: Path) -> list[str]:
    """The training figure through ``acr_flight.plots`` (one label per run: its scheme)."""
    if not training_runs:
        return []
    from acr_flight.plots import plot_training

    runs = {}
    for run in map(Path, training_runs):
        csv_path = run / "metrics.csv" if run.is_dir() else run
        if not csv_path.is_file():
            raise EvaluationError(f"--training-runs {run}: no metrics.csv")
        card = csv_path.parent / "policy.json"
        label = json.loads(card.read_text()).get("scheme", run.name) if card.is_file() else csv_path.parent.name
        runs[label if label not in runs else f"{label} ({run})"] = csv_path
    return [p.name for p in plot_training(runs, out)]


# ---------------------------------------------------------------- the report


def _flops_rows(cfg: MissionConfig) -> list[str]:
    from acr_flight import flops, mdp

    ours = flops.flops_table(mdp.obs_dim(mdp.MdpParams.from_config(cfg)), cfg.fleet.num_agents)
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
            lines.append(f"| {name} | not run (no policy) | {PAPER_USERS[name][0]}-{PAPER_USERS[name][1]} | | | "
                         f"[{PAPER_REWARD[name][0]}, {PAPER_REWARD[name][1]}] | |")
            continue
        s = results[name]["summary"]
        u = (s["users_surveilled_min"], s["users_surveilled_max"])
        rw = (s["total_reward_min"], s["total_reward_max"])
        lines.append(
            f"| {name} | {u[0]:.1f}-{u[1]:.1f} (mean {s['users_surveilled_mean']:.1f}) | "
            f"{PAPER_USERS[name][0]}-{PAPER_USERS[name][1]} | {_compare(u, PAPER_USERS[name], ' users', s['users_surveilled_mean'])} | "
            f"[{rw[0]:.0f}, {rw[1]:.0f}] (mean {s['total_reward_mean']:.0f}) | "
            f"[{PAPER_REWARD[name][0]}, {PAPER_REWARD[name][1]}] | {_compare(rw, PAPER_REWARD[name], '', s['total_reward_mean'])} |")
    lines += [
        "",
        "The paper does not give its reward's scale. Ours is dominated by r^c = log q * users held "
        "(about 7 per user per step), so an episode holding 12-15 users earns several thousand, and an "
        "episode whose agents stay stacked (omega >= omega_th) or hold few users earns a few hundred or less.",
        "",
        "## Every controller, and its fraction of the oracle",
        "",
        "J = sum over agents of log q times users held when omega < omega_th, else 0 (per step); "
        "the oracle maximises it exactly one step at a time (`acr_flight.baselines.OracleController`), so "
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
            f"{s['users_surveilled_min']:.1f}-{s['users_surveilled_max']:.1f} | {s['total_reward_mean']:.0f} |")
    wired = [n for n, r in results.items() if "through_mavlink" in r]
    if wired:
        lines += ["", "## Through MAVLink", "",
                  "The same protocol flown through the simulator and the bridge (lockstep, one fresh simulator "
                  "per episode, seeded seed + episode). Its malfunction draws and leaders are its own, so the "
                  "figures differ by chance as well as by what the wire adds (take-off energy, fix "
                  "quantisation, the leader link); the twin test (tests/bridge) shows that with the same draws "
                  "and actions the two agree exactly.", "",
                  "| scheme | support rate, env (mean over t) | through MAVLink | difference | largest per-t difference | "
                  "mean resolution, env | through MAVLink |", "|---|---:|---:|---:|---:|---:|---:|"]
        for name in wired:
            r, w = results[name], results[name]["through_mavlink"]
            diff = np.asarray(w["support_rate_difference"])
            lines.append(f"| {name} | {np.mean(r['support_rate']):.3f} | {np.mean(w['support_rate']):.3f} | "
                         f"{diff.mean():+.3f} | {diff[np.argmax(np.abs(diff))]:+.3f} | "
                         f"{np.mean(r['mean_resolution']):.0f} | {np.mean(w['mean_resolution']):.0f} |")
        lines += ["", f"![env vs MAVLink]({figures['through_mavlink']})"]
    lines += ["", "## The baselines", "",
              "- random: uniform actions. hover: action 8 (res- at 720p) every step, so the agents stay "
              "stacked at the map centre at 720p (omega = 1, so J = 0 throughout).",
              "- greedy: an agent that holds no user heads (best of the 8 moves) for the nearest uncovered "
              "user it can still reach on its battery, agents claiming targets in index order; an agent that "
              "holds users takes the action maximising its own next-step r^c with the other UAVs fixed "
              "(the resolution that maximises r^c, or a move that holds more). It ignores energy and omega.",
              "- oracle: full knowledge of the state; each step it evaluates all 10^M joint actions exactly "
              "(allocation C1-C3 and omega) and takes the one with the largest J (ties: fewer moving agents); "
              "if none meets omega < omega_th, the one with the least omega. Exact for the step, myopic "
              "over the episode; the realised J can differ only when a non-agent UAV fails in that step."]
    lines += ["", "## Figures", "",
              f"- Test figure (a-c), users surveilled per UAV over t, one panel per controller: "
              f"![users]({figures['users_per_uav']})",
              f"- Test figure (d, e), mean resolution and support rate: ![d-e]({figures['resolution_support']})",
              f"- Behaviour figure, episode 0 at t = 5, 10, ..., 40 (red x: failed UAV): "
              f"![behaviour]({figures['behaviour']})"]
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


def main_args(args) -> int:
    """The ``acr evaluate`` entry point; bad arguments raise EvaluationError, which acr turns into exit 2."""
    results, meta = evaluate(args.config, args.policies, args.episodes, args.out, args.seed, args.training_runs,
                             progress=not args.no_progress, through_mavlink=args.through_mavlink)
    for w in meta["skipped"]:
        print(f"acr evaluate: warning: {w}")
    print(f"acr evaluate: {meta['episodes']} episodes x {len(results)} controllers in {meta['wall_time_s']} s; "
          f"wrote {Path(args.out) / 'report.md'}, results.json and figures")
    return 0

