"""The twin test: a mission flown through MAVLink equals the env, step for step.

With noise off and lockstep, the bridge flying a fixed action sequence against
the simulator must produce the same per-step allocation, support rate and
rewards as ``VectorEnv`` with the same seed and actions. Non-agent failures are
off here: the simulator draws them on its own clock, which starts at power-on,
not at the mission's first step.
"""

import numpy as np
import pytest

from acr_flight.bridge import lifecycle
from acr_flight.bridge.mission import Endpoints, Mission
from acr_flight.learn.policy import load_policy
from acr_flight.model.env import VectorEnv
from acr_flight.resources import shipped_policy

STEPS = 8


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_mission_through_mavlink_matches_env(sim_world, autopilot):
    cfg, _, agents, watch, mesh = sim_world(
        seed=11, autopilot=autopilot, episode__num_steps=STEPS, fleet__non_agent_failure_prob=0.0
    )
    rng = np.random.default_rng(3)
    actions = rng.integers(0, 10, (STEPS, cfg.fleet.num_agents)).tolist()
    endpoints = Endpoints(agents, watch, mesh, lockstep=True, autopilot=autopilot)
    mission = Mission(cfg, None, endpoints, seed=0, scheme="comp2", fixed_actions=actions)
    try:
        result = lifecycle.run(mission, land=False)
    finally:
        mission.close()
    assert result.steps == STEPS
    env = VectorEnv(cfg, num_envs=1, seed=11, autoreset=False)
    env.reset(seed=11)
    assert np.allclose(env.state.user_xy[0], np.array(mission.users.positions(cfg.users.num_users)), atol=1e-3)
    for t in range(STEPS):
        _, rew, _, info = env.step(np.array([actions[t]]))
        assert result.holder[t] == env.state.holder[0].tolist(), f"allocation differs at step {t + 1}"
        assert result.support_rate[t] == pytest.approx(info["support_rate"][0])
        assert result.rewards[t] == pytest.approx(rew[0].tolist(), abs=1e-2)


def test_proposed_policy_flies_with_leader_link(sim_world, tmp_path):
    cfg, _, agents, watch, mesh = sim_world(seed=2, episode__num_steps=4)
    policy = load_policy(shipped_policy("proposed"), cfg) if (shipped_policy("proposed")).exists() else None
    if policy is None:
        pytest.skip("policies/proposed.pt is not trained yet")
    mission = Mission(cfg, policy, Endpoints(agents, watch, mesh, lockstep=True), seed=5)
    try:
        result = lifecycle.run(mission, land=False)
    finally:
        mission.close()
    assert result.steps == 4
    link = result.leader_link
    # three members' embeddings to the leader each step, over the mesh: each one arrived or was counted missing
    assert link["received"] + link["missing_at_deadline"] == 3 * 4 and link["received"] > 0
    assert link["partial_means"] + link["empty_means"] <= 4
    assert len(set(result.leader)) == 1
