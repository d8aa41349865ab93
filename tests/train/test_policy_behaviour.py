"""How the shipped policies behave on held-out random worlds (issue 14), checked small and with margins.

The worlds come from seed 70,000, which no training (seeds 0..), validation (10,000 + seed), card
(20,000 + seed) or benchmark (50,000) draws from. ``bench/heldout.py`` gives the full figures on 200
worlds; these floors sit below them by a margin for 40 worlds' noise, and above what the actors
shipped before layout 3 did (support 0.654, 21 % of agents empty, the message worth +0.002).
"""

import numpy as np
import pytest

from acr_flight.evaluation.baselines import baseline_controllers
from acr_flight.evaluation.protocol import ActFnController, rollout
from acr_flight.learn.policy import load_policy
from helpers import PAPER, ROOT

WORLDS, SEED = 40, 70_000
CLUSTERED = ROOT / "mission_configs" / "clustered.yaml"


def _late(r) -> float:
    return float(np.mean(r["support_rate_late"]))


@pytest.fixture(scope="module")
def heldout():
    out = {}
    for scheme in ("proposed", "comp1", "comp2"):
        policy = load_policy(ROOT / "policies" / f"{scheme}.pt", PAPER)
        out[scheme] = rollout(ActFnController(scheme, policy.act), PAPER, WORLDS, SEED, fixed_layout=False)
        if scheme == "proposed":
            unheard = ActFnController("unheard", policy.act_leader_unheard)
            out["unheard"] = rollout(unheard, PAPER, WORLDS, SEED, fixed_layout=False)
    greedy = next(c for c in baseline_controllers() if c.name == "greedy")
    out["greedy"] = rollout(greedy, PAPER, WORLDS, SEED, fixed_layout=False)
    return out


def test_proposed_holds_a_support_floor_above_the_greedy_baseline(heldout):
    assert _late(heldout["proposed"]) >= SUPPORT_FLOOR
    assert _late(heldout["proposed"]) >= _late(heldout["greedy"]) + 0.02


@pytest.mark.parametrize("scheme", ["proposed", "comp1", "comp2"])
def test_few_batteries_empty_before_the_end(heldout, scheme):
    assert float(np.mean(heldout[scheme]["agents_empty"])) <= EMPTY_CEILING


def test_the_leader_holds_at_least_as_many_users_as_a_member(heldout):
    r = heldout["proposed"]
    assert float(np.mean(r["leader_users"])) >= float(np.mean(r["member_users"])) - LEADER_MARGIN


def test_the_leader_s_message_is_worth_support(heldout):
    assert _late(heldout["proposed"]) - _late(heldout["unheard"]) >= MESSAGE_WORTH


def test_resolution_rises_where_users_cluster():
    policy = load_policy(ROOT / "policies" / "proposed.pt", CLUSTERED)
    r = rollout(ActFnController("proposed", policy.act), CLUSTERED, WORLDS, SEED, fixed_layout=False)
    assert float(np.mean(r["held_above_lowest"])) >= CLUSTERED_ABOVE_720P
