"""The policies shipped in policies/: they load for the paper's config, carry cards, and work."""

import json

import numpy as np
import pytest

from acr_flight.config import load_config
from acr_flight.learn.policy import load_policy
from acr_flight.learn.run import training_digest
from acr_flight.model.protocol import hover_policy, late_mean, random_policy, rollout
from helpers import PAPER, ROOT

CARD_KEYS = {
    "scheme",
    "config_digest",
    "obs_layout_version",
    "obs_dim",
    "num_agents",
    "iterations",
    "seed",
    "training_wall_time_s",
    "hyperparameters",
    "test_protocol",
}


@pytest.mark.parametrize("scheme", ["proposed", "comp1", "comp2"])
def test_shipped_policy_loads_with_its_card(scheme):
    path = ROOT / "policies" / f"{scheme}.pt"
    assert path.stat().st_size < 400_000  # kilobytes: float32 actor weights only
    policy = load_policy(path, PAPER)
    assert policy.scheme == scheme
    card = json.loads((ROOT / "policies" / f"{scheme}.json").read_text())
    assert CARD_KEYS <= set(card)
    # a change to the MAVLink simulator's settings alone (config section sim) leaves the policy valid
    assert card["scheme"] == scheme and card["training_config_digest"] == training_digest(load_config(PAPER))
    proto = card["test_protocol"]
    assert proto["episodes"] == 25 and len(proto["support_rate"]) == len(proto["mean_resolution"]) == 40


def test_shipped_proposed_beats_random_on_support_rate():
    policy = load_policy(ROOT / "policies" / "proposed.pt", PAPER)
    ours = np.array(rollout(policy.act, PAPER, episodes=3, seed=1)["support_rate"])
    rand = np.array(rollout(random_policy(1), PAPER, episodes=3, seed=1)["support_rate"])
    assert ours[9:].mean() > rand[9:].mean() + 0.1


@pytest.mark.parametrize("scheme", ["proposed", "comp1", "comp2"])
def test_card_figures_are_what_the_policy_does(scheme):
    """The card's test-protocol figures come from this very file: rerunning the protocol gives them back."""
    card = json.loads((ROOT / "policies" / f"{scheme}.json").read_text())
    policy = load_policy(ROOT / "policies" / f"{scheme}.pt", PAPER)
    again = rollout(policy.act, PAPER, episodes=25, seed=card["test_protocol"]["seed"])
    assert again["support_rate"] == pytest.approx(card["test_protocol"]["support_rate"], abs=1e-9)


def test_shipped_proposed_meets_the_quality_target():
    """Issue 3: under the paper's test protocol the proposed scheme beats random and hover at every
    t >= 10 by a clear margin, and its mean support rate over t = 20..40 is at least 0.6."""
    policy = load_policy(ROOT / "policies" / "proposed.pt", PAPER)
    ours = np.array(rollout(policy.act, PAPER, episodes=25, seed=0)["support_rate"])
    rand = np.array(rollout(random_policy(0), PAPER, episodes=25, seed=0)["support_rate"])
    hover = np.array(rollout(hover_policy, PAPER, episodes=25, seed=0)["support_rate"])
    assert late_mean(ours) >= 0.6
    assert np.all(ours[9:] >= rand[9:] + 0.05) and np.all(ours[9:] >= hover[9:] + 0.05)
