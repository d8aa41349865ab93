"""Training curves (the paper's Fig. 4): total reward, loss, per-agent reward, from ``metrics.csv``.

``plot_training`` takes one run's ``metrics.csv`` or several labelled ones (the
evaluation overlays the three schemes, as the paper does in panels a and b); a label with
several runs (``acr evaluate --sweep``: a scheme's seeds) is drawn as a mean with a 95 % band.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

PANELS = ("reward_total.png", "loss.png", "reward_per_agent.png")


def read_metrics(path: str | Path) -> dict[str, list[float]]:
    with Path(path).open() as f:
        rows = list(csv.DictReader(f))
    return {k: [float(r[k]) for r in rows] for k in (rows[0] if rows else {})}


def smooth(y: list[float], k: int = 10) -> list[float]:
    """Trailing mean over k rows, so the trend shows through per-window noise."""
    out, acc = [], 0.0
    for i, v in enumerate(y):
        acc += v - (y[i - k] if i >= k else 0.0)
        out.append(acc / min(i + 1, k))
    return out


def _band(ax, x, runs: list[dict[str, list[float]]], key: str, **style) -> None:
    """The smoothed curve of ``key``: one run as a line; several (seeds) as their mean and 95 % band."""
    from acr_flight.intervals import mean_interval

    n = min(len(r.get(key, [])) for r in runs)
    mean, lo, hi = mean_interval([smooth(r.get(key, [])[:n]) for r in runs])
    (line,) = ax.plot(x[:n], mean, **style)
    if len(runs) > 1:
        ax.fill_between(x[:n], lo, hi, color=line.get_color(), alpha=0.2, lw=0)


def plot_training(
    runs: str | Path | Mapping[str, str | Path | Sequence[str | Path]], out_dir: str | Path, title: str = ""
) -> list[Path]:
    """Write the three panels as PNGs into ``out_dir``; returns their paths.

    A label given several ``metrics.csv`` (a scheme's seeds) is drawn as their mean with a 95 % band.
    """
    groups = runs if isinstance(runs, Mapping) else {title or "run": runs}
    data = {
        label: [read_metrics(p) for p in ([paths] if isinstance(paths, (str, Path)) else paths)]
        for label, paths in groups.items()
    }
    out_dir = Path(out_dir)
    paths = [out_dir / name for name in PANELS]
    seeds = {label: f"{label} ({len(d)} seeds)" if len(d) > 1 else label for label, d in data.items()}

    fig, ax = plt.subplots(figsize=(6, 4))
    for label, d in data.items():
        _band(ax, d[0].get("iteration", []), d, "episode_reward_total", label=seeds[label])
    ax.set(xlabel="iteration", ylabel="episode reward, all agents", title="(a) Total reward")
    ax.legend()
    fig.tight_layout()
    fig.savefig(paths[0], dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    for label, d in data.items():
        _band(ax, d[0].get("iteration", []), d, "critic_loss", label=f"{seeds[label]} critic")
    positive = any(v > 0 for d in data.values() for run in d for v in run.get("critic_loss", []))
    # log-scaled once there is a loss to show (a run too short to update the critic has none)
    ax.set(
        xlabel="iteration",
        ylabel="critic loss (MSBE)",
        title="(b) Training loss",
        yscale="log" if positive else "linear",
    )
    ax.legend()
    fig.tight_layout()
    fig.savefig(paths[1], dpi=100)
    plt.close(fig)

    fig, axes = plt.subplots(1, len(data), figsize=(5 * len(data), 4), squeeze=False)
    for ax, (label, d) in zip(axes[0], data.items()):
        agents = sorted(k for k in d[0] if k.startswith("episode_reward_agent"))
        for k in agents:
            _band(ax, d[0]["iteration"], d, k, label=f"b{int(k.removeprefix('episode_reward_agent')) + 1}")
        ax.set(xlabel="iteration", ylabel="episode reward", title=f"Per-agent reward: {seeds[label]}")
        ax.legend()
    fig.tight_layout()
    fig.savefig(paths[2], dpi=100)
    plt.close(fig)
    return paths
