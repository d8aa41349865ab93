"""The planner is the upper reference: it out-supports every controller, never empties a battery, re-plans."""

import numpy as np

from acr_flight import model, resources
from acr_flight.config import load_config
from acr_flight.evaluation import baselines as bl
from acr_flight.evaluation.evaluate import scheme_controllers
from acr_flight.evaluation.planner import PlannerController, lattice
from acr_flight.evaluation.protocol import rollout
from acr_flight.model.env import VectorEnv
from helpers import ROOT

WORLDS, SEED = 6, 31


def late_support(result) -> float:
    """Mean support over t = 20..T, the figure issue 14 states its targets in."""
    return float(np.mean(result["support_rate"][19:]))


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
