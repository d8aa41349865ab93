"""The planner is the upper reference: it out-supports every controller, never empties a battery, re-plans;
run on each agent's own view it acts on s_m alone and supports as much."""

import numpy as np
import pytest

from acr_flight import model, resources
from acr_flight.config import load_config
from acr_flight.evaluation import baselines as bl
from acr_flight.evaluation.evaluate import scheme_controllers
from acr_flight.evaluation.planner import OwnViewPlannerController, PlannerController, lattice
from acr_flight.model.env import VectorEnv
from acr_flight.model.protocol import late_mean, rollout
from helpers import ROOT

WORLDS, SEED = 6, 31


def late_support(result) -> float:
    """Mean support over t = 20..T, the figure issue 14 states its targets in."""
    return late_mean(result["support_rate"])


def test_planner_out_supports_every_other_controller():
    cfg = load_config(None)
    schemes, _ = scheme_controllers(resources.shipped_policies(), cfg)
    others = schemes + [c for c in bl.baseline_controllers() if c.name != "planner"]
    planner = late_support(rollout(PlannerController(), cfg, WORLDS, SEED, fixed_layout=False))
    for c in others:
        theirs = late_support(rollout(c, cfg, WORLDS, SEED, fixed_layout=False))
        assert planner >= theirs, f"{c.name}: {theirs:.3f} > planner {planner:.3f}"
    assert planner > 0.75


def test_planner_never_empties_a_battery_and_replans_when_a_uav_fails():
    env = VectorEnv(num_envs=8, seed=5, autoreset=False, fleet__non_agent_failure_prob=0.2)
    planner = PlannerController()
    obs = env.reset()
    planner.reset(env)
    failed_before = 0
    for _ in range(env.params.num_steps):
        replans = planner.replans
        failed_now = int((~env.state.non_agent_alive).sum())
        obs, _, _, info = env.step(planner.act(obs, env))
        if failed_now > failed_before:  # a failure seen at this decision: that world was planned again
            assert planner.replans > replans
        failed_before = failed_now
        assert info["alive"].all(), "an agent emptied its battery"
    assert planner.replans >= 8 + 1  # one plan per world at t = 0, then at least one re-plan


def test_agents_reach_their_stations_on_the_map():
    env = VectorEnv(num_envs=4, seed=2, autoreset=False, fleet__non_agent_failure_prob=0.0)
    planner = PlannerController()
    obs = env.reset()
    planner.reset(env)
    p = env.params
    for _ in range(p.num_steps):
        obs, _, _, info = env.step(planner.act(obs, env))
        xy = info["position_m"]
        assert (xy >= 0).all() and (xy[..., 0] <= p.width_m).all() and (xy[..., 1] <= p.height_m).all()
    assert planner.replans == 4  # no failures: one plan per world
    np.testing.assert_allclose(env.state.agent_xy, planner.station_xy, atol=1e-6)


def test_lattice_gives_the_fewest_moves():
    p = model.MdpParams.from_config(load_config(None))
    lat = lattice(p, 4)
    a, b = p.move_m[0, 0], p.move_m[4, 0]
    assert lat.moves_to(np.array([0.0, 0.0])) == 0
    assert lat.moves_to(np.array([a, 0.0])) == 1
    assert lat.moves_to(np.array([2 * b, 0.0])) == 2  # (+b,+b) then (+b,-b)
    assert lat.moves_to(np.array([a + b, b])) == 2
    assert lat.moves_to(np.array([5 * a, 0.0])) > 4  # beyond the depth


def test_planner_holds_every_group_of_the_clustered_config():
    cfg = load_config(ROOT / "mission_configs" / "clustered.yaml")
    r = rollout(PlannerController(), cfg, 4, SEED, fixed_layout=False)
    assert late_support(r) > 0.95
    assert max(r["agents_empty"]) == 0.0


def _into_mission(steps: int) -> VectorEnv:
    """Worlds ``steps`` steps into a planner's mission, with non-agent failures on the way."""
    env = VectorEnv(num_envs=3, seed=4, autoreset=False, fleet__non_agent_failure_prob=0.1)
    obs = env.reset()
    planner = PlannerController()
    planner.reset(env)
    for _ in range(steps):
        obs, *_ = env.step(planner.act(obs, env))
    return env


def _hide_what_s_m_lacks(env: VectorEnv, agent: int) -> None:
    """Change what agent ``agent``'s observation does not hold: the others' batteries, resolutions,
    holdings and last-step energies."""
    s, others = env.state, np.arange(env.num_agents) != agent
    s.battery_wh[:, others] = 3.0
    s.res_idx[:, others] = env.params.num_resolutions - 1
    s.energy.flight_wh[:, others] = s.energy.camera_wh[:, others] = 1.0
    s.holder[s.holder != agent] = -1


def _stations(controller: PlannerController, env: VectorEnv, agent: int) -> np.ndarray:
    controller.reset(env)
    controller.act(env.observe(), env)
    return controller.station_xy[:, agent].copy()


def test_the_own_view_planner_acts_on_s_m_alone():
    agent = 1
    for steps in (0, 12):
        env = _into_mission(steps)
        seen = env.observe()[:, agent]
        own_view, full = _stations(OwnViewPlannerController(), env, agent), _stations(PlannerController(), env, agent)
        _hide_what_s_m_lacks(env, agent)
        np.testing.assert_array_equal(env.observe()[:, agent], seen)  # the change is invisible to s_m
        np.testing.assert_array_equal(_stations(OwnViewPlannerController(), env, agent), own_view)
        if steps == 0:  # while the others could still fly, the full-knowledge planner sees they cannot
            assert not np.allclose(_stations(PlannerController(), env, agent), full)


@pytest.mark.slow  # 3 worlds x 40 steps x 4 agents: 480 integer programs, ~18 s
def test_the_own_view_planner_supports_as_the_planner_does():
    """Issue 14: a memoryless policy of s_m alone, with no message, reaches the planner's support."""
    cfg = load_config(None)
    planner = rollout(PlannerController(), cfg, 3, SEED, fixed_layout=False)
    own_view = OwnViewPlannerController()
    theirs = rollout(own_view, cfg, 3, SEED, fixed_layout=False)
    assert late_support(theirs) >= late_support(planner) - 0.02
    assert max(theirs["agents_empty"]) == 0.0
    assert own_view.replans >= 3 * 4 * cfg.episode.num_steps - 4 * 3  # every live agent, every step
