"""Choose the policies ``policies/`` ships: per scheme, the sweep run with the best selection score.

Each finished run of the given ``acr sweep`` folders is scored on ``--worlds`` random worlds from
``--seed`` (default 200 from 30,000): the mean support rate over t = 20..T. That seed range is
disjoint from training (0..), validation (10,000 + seed), the card's held-out check (20,000 +
seed) and the held-out figures of ``bench/heldout.py`` (50,000) and the behaviour tests (70,000),
so the figures reported for the shipped policies stay held-out. The winner's ``policy.pt`` and
card are copied to ``DEST/<scheme>.pt`` / ``.json``; the card's ``shipped_from`` names the run and
every candidate's score.

    python bench/select_shipped.py --to policies docs-sweep-runs/mappo [more sweep folders]
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import numpy as np

from acr_flight.learn.args import settings_read
from acr_flight.learn.networks import SCHEMES
from acr_flight.learn.policy import load_policy
from acr_flight.learn.sweep import done_runs, load_manifest, run_config
from acr_flight.model.protocol import rollout


def finished_runs(sweeps: list[Path]) -> dict[str, tuple[Path, str, dict]]:
    """Every done run of the sweeps, by ``<sweep folder>/<run id>``: (sweep folder, run id, run)."""
    return {
        f"{sweep.name}/{run_id}": (sweep, run_id, run)
        for sweep in sweeps
        for run_id, run in done_runs(load_manifest(sweep)).items()
    }


def shipped_card(folder: Path, name: str, scores: dict[str, float], worlds: int, seed: int) -> dict:
    """The run's card as shipped: the paper's config path, only its trainer's settings, and how it was chosen."""
    card = json.loads((folder / "policy.json").read_text())
    card["config"] = "mission_configs/paper.yaml"
    card["hyperparameters"] = settings_read(card["hyperparameters"], card["algorithm"], card["scheme"])
    card["shipped_from"] = {
        "run": name,
        "selection": f"best mean support t=20..T on {worlds} random selection worlds (seed {seed}) "
        f"among {len(scores)} runs",
        "scores": {k: round(v, 4) for k, v in sorted(scores.items())},
    }
    return card


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sweeps", nargs="+", type=Path, help="acr sweep folders")
    ap.add_argument("--to", type=Path, required=True, help="where the chosen policies go (policies/)")
    ap.add_argument("--worlds", type=int, default=200)
    ap.add_argument("--seed", type=int, default=30_000)
    a = ap.parse_args()
    runs = finished_runs(a.sweeps)
    a.to.mkdir(parents=True, exist_ok=True)
    for scheme in SCHEMES:
        scores = {}
        for name, (sweep, run_id, run) in runs.items():
            if run["scheme"] == scheme:
                cfg = run_config(sweep, run_id)
                policy = load_policy(sweep / run_id / "policy.pt", cfg)
                figures = rollout(policy.act, cfg, a.worlds, a.seed, fixed_layout=False)
                scores[name] = float(np.mean(figures["support_rate_late"]))
                print(f"{name:32} {scores[name]:.4f}", flush=True)
        if not scores:
            print(f"{scheme}: no finished run; {a.to / scheme}.pt left as it is")
            continue
        best = max(scores, key=scores.__getitem__)
        sweep, run_id, _ = runs[best]
        folder = sweep / run_id
        card = shipped_card(folder, best, scores, a.worlds, a.seed)
        shutil.copy(folder / "policy.pt", a.to / f"{scheme}.pt")
        (a.to / f"{scheme}.json").write_text(json.dumps(card, indent=1))
        print(f"{scheme} <- {best}", flush=True)


if __name__ == "__main__":
    main()
