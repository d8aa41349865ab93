"""Could a policy of s_m alone reach the planner? The planner beside itself run on each agent's own view (issue 14).

``planner`` knows every battery and plans the fleet at once. ``planner-own-view``
(``evaluation.planner.OwnViewPlannerController``) has every agent solve the same plan from what
its own observation s_m holds, again at every step, with no message and no memory: a
decentralised policy pi(s_m). Where the two score alike, what the learned actors miss is not
information the observation lacks. Figures as in ``bench/heldout.py``, on held-out worlds.

    python bench/own_view_planner.py [--config mission_configs/clustered.yaml] [--worlds 200] [--seed 50000]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from acr_flight.config import load_config
from acr_flight.evaluation.planner import OwnViewPlannerController, PlannerController

sys.path.insert(0, str(Path(__file__).parent))
import heldout  # noqa: E402  (bench/heldout.py, beside this file)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=None)
    ap.add_argument("--worlds", type=int, default=200)
    ap.add_argument("--seed", type=int, default=50_000)
    a = ap.parse_args()
    cfg = load_config(a.config)
    print(f"{a.config or 'paper.yaml'}: {a.worlds} held-out worlds from seed {a.seed}")
    heldout.header("controller", "  seconds")
    for controller in (PlannerController(), OwnViewPlannerController()):
        t0 = time.perf_counter()
        figs = heldout.figures(controller, cfg, a.worlds, a.seed)
        heldout.row(controller.name, figs, f"  {time.perf_counter() - t0:7.0f}")


if __name__ == "__main__":
    main()
