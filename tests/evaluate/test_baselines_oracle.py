"""The oracle is the exact one-step maximiser of J: checked by brute force over every joint action."""

import numpy as np
import pytest

from acr_flight import model
from acr_flight.evaluation import baselines as bl
from acr_flight.model.env import VectorEnv
from acr_flight.model.protocol import step_objective


def realised_objective(env: VectorEnv, state, actions: np.ndarray) -> np.ndarray:
    """J after stepping ``state`` (one world) with each row of ``actions`` (J, M), by the env itself."""
    n = len(actions)
    trial = VectorEnv(env.config, num_envs=n, seed=0, autoreset=False)
    trial.state = type(state)(**{k: np.repeat(getattr(state, k), n, 0) for k in state.__dataclass_fields__})
    _, _, _, info = trial.step(actions)
    m = env.params.num_agents
    return step_objective(env.params, info["resolution_p"], info["users_per_uav"][:, :m], info["omega"])


def states_along(env: VectorEnv, steps: int, rng: np.random.Generator):
    """Copies of the state of one world after 0..steps random actions."""
    env.reset()
    yield env.state.copy()
    for _ in range(steps):
        env.step(rng.integers(0, model.NUM_ACTIONS, (1, env.params.num_agents)))
        yield env.state.copy()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_oracle_matches_brute_force_on_two_agents(seed):
    env = VectorEnv(
        num_envs=1,
        seed=seed,
        autoreset=False,
        fleet__num_agents=2,
        fleet__num_non_agents=1,
        users__num_users=8,
        fleet__non_agent_failure_prob=0.0,
    )
    joint = np.stack(np.unravel_index(np.arange(100), (10, 10)), -1)
    oracle = bl.OneStepOracleController()
    for state in states_along(env, 6, np.random.default_rng(seed)):
        brute = realised_objective(env, state, joint).max()
        env.state = state.copy()
        actions = oracle.act(None, env)
        assert oracle.planned_objective[0] == pytest.approx(brute, abs=1e-9)
        assert realised_objective(env, state, actions)[0] == pytest.approx(brute, abs=1e-9)


def test_decomposed_keys_agree_with_allocate():
    """surveillance_of(max key) is sum log q * held under model.allocate, on random worlds."""
    env = VectorEnv(num_envs=64, seed=3, autoreset=False, users__num_users=40)
    p, rng = env.params, np.random.default_rng(3)
    s = env.state
    s.agent_xy = rng.random(s.agent_xy.shape) * 2400
    s.res_idx = rng.integers(0, 3, s.res_idx.shape)
    s.agent_alive = rng.random(s.agent_alive.shape) < 0.8
    s.non_agent_alive = rng.random(s.non_agent_alive.shape) < 0.7
    keys = bl.coverage_keys(
        p, s.agent_xy, p.coverage_radius_m[s.res_idx], p.resolutions_p[s.res_idx], s.agent_alive, s.user_xy
    )
    got = bl.surveillance_of(keys.max(1), bl.non_agent_keys(p, s))
    holder = model.allocate_world(p, s)
    held = model.held_counts(holder, p.num_agents + p.num_non_agents)[:, : p.num_agents]
    want = (np.log(p.resolutions_p[s.res_idx]) * held).sum(1)
    np.testing.assert_allclose(got, want, atol=1e-9)


def test_oracle_at_least_greedy_at_least_random_on_a_fixed_state():
    env = VectorEnv(num_envs=1, seed=5, autoreset=False, protocol__fixed_layout=True, fleet__non_agent_failure_prob=0.0)
    env.reset()
    env.state.agent_xy[0] = [[700, 700], [1700, 700], [700, 1700], [1700, 1700]]
    env.state.holder = model.allocate_world(env.params, env.state)
    state = env.state.copy()
    j = {}
    for c in (bl.OneStepOracleController(), bl.GreedyController()):
        env.state = state.copy()
        j[c.name] = realised_objective(env, state, c.act(None, env))[0]
    j["random"] = realised_objective(env, state, np.random.default_rng(0).integers(0, 10, (200, 4))).mean()
    assert j["oracle"] >= j["greedy"] >= j["random"]
    assert j["greedy"] > j["random"]


def test_oracle_matches_brute_force_on_three_agents():
    """1000 joint actions: the joint maximum built over three agent axes."""
    env = VectorEnv(
        num_envs=1,
        seed=11,
        autoreset=False,
        fleet__num_agents=3,
        fleet__num_non_agents=2,
        users__num_users=15,
        fleet__non_agent_failure_prob=0.0,
    )
    joint = np.stack(np.unravel_index(np.arange(1000), (10, 10, 10)), -1)
    oracle = bl.OneStepOracleController(first_chunk=8)
    for state in list(states_along(env, 8, np.random.default_rng(11)))[::4]:
        env.state = state.copy()
        oracle.act(None, env)
        assert oracle.planned_objective[0] == pytest.approx(realised_objective(env, state, joint).max(), abs=1e-9)
