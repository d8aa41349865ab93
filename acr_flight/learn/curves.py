"""Training curves (the paper's Fig. 4): total reward, loss, per-agent reward, from ``metrics.csv``.

``plot_training`` takes one run's ``metrics.csv`` or several labelled ones (the
evaluation overlays the three schemes, as the paper does in panels a and b).
"""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

PANELS = ("reward_total.png", "loss.png", "reward_per_agent.png")


def read_metrics(path: str | Path) -> dict[str, list[float]]:
    with Path(path).open() as f:
        rows = list(csv.DictReader(f))
    return {k: [float(r[k]) for r in rows] for k in (rows[0] if rows else {})}


def _smooth(y: list[float], k: int = 10) -> list[float]:
    """Trailing mean over k rows, so the trend shows through per-window noise."""
    out, acc = [], 0.0
    for i, v in enumerate(y):
        acc += v - (y[i - k] if i >= k else 0.0)
        out.append(acc / min(i + 1, k))
    return out


def plot_training(runs: str | Path | dict[str, str | Path], out_dir: str | Path, title: str = "") -> list[Path]:
    """Write the three panels as PNGs into ``out_dir``; returns their paths."""
    if not isinstance(runs, dict):
        runs = {title or "run": runs}
    data = {label: read_metrics(p) for label, p in runs.items()}
    out_dir = Path(out_dir)
    paths = [out_dir / name for name in PANELS]

    fig, ax = plt.subplots(figsize=(6, 4))
    for label, d in data.items():
        ax.plot(d.get("iteration", []), _smooth(d.get("episode_reward_total", [])), label=label)
    ax.set(xlabel="iteration", ylabel="episode reward, all agents", title="(a) Total reward")
    ax.legend()
    fig.tight_layout()
    fig.savefig(paths[0], dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    for label, d in data.items():
        ax.plot(d.get("iteration", []), _smooth(d.get("critic_loss", [])), label=f"{label} critic")
    ax.set(xlabel="iteration", ylabel="critic loss (MSBE)", title="(b) Training loss", yscale="log")
    ax.legend()
    fig.tight_layout()
    fig.savefig(paths[1], dpi=100)
    plt.close(fig)

    fig, axes = plt.subplots(1, len(data), figsize=(5 * len(data), 4), squeeze=False)
    for ax, (label, d) in zip(axes[0], data.items()):
        agents = sorted(k for k in d if k.startswith("episode_reward_agent"))
        for k in agents:
            ax.plot(d["iteration"], _smooth(d[k]), label=f"b{int(k.removeprefix('episode_reward_agent')) + 1}")
        ax.set(xlabel="iteration", ylabel="episode reward", title=f"Per-agent reward: {label}")
        ax.legend()
    fig.tight_layout()
    fig.savefig(paths[2], dpi=100)
    plt.close(fig)
    return paths
