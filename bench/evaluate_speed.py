"""Wall time of the test protocol per controller against issue 6's budget (25 episodes x 3 schemes
x 4 baselines in 5 minutes). Schemes run from --policies if there, else from untrained nets
(same cost). Usage: python bench/evaluate_speed.py [--episodes 25] [--policies policies]"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from acr_flight import model
from acr_flight.config import load_config
from acr_flight.evaluation.evaluate import evaluate
from acr_flight.learn.networks import SCHEMES, build_nets
from acr_flight.learn.policy import save_policy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--episodes", type=int, default=25)
    ap.add_argument("--policies", default="policies")
    args = ap.parse_args()
    cfg = load_config(None)
    with tempfile.TemporaryDirectory() as tmp:
        pol = Path(args.policies)
        if not all((pol / f"{s}.pt").is_file() for s in SCHEMES):
            pol, p = Path(tmp) / "untrained", model.MdpParams.from_config(cfg)
            pol.mkdir()
            for s in SCHEMES:
                save_policy(pol / f"{s}.pt", s, build_nets(s, model.obs_dim(p)), p)
        t0 = time.perf_counter()
        _, meta = evaluate(cfg, pol, args.episodes, Path(tmp) / "out", progress=False)
        total = time.perf_counter() - t0
    print(
        json.dumps(
            {
                "episodes": args.episodes,
                "policies": str(pol),
                "rollouts_s": meta["wall_time_s"],
                "with_figures_and_report_s": round(total, 2),
                "budget_s": 300,
                "seconds_per_controller": meta["seconds_per_controller"],
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
