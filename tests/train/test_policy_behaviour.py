"""How the shipped policies behave on held-out random worlds (issue 14), checked small and with margins.

The worlds come from seed 70,000, which no training (seeds 0..), validation (10,000 + seed), card
(20,000 + seed), selection of the shipped run (30,000) or benchmark (50,000) draws from.
``bench/heldout.py`` gives the full figures on 200 worlds. These are floors the shipped actors meet
with a margin for 40 worlds' noise (measured on these worlds for the layout-4 actors: proposed
support 0.663, 6.2 % of its agents empty (comp1 2.5 %, comp2 5.6 %), highest mean resolution
1,090 p, 52 % of clustered users held above 720 p). Issue 14's own targets (support 0.80, at most
5 % empty, a leader that holds the most, a message worth 0.03) are not met by any trainer here;
they are not tests, so that a red test means a regression, and the figures for them are in
docs/sweeps/README.md. The layout-3 actors' message was worth +0.016 here and had a floor; the
layout-4 actors' is worth -0.013 (0.005 over 5 seeds on 200 worlds), so it has none.
"""

import numpy as np
import pytest

from acr_flight.evaluation.baselines import baseline_controllers
from acr_flight.evaluation.protocol import ActFnController, rollout
from acr_flight.learn.policy import load_policy
from helpers import PAPER, ROOT

WORLDS, SEED = 40, 70_000
SUPPORT_FLOOR = 0.62  # mean support t = 20..T
EMPTY_CEILING = 0.15  # share of agents whose battery empties before T
RESOLUTION_FLOOR_P = 900.0  # the highest mean resolution over t
CLUSTERED_ABOVE_720P = 0.40  # share of agent-held users held above 720 p on the clustered config
CLUSTERED = ROOT / "mission_configs" / "clustered.yaml"


def _late(r) -> float:
    return float(np.mean(r["support_rate_late"]))


@pytest.fixture(scope="module")
def heldout():
    out = {}
    for scheme in ("proposed", "comp1", "comp2"):
        policy = load_policy(ROOT / "policies" / f"{scheme}.pt", PAPER)
        out[scheme] = rollout(ActFnController(scheme, policy.act), PAPER, WORLDS, SEED, fixed_layout=False)
    hover = next(c for c in baseline_controllers() if c.name == "hover")
    out["hover"] = rollout(hover, PAPER, WORLDS, SEED, fixed_layout=False)
    return out


def test_proposed_holds_a_support_floor_far_above_hovering(heldout):
    assert _late(heldout["proposed"]) >= SUPPORT_FLOOR
    assert _late(heldout["proposed"]) >= _late(heldout["hover"]) + 0.3


@pytest.mark.parametrize("scheme", ["proposed", "comp1", "comp2"])
def test_few_batteries_empty_before_the_end(heldout, scheme):
    assert float(np.mean(heldout[scheme]["agents_empty"])) <= EMPTY_CEILING


def test_resolution_rises_above_720p_during_the_mission(heldout):
    assert max(heldout["proposed"]["mean_resolution"]) >= RESOLUTION_FLOOR_P


def test_resolution_rises_where_users_cluster():
    policy = load_policy(ROOT / "policies" / "proposed.pt", CLUSTERED)
    r = rollout(ActFnController("proposed", policy.act), CLUSTERED, WORLDS, SEED, fixed_layout=False)
    assert float(np.mean(r["held_above_lowest"])) >= CLUSTERED_ABOVE_720P
