"""How the shipped policies behave on held-out random worlds (issue 14), checked small and with margins.

The worlds come from seed 70,000, which no training (seeds 0..), validation (10,000 + seed), card
(20,000 + seed), selection of the shipped run (30,000) or benchmark (50,000) draws from.
``bench/heldout.py`` gives the full figures on 200 worlds. These are floors the shipped actors meet
with a margin for 40 worlds' noise (measured on these worlds for the shipped actors: proposed
support 0.696, 2.5 % of its agents empty (comp1 6.2 %, comp2 5.6 %), highest mean resolution
945 p, 87 % of clustered users held above 720 p). Issue 14's support target (0.80) is met by no
trainer here, and its leader and message targets are not met by every actor: the shipped proposed
actor (seed 2 of ``mappo_mixed/``) is one of the two seeds whose message is worth next to nothing
on the 200 held-out worlds (here +0.001). They are not tests, so that a red test means a
regression; the figures for them are in docs/sweeps/README.md.
"""

import numpy as np
import pytest

from acr_flight.evaluation.baselines import baseline_controllers
from acr_flight.learn.policy import load_policy
from acr_flight.model.protocol import ActFnController, rollout
from helpers import PAPER, ROOT

WORLDS, SEED = 40, 70_000
SUPPORT_FLOOR = 0.62  # mean support t = 20..T
EMPTY_CEILING = 0.10  # share of agents whose battery empties before T
RESOLUTION_FLOOR_P = 800.0  # the highest mean resolution over t
CLUSTERED_ABOVE_720P = 0.75  # share of agent-held users held above 720 p on the clustered config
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
