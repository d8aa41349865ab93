"""Support rate as the fleet degrades, through MAVLink against the simulator (issue 7):

    python bench/degradation.py [--steps N] [--seeds S]

- against leader-link loss: ``sim.mesh_loss_pct`` 0 / 10 / 30 / 50 % drops frames on the agents'
  radio mesh alone (commands and telemetry are untouched), so only the CommNet messages suffer;
- against lost agents: 0..3 agents' links cut at ``CUT_AT_S`` (just after take-off), so the
  bridge marks them lost and masks them (the leader re-elected if it was one).

Each row is ``acr mission run`` (shipped proposed policy, lockstep simulator in its own process)
over ``--seeds`` seeds; support rate is the mean over steps and seeds, with the per-seed range.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

from acr_flight.config import load_config

#: Agents reach survey altitude at about 22 s sim time; a cut here is lost before step 0 is scored.
CUT_AT_S = 25.0
LOSSES_PCT = (0.0, 10.0, 30.0, 50.0)
LOST_AGENTS = (0, 1, 2, 3)


def mission(tmp: Path, name: str, seed: int, steps: int, **sim) -> dict:
    """One ``acr mission run`` with these sim settings; returns its summary.json."""
    cfg = load_config(episode__num_steps=steps, **{f"sim__{k}": v for k, v in sim.items()})
    path = tmp / f"{name}-{seed}.yaml"
    path.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
    out = tmp / f"{name}-{seed}"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "acr_flight.cli",
            "mission",
            "run",
            str(path),
            "--scheme",
            "proposed",
            "--out",
            str(out),
            "--seed",
            str(seed),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"{name} seed {seed}: exit {proc.returncode}\n{proc.stderr[-2000:]}")
    return json.loads((out / "summary.json").read_text())


def row(label: str, summaries: list[dict]) -> str:
    per_seed = [float(np.mean(s["support_rate"])) for s in summaries]
    missing = [s.get("leader_link", {}).get("missing_at_deadline", 0) for s in summaries]
    return (
        f"{label:<22} support {np.mean(per_seed):.3f}  (seeds {min(per_seed):.3f}..{max(per_seed):.3f})  "
        f"leader-link chunks missing at deadline {sum(missing)}"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=10, help="decision steps per mission")
    ap.add_argument("--seeds", type=int, default=3, help="missions per row (seeds 0..S-1)")
    args = ap.parse_args()
    seeds = range(args.seeds)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        print(f"support rate vs leader-link loss ({args.steps} steps, {args.seeds} seeds, proposed scheme)")
        for loss in LOSSES_PCT:
            runs = [mission(tmp, f"loss{loss:g}", s, args.steps, mesh_loss_pct=loss) for s in seeds]
            print(row(f"  mesh loss {loss:g} %", runs), flush=True)
        print("support rate vs lost agents (links cut at 25 s sim time)")
        for n in LOST_AGENTS:
            cuts = [{"vehicle": i, "at_s": CUT_AT_S} for i in range(n)]
            runs = [mission(tmp, f"lost{n}", s, args.steps, link_cuts=cuts) for s in seeds]
            lost = [sum(1 for e in r["events"] if "lost (no heartbeat)" in e) for r in runs]
            print(row(f"  {n} agent(s) lost", runs) + f"  lost events {lost}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
