"""The test protocol scores a policy the same whichever way it is handed in."""

import numpy as np

from acr_flight.config import load_config
from acr_flight.evaluation.evaluate import SchemeController
from acr_flight.learn.policy import load_policy
from acr_flight.model.env import VectorEnv
from acr_flight.model.protocol import ActFnController, rollout
from helpers import ROOT

FIGURES = ("support_rate", "support_rate_late", "leader_users", "member_users", "agents_empty")


def test_a_policy_scores_the_same_as_a_function_or_a_controller_and_its_leaders_follow_the_worlds_seed():
    cfg = load_config(None, episode__num_steps=8)
    policy = load_policy(ROOT / "policies" / "proposed.pt", cfg)
    seed, worlds = 50_123, 16
    runs = [
        rollout(policy.act, cfg, worlds, seed, fixed_layout=False),
        rollout(ActFnController("proposed", policy.act), cfg, worlds, seed, fixed_layout=False),
        rollout(SchemeController(policy), cfg, worlds, seed, fixed_layout=False),
    ]
    for r in runs[1:]:
        for key in FIGURES:
            np.testing.assert_array_equal(np.asarray(r[key]), np.asarray(runs[0][key]), err_msg=key)

    leaders = {}
    for s in (seed, seed + 1):
        c = ActFnController("proposed", policy.act)
        c.reset(VectorEnv(cfg, num_envs=worlds, seed=s, autoreset=False))
        leaders[s] = c.leader
    assert not np.array_equal(leaders[seed], leaders[seed + 1])
    env = VectorEnv(cfg, num_envs=worlds, seed=seed + 1, autoreset=False)
    env.reset(seed=seed)
    c = ActFnController("proposed", policy.act)
    c.reset(env)
    np.testing.assert_array_equal(c.leader, leaders[seed])
