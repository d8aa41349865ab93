"""``mission.png``: one flown mission at a glance."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def plot_mission(summary: dict, width_m: float, height_m: float, path: str | Path) -> Path:
    """One flown mission at a glance: the agents' trails over the users (coloured by who held
    them at the end), and support rate and batteries over t."""
    import numpy as np

    xy = np.asarray(summary["agent_xy"])  # (T, M, 2)
    fig, (ax_map, ax_t) = plt.subplots(1, 2, figsize=(11, 4.6), gridspec_kw={"width_ratios": [1, 1.3]})
    colours = plt.get_cmap("tab10")
    if summary.get("user_xy"):
        users = np.asarray(summary["user_xy"])
        holder = np.asarray(summary["holder"][-1]) if summary.get("holder") else np.full(len(users), -1)
        ax_map.scatter(
            users[:, 0],
            users[:, 1],
            s=14,
            marker="s",
            c=[colours(h) if h >= 0 else "lightgrey" for h in holder],
            zorder=3,
        )
    for i in range(xy.shape[1] if xy.size else 0):
        ax_map.plot(xy[:, i, 0], xy[:, i, 1], "-o", ms=2, lw=1, color=colours(i), label=f"uav_{i}")
        ax_map.scatter(*xy[-1, i], marker="*", s=120, color=colours(i), edgecolor="k", zorder=4)
    ax_map.set(
        xlim=(0, width_m),
        ylim=(0, height_m),
        aspect="equal",
        title="trails; users by final holder",
        xlabel="x east [m]",
        ylabel="y north [m]",
    )
    ax_map.legend(fontsize=7, loc="upper right")
    t = np.arange(1, summary["steps"] + 1)
    ax_t.plot(t, summary["support_rate"], "k-", lw=2, label="support rate")
    ax_t.set(
        xlabel="t (decision step)", ylabel="support rate", ylim=(0, 1), title=f"{summary.get('scheme', '')} mission"
    )
    ax_b = ax_t.twinx()
    battery = np.asarray(summary["battery_wh"])
    for i in range(battery.shape[1] if battery.size else 0):
        ax_b.plot(t, battery[:, i], ":", color=colours(i))
    ax_b.set_ylabel("usable battery [Wh] (dotted)")
    ax_t.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return Path(path)
