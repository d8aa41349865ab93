"""Greedy stays on the map and heads for uncovered users; hover stays put."""

import numpy as np

from acr_flight.evaluation import baselines as bl
from acr_flight.model.env import VectorEnv


def run(controller, env, steps):
    obs = env.reset()
    controller.reset(env)
    for _ in range(steps):
        yield env.step(controller.act(obs, env))


def test_greedy_never_leaves_the_map_and_spreads():
    env = VectorEnv(num_envs=16, seed=7, autoreset=False)
    support = []
    for _, _, _, info in run(bl.GreedyController(), env, 40):
        xy = info["position_m"]
        assert (
            (xy >= 0).all() and (xy[..., 0] <= env.params.width_m).all() and (xy[..., 1] <= env.params.height_m).all()
        )
        support.append(info["support_rate"].mean())
    assert max(support[:20]) > support[0] + 0.1  # it goes and finds users


def test_greedy_only_moves_agents_that_hold_nobody_towards_uncovered_users():
    env = VectorEnv(num_envs=1, seed=0, autoreset=False)
    env.reset()
    a = bl.GreedyController().act(None, env)[0]
    # All four start stacked at the centre; agent 0 holds the centre's users (C1-C3 tie-break),
    # the other three hold nobody and each heads for its own target.
    assert (a[1:] < bl.MOVE_ACTIONS).all()


def test_hover_stays_put_at_720p():
    env = VectorEnv(num_envs=4, seed=1, autoreset=False)
    centre = np.array([env.params.width_m, env.params.height_m]) / 2
    for _, _, _, info in run(bl.hover_controller(), env, 40):
        assert (info["position_m"] == centre).all()
        assert (info["resolution_p"] == 720).all()
