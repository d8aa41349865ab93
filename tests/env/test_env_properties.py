"""Properties of the model that must hold in every world (hypothesis), and omega against shapely."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, box
from shapely.ops import unary_union

from acr_flight import model
from acr_flight.config import load_config
from acr_flight.model.env import VectorEnv

P = model.MdpParams.from_config(load_config())
coord = st.floats(0, 2400, allow_nan=False)
res = st.integers(0, 2)


def _shapely_omega(xy, radius, alive):
    world = box(0, 0, P.width_m, P.height_m)
    discs = [Point(*c).buffer(r, quad_segs=512).intersection(world) for c, r, a in zip(xy, radius, alive) if a]
    if not discs:
        return 0.0
    union = unary_union(discs)
    alone = sum(
        d.difference(unary_union(discs[:i] + discs[i + 1 :])).area if len(discs) > 1 else d.area
        for i, d in enumerate(discs)
    )
    return 1.0 - alone / union.area


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(coord, coord, res, st.booleans()), min_size=1, max_size=6), st.sampled_from([0.0, 333.0, 236.0])
)
def test_omega_matches_exact_polygons(circles, snap):
    xy = np.array([[c[0], c[1]] for c in circles])
    if snap:  # grid-aligned positions, as agents moving from the centre produce: coincidences, tangencies
        xy = np.clip(1200 + np.round((xy - 1200) / snap) * snap, 0, 2400)
    radius = P.coverage_radius_m[[c[2] for c in circles]]
    alive = np.array([c[3] for c in circles])
    omega = model.overlap_fraction(P, xy[None], radius[None], alive[None])[0]
    assert omega == pytest.approx(_shapely_omega(xy, radius, alive), abs=0.01)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_allocation_rules(seed):
    rng = np.random.default_rng(seed)
    b, u, n = 4, 7, 25
    xy = rng.random((b, u, 2)) * 2400
    ridx = rng.integers(0, 3, (b, u))
    radius, q = P.coverage_radius_m[ridx], P.resolutions_p[ridx]
    alive = rng.random((b, u)) > 0.3
    users = rng.random((b, n, 2)) * 2400
    holder = model.allocate(xy, radius, q, alive, users)
    d = np.linalg.norm(xy[:, :, None] - users[:, None], axis=-1)
    covers = (d <= radius[..., None] + 1e-6) & alive[..., None]
    for bi in range(b):
        for ni in range(n):
            h = holder[bi, ni]
            if not covers[bi, :, ni].any():
                assert h == -1
                continue
            assert h >= 0 and alive[bi, h] and covers[bi, h, ni]  # C3: the holder covers the user
            assert q[bi, h] == q[bi][covers[bi, :, ni]].max()  # C2: best resolution among those that do
            same_q = covers[bi, :, ni] & (q[bi] == q[bi, h])
            assert d[bi, h, ni] <= d[bi][same_q, ni].min() + 1e-3  # ties: the nearest


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 8))
def test_trajectory_invariants(seed, num_envs):
    env = VectorEnv(num_envs=num_envs, seed=seed, autoreset=False, fleet__non_agent_failure_prob=0.3)
    env.reset()
    rng = np.random.default_rng(seed)
    battery = env.state.battery_wh.copy()
    failed = ~env.state.non_agent_alive
    for _ in range(env.params.num_steps):
        _, rew, done, info = env.step(rng.integers(0, 10, (num_envs, env.num_agents)))
        s = env.state
        assert np.all((s.agent_xy >= 0) & (s.agent_xy <= [2400, 2400]))  # never leave the map
        assert np.all(s.battery_wh <= battery + 1e-12)  # batteries never rise
        assert np.all(failed <= ~s.non_agent_alive)  # malfunctions are permanent
        failed = ~s.non_agent_alive
        battery = s.battery_wh.copy()
        dead_uavs = np.concatenate([~s.agent_alive, ~s.non_agent_alive], 1)
        held = info["users_per_uav"]
        assert np.all(held[dead_uavs] == 0)  # failed or dead UAVs hold nobody
        assert np.all(held.sum(1) <= env.params.num_users)  # each user held at most once (C1)
        assert np.all(rew[~info["alive"] & (s.battery_wh <= 0)] <= 0)
        if done.all():
            break


def test_same_seed_same_trajectory():
    def run(seed):
        env = VectorEnv(num_envs=5, seed=seed)
        obs = [env.reset()]
        acts = np.random.default_rng(7)
        rews = []
        for _ in range(90):  # crosses two auto-resets
            o, r, _, _ = env.step(acts.integers(0, 10, (5, env.num_agents)))
            obs.append(o)
            rews.append(r)
        return np.array(obs), np.array(rews)

    a, b, c = run(3), run(3), run(4)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])


R720, R1080, R2160 = P.coverage_radius_m
DEGENERATE = {
    "tangent outside": ([(1200, 1200), (1200 + 2 * R720, 1200)], [R720, R720]),
    "just apart": ([(1200, 1200), (1200 + 2 * R720 + 0.005, 1200)], [R720, R720]),
    "just crossing": ([(1200, 1200), (1200 + 2 * R720 - 0.005, 1200)], [R720, R720]),
    "barely crossing": ([(1200, 1200), (1200 + 2 * R720 - 0.05, 1200)], [R720, R720]),
    "tangent inside": ([(1200, 1200), (1200 + R720 - R2160, 1200)], [R720, R2160]),
    "just inside": ([(1200, 1200), (1200 + R720 - R2160 - 0.005, 1200)], [R720, R2160]),
    "just poking out": ([(1200, 1200), (1200 + R720 - R2160 + 0.005, 1200)], [R720, R2160]),
    "coincident three": ([(900, 900)] * 3 + [(1300, 1100)], [R1080, R1080, R1080, R720]),
    "nearly coincident": ([(900, 900), (900.004, 900)], [R1080, R1080]),
    "on the west and south edges": ([(0, 1200), (1200, 0), (300, 300)], [R720, R1080, R720]),
    "on the east and north edges": ([(2400, 1200), (1200, 2400), (2100, 2100)], [R720, R2160, R720]),
    "in the corners": ([(0, 0), (2400, 2400), (0, 2400), (2400, 0), (200, 2300)], [R720, R720, R1080, R2160, R720]),
    "grazing a map line": ([(R720, 1200), (2400 - R1080 - 1e-6, 1500), (900, 1300)], [R720, R1080, R720]),
}


@pytest.mark.parametrize("case", DEGENERATE)
def test_omega_degenerate_geometry(case):
    """Tangencies, coincidences and circles on the map's edges and corners, where arcs shrink to
    points or cover whole circles: the exact computation must agree with polygons there too."""
    xy, radius = (np.array(v, dtype=float) for v in DEGENERATE[case])
    alive = np.ones(len(xy), bool)
    omega = model.overlap_fraction(P, xy[None], radius[None], alive[None])[0]
    assert omega == pytest.approx(_shapely_omega(xy, radius, alive), abs=2e-3)


def test_omega_of_a_large_batch_equals_omega_world_by_world():
    """A world's omega must not depend on the other worlds in its batch (which of them take
    the exact path, how many reach the east edge together)."""
    rng = np.random.default_rng(7)
    b = 1024
    xy = np.clip(1200 + np.round(rng.normal(0, 500, (b, 4, 2)) / 236) * 236, 0, 2400)
    radius = P.coverage_radius_m[rng.integers(0, 3, (b, 4))]
    alive = rng.random((b, 4)) > 0.1
    whole = model.overlap_fraction(P, xy, radius, alive)
    parts = np.concatenate(
        [model.overlap_fraction(P, xy[i : i + 16], radius[i : i + 16], alive[i : i + 16]) for i in range(0, b, 16)]
    )
    assert (whole > 0).mean() > 0.5
    np.testing.assert_array_equal(whole, parts)


@pytest.mark.parametrize("n", [2, 248, 257])
@pytest.mark.parametrize("spot", [(1200.0, 1200.0), (2400.0, 1200.0)], ids=["centre", "east edge"])
def test_omega_of_coincident_circles_is_one_at_any_fleet_size(n, spot):
    """n circles on one spot cover every point of their union at least twice: omega = 1. Past 248
    circles a piece's count of the others can reach 256, where an 8-bit count would wrap onto 0
    (on the east edge, the count of chords too)."""
    xy = np.broadcast_to(np.array(spot), (1, n, 2))
    omega = model.overlap_fraction(P, xy, np.full((1, n), R720), np.ones((1, n), bool))[0]
    assert omega == pytest.approx(1.0, abs=1e-5)


def test_cached_geometry_and_keys_agree_with_from_scratch_across_failures_and_resets():
    """The env keeps the fixed geometry (users' coordinates, non-agents' allocation keys) between
    steps and patches the worlds that auto-reset, and allocation masks the keys of failed
    non-agents; every step's holders must equal allocate() run from scratch on the state, and
    its observations observe() from scratch."""
    env = VectorEnv(num_envs=32, seed=4, fleet__non_agent_failure_prob=0.2, episode__num_steps=6)
    env.reset()
    rng = np.random.default_rng(4)
    resets = 0
    for _ in range(20):
        obs, _, done, _ = env.step(rng.integers(0, 10, (32, env.num_agents)))
        resets += int(done.sum())
        np.testing.assert_array_equal(env.state.holder, model.allocate_world(env.params, env.state))
        np.testing.assert_array_equal(obs, env.observe())
    assert resets > 0 and (~env.state.non_agent_alive).any()
