"""VectorEnv's contract (shapes, auto-reset, protocol) and the PettingZoo view."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from acr_flight import model
from acr_flight.model.env import VectorEnv, parallel_env


def test_shapes_and_autoreset():
    env = VectorEnv(num_envs=3, seed=0)
    obs = env.reset()
    assert obs.shape == (3, 4, model.obs_dim(env.params)) and obs.dtype == np.float32
    hover = np.full((3, 4), 8)
    for t in range(1, 41):
        obs, rew, done, info = env.step(hover)
        assert rew.shape == (3, 4) and done.shape == (3,)
        assert done.all() == (t == 40)
    assert "final_obs" in info
    assert np.all(env.state.t == 0)  # reset in the same call
    assert np.allclose(obs[:, :, :2], 0.5)  # new episode: agents back at the map centre
    assert info["final_obs"].shape == obs.shape  # all three finished together
    assert not np.array_equal(info["final_obs"][:, :, 2:5], obs[:, :, 2:5])


def test_final_obs_holds_only_the_finished_worlds():
    env = VectorEnv(num_envs=3, seed=0, energy__battery_wh=10.0)  # flying empties it in 4 steps, hovering in 5
    env.reset()
    fly_in_world_1 = np.array([[8] * 4, [0] * 4, [8] * 4])
    for _ in range(3):
        env.step(fly_in_world_1)
    before = env.state.copy()
    obs, _, done, info = env.step(fly_in_world_1)
    assert done.tolist() == [False, True, False]
    assert info["final_obs"].shape == (1, 4, env.obs_dim)
    assert not info["final_obs"].any()  # every agent of world 1 is dead: its last observation is all masked
    assert obs[1, :, :2] == pytest.approx(0.5) and env.state.t[1] == 0  # and world 1 started over
    assert np.all(env.state.t[[0, 2]] == before.t[[0, 2]] + 1)


def test_agents_start_stacked_and_hovering_costs_energy():
    env = VectorEnv(num_envs=1, seed=1)
    env.reset()
    _, rew, _, info = env.step(np.full((1, 4), 8))
    # All four at the centre with identical circles: omega = 1, so no utilization reward.
    assert info["omega"][0] == pytest.approx(1.0)
    assert info["battery_wh"][0] == pytest.approx(100 - 128.89 / 60 - 5 / 60)
    assert np.all(info["reward_utilization"] == 0)


def test_battery_runs_out_and_agent_drops():
    env = VectorEnv(num_envs=1, seed=0, autoreset=False, energy__battery_wh=10.0)
    env.reset()
    for _ in range(4):
        _, rew, done, info = env.step(np.zeros((1, 4), dtype=int))
    assert not info["alive"].any() and done[0]
    assert np.all(info["battery_wh"] == 0)


def test_bad_actions_rejected():
    env = VectorEnv(num_envs=2)
    env.reset()
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((2, 3), dtype=int))
    with pytest.raises(ValueError, match="lie in"):
        env.step(np.full((2, 4), 10))


def test_test_protocol_fixes_users_and_non_agents():
    a = VectorEnv(num_envs=2, seed=1, protocol__fixed_layout=True)
    b = VectorEnv(num_envs=1, seed=99, protocol__fixed_layout=True)
    assert np.array_equal(a.state.user_xy[0], a.state.user_xy[1])
    assert np.array_equal(a.state.user_xy[0], b.state.user_xy[0])
    assert np.array_equal(a.state.non_agent_xy[0], b.state.non_agent_xy[0])
    free = VectorEnv(num_envs=2, seed=1)
    assert not np.array_equal(free.state.user_xy[0], free.state.user_xy[1])


def test_non_agents_fail_at_the_configured_rate():
    env = VectorEnv(num_envs=2000, seed=5, autoreset=False)
    env.reset()
    env.step(np.full((2000, 4), 8))
    rate = 1 - env.state.non_agent_alive.mean()
    assert rate == pytest.approx(0.03, abs=0.01)


def test_pettingzoo_parallel_api():
    parallel_api_test(parallel_env(), num_cycles=60)


def test_pettingzoo_infos_and_episode_end():
    env = parallel_env(users__num_users=10)
    obs, infos = env.reset(seed=0)
    assert set(infos["uav_0"]) >= {"position_m", "resolution_p", "battery_wh", "support_rate"}
    assert infos["uav_0"]["resolution_p"] == 720 and tuple(infos["uav_0"]["position_m"]) == (1200, 1200)
    steps = 0
    while env.agents:
        obs, rew, term, trunc, infos = env.step({a: 2 for a in env.agents})
        steps += 1
    assert steps <= 40
    assert all(trunc.values()) or any(term.values())
