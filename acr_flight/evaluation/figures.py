"""The figures of ``acr evaluate``: the paper's test figure (a-e), the behaviour figure, training curves."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from acr_flight.actor import SCHEMES, Scheme  # noqa: E402
from acr_flight.config import ConfigError, MissionConfig  # noqa: E402
from acr_flight.evaluation.baselines import BASELINES  # noqa: E402
from acr_flight.model import MdpParams  # noqa: E402

SNAPSHOT_TIMES = (5, 10, 15, 20, 25, 30, 35, 40)


def write_figures(results: dict[str, Any], cfg: MissionConfig, out: Path, training_runs: list) -> dict[str, Any]:
    """The test figure (a-c, d-e), the behaviour figure and the training figure as PNGs."""
    figures: dict[str, Any] = {
        "users_per_uav": "users_per_uav.png",
        "resolution_support": "resolution_support.png",
        "behaviour": "behaviour.png",
    }
    if any("through_mavlink" in r for r in results.values()):
        figures["through_mavlink"] = "through_mavlink.png"
        _plot_through_mavlink(results, out / figures["through_mavlink"])
    _plot_users_per_uav(results, cfg, out / figures["users_per_uav"])
    _plot_resolution_support(results, out / figures["resolution_support"])
    _plot_behaviour(results, cfg, out / figures["behaviour"])
    if any(results[n].get("leader_users") is not None for n in results if n not in BASELINES):
        figures["leader_members"] = "leader_members.png"
        _plot_leader_members(results, out / figures["leader_members"])
    figures["training"] = _plot_training_runs(training_runs, out)
    return figures


def _band(ax, t, r: dict[str, Any], key: str, **style) -> None:
    """``r[key]`` over t; where ``r`` is a mean across seeds (``r["interval"]``), its 95 % band too."""
    (line,) = ax.plot(t, r[key], **style)
    band = r.get("interval", {}).get(key)
    if band is not None:
        ax.fill_between(t, band[0], band[1], color=line.get_color(), alpha=0.2, lw=0)


def _plot_users_per_uav(results, cfg, path):
    """Test figure (a-c): one panel per scheme on the first row, the baselines on the second."""
    m, k = cfg.fleet.num_agents, cfg.fleet.num_non_agents
    rows = [r for r in ([n for n in results if n not in BASELINES], [n for n in results if n in BASELINES]) if r]
    ncols = max(len(r) for r in rows)
    fig, axes = plt.subplots(len(rows), ncols, figsize=(3.4 * ncols, 3.0 * len(rows)), sharey=True, squeeze=False)
    labels = [f"b{i + 1}" for i in range(m)] + [f"non-agent {j + 1}" for j in range(k)]
    for ax_row, names in zip(axes, rows):
        for ax in ax_row[len(names) :]:
            ax.axis("off")
        for ax, name in zip(ax_row, names):
            u = np.asarray(results[name]["users_per_uav"])
            t = np.arange(1, len(u) + 1)
            for j in range(u.shape[1]):  # seven bands would hide each other: only the total has one
                ax.plot(t, u[:, j], label=labels[j], ls="-" if j < m else ":")
            _band(ax, t, results[name], "users_surveilled", color="k", ls="--", label="all UAVs")
            ax.set(title=name, xlabel="t")
        ax_row[0].set_ylabel("users surveilled")
    axes[0, len(rows[0]) - 1].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_through_mavlink(results, path):
    """Support rate over t for each scheme: the env (solid) against the same episodes flown through MAVLink."""
    fig, ax = plt.subplots(figsize=(6, 3.6))
    flavours = set()
    for name, r in results.items():
        if "through_mavlink" not in r:
            continue
        wire = r["through_mavlink"]
        flavour = wire.get("autopilot", "px4")
        flavours.add(flavour)
        t = np.arange(1, len(r["support_rate"]) + 1)
        (line,) = ax.plot(t, r["support_rate"], lw=2, label=f"{name} (env)")
        ax.plot(t, wire["support_rate"], ls="--", color=line.get_color(), label=f"{name} (MAVLink, {flavour})")
    title = f"Support rate: env vs through MAVLink ({', '.join(sorted(flavours))} flavour)"
    ax.set(title=title, xlabel="t", ylabel="users held / N", ylim=(0, 1))
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_resolution_support(results, path):
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for name, r in results.items():
        style = {"ls": "--", "lw": 1} if name in BASELINES else {"lw": 2}
        t = np.arange(1, len(r["support_rate"]) + 1)
        _band(axes[0], t, r, "mean_resolution", label=name, **style)
        _band(axes[1], t, r, "support_rate", label=name, **style)
    axes[0].set(title="(d) Resolution", xlabel="t", ylabel="mean resolution of live agents [p]")
    axes[1].set(title="(e) Support rate", xlabel="t", ylabel="users held by any UAV / N", ylim=(0, 1))
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_leader_members(results, path):
    """Fig. 6's claim in numbers: users held per step by the leader against a member, per scheme.
    Only in ``proposed`` is the leader special (it runs the CommNet); comp1 and comp2 draw one the
    same way, so theirs show what any agent holds."""
    names = [n for n in results if n not in BASELINES and results[n].get("leader_users") is not None]
    fig, axes = plt.subplots(1, len(names), figsize=(3.8 * len(names), 3.2), sharey=True, squeeze=False)
    for ax, name in zip(axes[0], names):
        t = np.arange(1, len(results[name]["leader_users"]) + 1)
        _band(ax, t, results[name], "leader_users", label="leader (CommNet)" if name == Scheme.PROPOSED else "leader")
        _band(ax, t, results[name], "member_users", ls="--", label="member (mean)")
        ax.set(title=name if name == Scheme.PROPOSED else f"{name} (no leader role)", xlabel="t")
        ax.legend(fontsize=7)
    axes[0, 0].set_ylabel("users held by the agent")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_behaviour(results, cfg, path):
    """One row per scheme (then greedy, the one-step oracle and the planner), one column per snapshot t, as the paper's
    behaviour figure: users (squares, green when held), agents (stars: CommNet purple, DNN and
    baselines blue) with their coverage circles, non-agent UAVs (triangles), failed UAVs (red x)."""
    rows = [n for n in results if n not in BASELINES] + ["greedy", "oracle", "planner"]
    w, h = cfg.map.width_m, cfg.map.height_m
    na_r = MdpParams.from_config(cfg).non_agent_radius_m
    fig, axes = plt.subplots(
        len(rows), len(SNAPSHOT_TIMES), figsize=(2 * len(SNAPSHOT_TIMES), 2.1 * len(rows)), squeeze=False
    )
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
            commnet = [
                name in SCHEMES and Scheme(name).net_for(a == traj["leader"]) == "commnet"
                for a in range(len(f["alive"]))
            ]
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
    """The training figure through ``learn.curves`` (one label per run: its scheme)."""
    if not training_runs:
        return []
    from acr_flight.learn.curves import plot_training

    runs: dict[str, str | Path] = {}
    for run in map(Path, training_runs):
        csv_path = run / "metrics.csv" if run.is_dir() else run
        if not csv_path.is_file():
            raise ConfigError(f"--training-runs {run}: no metrics.csv")
        card = csv_path.parent / "policy.json"
        label = json.loads(card.read_text()).get("scheme", run.name) if card.is_file() else csv_path.parent.name
        runs[label if label not in runs else f"{label} ({run})"] = csv_path
    return [p.name for p in plot_training(runs, out)]
