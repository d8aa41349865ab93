"""What more compute buys a training run: learning curves against wall time, and where each run ends.

Each run folder (``acr train --out``) gives its ``metrics.csv`` (the support rate of the training
worlds per metrics window, sampled actions) and its card (``policy.json``: iterations and wall
time). The plot draws the smoothed training support against the run's wall time, at the rate its
card gives, so runs of other lengths, widths or batch sizes compare at equal cost; the dashed line
is issue 14's budget of 5 minutes. The table scores each run's shipped actor (greedy) on the 200
selection worlds (seed 30,000), never the held-out ones.

    python bench/learning_curves.py --out docs/sweeps/compute.png base=RUN_DIR longer=RUN_DIR ...
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from acr_flight.config import load_config  # noqa: E402
from acr_flight.learn.curves import read_metrics, smooth  # noqa: E402
from acr_flight.learn.policy import load_policy  # noqa: E402
from acr_flight.model.protocol import rollout  # noqa: E402

SELECTION_SEED, WORLDS = 30_000, 200
BUDGET_S = 300.0


def labelled(text: str) -> tuple[str, Path]:
    label, sep, folder = text.partition("=")
    if not sep or not Path(folder, "policy.json").is_file():
        raise argparse.ArgumentTypeError(f"{text!r}: give LABEL=RUN_DIR, a finished acr train folder")
    return label, Path(folder)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=labelled, metavar="LABEL=RUN_DIR")
    ap.add_argument("--out", required=True, help="the plot (PNG)")
    a = ap.parse_args()
    cfg = load_config(None)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    width = max(len(label) for label, _ in a.runs)
    print("200 selection worlds (seed 30,000)")
    print(f"{'run':{width}} {'seed':>4} {'iterations':>10} {'wall s':>7} {'support':>8} {'empty':>6}")
    colours: dict[str, str] = {}
    for label, folder in a.runs:
        card = json.loads((folder / "policy.json").read_text())
        metrics = read_metrics(folder / "metrics.csv")
        seconds_per_iteration = card["training_wall_time_s"] / card["iterations"]
        x = np.asarray(metrics["iteration"]) * seconds_per_iteration
        # a label given again (another seed) keeps its colour and its one legend entry
        style = {"color": colours[label]} if label in colours else {"label": label}
        (line,) = ax.plot(x, smooth(metrics["support_rate"]), lw=1.2, **style)
        colours.setdefault(label, line.get_color())
        r = rollout(load_policy(folder / "policy.pt", cfg).act, cfg, WORLDS, SELECTION_SEED, fixed_layout=False)
        print(
            f"{label:{width}} {card['seed']:>4} {card['iterations']:>10} {card['training_wall_time_s']:>7.0f}"
            f" {np.mean(r['support_rate_late']):>8.3f} {np.mean(r['agents_empty']):>6.3f}",
            flush=True,
        )
    ax.axvline(BUDGET_S, color="grey", ls="--", lw=1, label="5 minutes")
    ax.set(
        xlabel="training wall time (s, one core)",
        ylabel="support rate on the training worlds (sampled actions)",
        title="MAPPO, proposed: what more compute buys",
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(a.out, dpi=100)
    print(f"plot: {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
