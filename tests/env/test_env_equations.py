"""Each equation of section III-B against a case worked by hand."""

import math

import numpy as np
import pytest

from acr_flight import model
from acr_flight.config import load_config
from acr_flight.model.env import VectorEnv

P = model.MdpParams.from_config(load_config())


def test_action_table_and_clipping():
    xy = np.array([[[1200.0, 1200.0], [10.0, 2390.0]]])
    res = np.array([[0, 2]])
    alive = np.array([[True, True]])
    for a, (dx, dy) in enumerate(
        [(333, 0), (-333, 0), (0, 333), (0, -333), (236, 236), (236, -236), (-236, 236), (-236, -236)]
    ):
        new, new_res, flown = model.apply_actions(P, xy, res, alive, np.array([[a, a]]))
        assert new[0, 0] == pytest.approx([1200 + dx, 1200 + dy])
        assert flown[0, 0] == pytest.approx(math.hypot(dx, dy))
        assert 0 <= new[0, 1, 0] <= 2400 and 0 <= new[0, 1, 1] <= 2400
    _, new_res, flown = model.apply_actions(P, xy, res, alive, np.array([[9, 9]]))
    assert new_res.tolist() == [[1, 2]] and flown.tolist() == [[0, 0]]  # clipped at 2160p
    _, new_res, _ = model.apply_actions(P, xy, res, alive, np.array([[8, 8]]))
    assert new_res.tolist() == [[0, 1]]  # clipped at 720p
    new, _, flown = model.apply_actions(P, xy, res, alive, np.array([[0, 2]]))
    assert new[0, 1].tolist() == [10.0, 2400.0] and flown[0, 1] == pytest.approx(10.0)
    dead = np.array([[False, True]])
    new, _, _ = model.apply_actions(P, xy, res, dead, np.array([[0, 0]]))
    assert new[0, 0].tolist() == [1200.0, 1200.0]


def test_energy_eqs_4_5():
    # Hover one minute: 128.89 W * 60 s = 2.14817 Wh; full-speed minute: 170.32 / 60 Wh.
    dist = np.array([[0.0, P.cruise_speed_mps * 60, P.cruise_speed_mps * 30]])
    e_b, e_c = model.step_energy_wh(P, dist, np.array([[0, 2, 1]]), np.array([[True, True, True]]))
    assert e_b[0] == pytest.approx([128.89 / 60, 170.32 / 60, (128.89 + 170.32) / 2 / 60])
    # Camera: 5 W * R(q)/R(720): 5/60 Wh at 720p, 5*sqrt(720/2160)/60 at 2160p.
    assert e_c[0] == pytest.approx([5 / 60, 5 * math.sqrt(1 / 3) / 60, 5 * math.sqrt(720 / 1080) / 60])
    e_b, e_c = model.step_energy_wh(P, dist, np.array([[0, 0, 0]]), np.array([[False, True, False]]))
    assert e_b[0, 0] == 0 and e_c[0, 2] == 0


def test_allocation_c1_c3():
    # UAV 0: 720p (r=500) at origin-ish; UAV 1: 2160p (r=289) nearby; UAV 2 dead, on top of user 0.
    uav_xy = np.array([[[1000.0, 1000.0], [1200.0, 1000.0], [1100.0, 1000.0], [1900.0, 1000.0]]])
    radius = np.array([[500.0, 288.7, 500.0, 500.0]])
    q = np.array([[720.0, 2160.0, 2160.0, 720.0]])
    alive = np.array([[True, True, False, True]])
    users = np.array(
        [
            [
                [1100.0, 1000.0],  # covered by 0 and 1 -> 1 (higher resolution)
                [700.0, 1000.0],  # only by 0
                [1450.0, 1200.0],  # 0 and 3 both at d=492, same q: tie -> lower index 0
                [1500.0, 1000.0],  # 0 (d=500) and 3 (d=400): same q -> nearest, 3
                [100.0, 100.0],
            ]
        ]
    )  # nobody
    holder = model.allocate(uav_xy, radius, q, alive, users)
    assert holder.tolist() == [[1, 0, 0, 3, -1]]
    assert model.held_counts(holder, 4).tolist() == [[2, 1, 0, 1]]


def test_allocation_nearest_to_the_key_resolution():
    """In a fleet of the paper's size (7 UAVs, 3 resolutions: the key drops 5 bits of d^2),
    UAV 1 is 400 m from the user, UAV 0 (same resolution) 400 m + gap: 1 cm farther or nearer
    decides; 0.3 mm farther lies within the key's quantum (d^2 in one bucket of 0.5 m^2 at
    160,000 m^2), a tie, which goes to the lower index."""
    radius = np.array([[500.0, 500.0, 408.0, 289.0, 500.0, 500.0, 500.0]])
    q = np.array([[720.0, 720.0, 1080.0, 2160.0, 720.0, 720.0, 720.0]])
    alive = np.array([[True, True, False, False, False, False, False]])
    users = np.array([[[1200.0, 1200.0]]])
    for gap_m, holder in ((0.01, 1), (-0.01, 0), (0.0003, 0)):
        uav_xy = np.zeros((1, 7, 2))
        uav_xy[0, :2] = [[1200.0 - 400.0 - gap_m, 1200.0], [1200.0, 1600.0]]
        assert model.allocate(uav_xy, radius, q, alive, users).tolist() == [[holder]], gap_m


def _lens(r, d):
    return 2 * r * r * math.acos(d / (2 * r)) - d / 2 * math.sqrt(4 * r * r - d * d)


def test_overlap_eq_11_hand_cases():
    r = np.array([[500.0, 500.0]])
    alive = np.array([[True, True]])
    same = model.overlap_fraction(P, np.array([[[1200.0, 1200.0], [1200.0, 1200.0]]]), r, alive)
    apart = model.overlap_fraction(P, np.array([[[600.0, 1200.0], [1700.0, 1200.0]]]), r, alive)
    lens = model.overlap_fraction(P, np.array([[[900.0, 1200.0], [1400.0, 1200.0]]]), r, alive)
    L = _lens(500.0, 500.0)
    union = 2 * math.pi * 500**2 - L
    assert same[0] == pytest.approx(1.0)
    assert apart[0] == pytest.approx(0.0, abs=1e-6)
    assert lens[0] == pytest.approx(L / union, abs=1e-4)  # 1 - (union - L) / union
    # A lone circle in a corner: clipped to a quarter, still no overlap; none alive: 0.
    one = model.overlap_fraction(P, np.array([[[0.0, 0.0], [0.0, 0.0]]]), r, np.array([[True, False]]))
    none = model.overlap_fraction(P, np.array([[[0.0, 0.0], [0.0, 0.0]]]), r, np.array([[False, False]]))
    assert one[0] == pytest.approx(0.0, abs=1e-6) and none[0] == 0.0


def test_rewards_eqs_9_10_12_13():
    e_b = np.array([[2.0, 2.5]])
    e_c = np.array([[0.1, 0.05]])
    operating = np.array([[True, True]])
    q = np.array([[720.0, 2160.0]])
    held = np.array([[3, 2]])
    p2 = model.MdpParams.from_config(load_config(fleet__num_agents=2))
    low = model.rewards(p2, e_b, e_c, operating, q, held, np.array([0.2]))
    r_u = 3.0 * 5 / 25
    assert low.energy[0] == pytest.approx([-(2.1) - 1, -(2.55) - 1])
    assert low.surveillance[0] == pytest.approx([math.log(720) * 3, math.log(2160) * 2])
    assert low.utilization[0] == pytest.approx(r_u)
    assert low.total[0] == pytest.approx(low.energy[0] + low.surveillance[0] + r_u)
    high = model.rewards(p2, e_b, e_c, operating, q, held, np.array([0.5]))  # omega >= threshold
    assert high.utilization[0] == 0.0
    dead = model.rewards(p2, e_b * 0, e_c * 0, np.array([[True, False]]), q, np.array([[3, 0]]), np.array([0.2]))
    assert dead.total[0, 1] == 0.0


def test_observation_layout_and_masking():
    m, k, n = P.num_agents, P.num_non_agents, P.num_users
    assert model.obs_dim(P) == 2 + 3 + 1 + 3 + 1 + m + 4 * (m - 1) + 4 * n + 4 * k
    rng = np.random.default_rng(0)
    agent_xy = rng.random((1, m, 2)) * 2400
    users, na = model.sample_layout(P, rng, 1)
    alive = np.array([[True, False, True, True]])
    na_alive = np.array([[True, False, True]])
    holder = np.full((1, n), -1)
    holder[0, :3] = [0, 2, 5]
    world = model.World(
        t=np.array([10]),
        agent_xy=agent_xy,
        res_idx=np.array([[0, 1, 2, 0]]),
        agent_alive=alive,
        battery_wh=np.full((1, m), 50.0),
        energy=model.Energy(np.full((1, m), 1.0), np.full((1, m), 0.05)),
        non_agent_xy=na,
        non_agent_alive=na_alive,
        user_xy=users,
        holder=holder,
    )
    obs = model.observe(P, world)
    assert obs.shape == (1, m, model.obs_dim(P)) and obs.dtype == np.float32
    assert np.all(np.abs(obs) <= 1.0)
    assert not obs[0, 1].any()  # a dead agent observes nothing
    at = model.obs_slices(P)
    a0, a3 = obs[0, 0], obs[0, 3]
    assert a0[:2] == pytest.approx(agent_xy[0, 0] / 2400)
    assert a0[at["own_energy"]][2] == pytest.approx(0.5)
    assert a0[at["elapsed"]] == pytest.approx(10 / 40)
    assert a0[at["own_index_onehot"]].tolist() == [1, 0, 0, 0] and a3[at["own_index_onehot"]].tolist() == [0, 0, 0, 1]
    assert a3[at["own_resolution_onehot"]].tolist() == [1, 0, 0]
    # others of agent 0 are agents 1, 2, 3; agent 1 is dead: masked
    assert a0[at["agents_alive"]].tolist() == [0, 1, 1]
    assert a0[at["agents_dx"]][0] == 0 and a0[at["agents_distance"]][0] == 0
    assert a0[at["agents_dx"]][1] == pytest.approx((agent_xy[0, 2, 0] - agent_xy[0, 0, 0]) / 2400, abs=1e-6)
    assert a0[at["agents_dy"]][1] == pytest.approx((agent_xy[0, 2, 1] - agent_xy[0, 0, 1]) / 2400, abs=1e-6)

    # every agent sees the users nearest first (layout 4), each with its own c_mn
    def nearest_first(agent):
        return np.argsort(np.hypot(*(users[0] - agent_xy[0, agent]).T), kind="stable")

    seen = nearest_first(0)
    assert not np.array_equal(seen, np.arange(n))  # so the index order would fail what follows
    d = np.hypot(*(users[0, seen] - agent_xy[0, 0]).T)
    assert a0[at["users_distance"]] == pytest.approx(d / np.hypot(2400, 2400), abs=1e-6)
    assert a0[at["users_dx"]] == pytest.approx((users[0, seen, 0] - agent_xy[0, 0, 0]) / 2400, abs=1e-6)
    assert a0[at["users_dy"]] == pytest.approx((users[0, seen, 1] - agent_xy[0, 0, 1]) / 2400, abs=1e-6)
    assert a0[at["users_held_by_me"]].tolist() == (seen == 0).tolist()  # agent 0 holds user 0
    assert "users_held_by_other" not in at  # s_m carries no other UAV's holdings (layout 3)
    assert obs[0, 2][at["users_held_by_me"]].tolist() == (nearest_first(2) == 1).tolist()
    assert a0[at["non_agents_alive"]].tolist() == [1, 0, 1]
    assert a0[at["non_agents_dx"]][1] == 0 and a0[at["non_agents_distance"]][1] == 0
    assert a0[at["non_agents_dx"]][0] == pytest.approx((na[0, 0, 0] - agent_xy[0, 0, 0]) / 2400, abs=1e-6)


def test_nearest_first_is_a_stable_argsort_ties_included():
    rng = np.random.default_rng(3)
    d2 = (rng.integers(0, 6, (4, 7, 25)) * 1.5).astype(np.float32)  # many exact ties, and zeros
    flat = model.observation.nearest_first(d2)
    rows = np.arange(4 * 7).reshape(4, 7, 1) * 25
    assert np.array_equal(flat.reshape(d2.shape) - rows, np.argsort(d2, axis=-1, kind="stable"))
    # a key holds 31 bits of distance and the flat index below them: past 2**33 entries they would not fit
    too_many = np.broadcast_to(np.float32(0.0), (2, 2**32 + 1))  # a view: nothing of that size is allocated
    with pytest.raises(ValueError, match=r"at most 2\*\*33 entries"):
        model.observation.nearest_first(too_many)


def test_coverage_grid_marks_the_cells_inside_lambda_m():
    """observation.coverage_grid_cells = G adds Lambda_m on a G x G grid of cell centres (section III-B)."""
    cfg = load_config(None, observation__coverage_grid_cells=4)
    p = model.MdpParams.from_config(cfg)
    assert model.obs_dim(p) == model.obs_dim(P) + 16
    env = VectorEnv(cfg, num_envs=2, seed=0)
    obs = env.reset()
    grid = obs[..., model.obs_slices(p)["own_coverage_grid"]]
    # every agent starts at the centre (1200, 1200) at 720p, R = 500 m; the cells are 600 m wide,
    # so the four centres at (900 | 1500, 900 | 1500) lie 424 m away, every other one farther than 670 m
    inner = np.zeros((4, 4))
    inner[1:3, 1:3] = 1
    assert np.array_equal(grid[0, 0].reshape(4, 4), inner) and np.array_equal(grid[1, 3].reshape(4, 4), inner)
    agent_xy = np.array([[[300.0, 300.0], [2100.0, 2100.0], [0.0, 0.0], [1200.0, 1200.0]]])
    got = model.coverage_grid(p, agent_xy, np.array([[500.0, 500.0, 100.0, 289.0]]))
    assert got[0, 0].reshape(4, 4)[0, 0] and got[0, 0].sum() == 1  # the SW cell's centre is (300, 300)
    assert got[0, 1].reshape(4, 4)[3, 3] and got[0, 1].sum() == 1  # row-major from the south-west
    assert got[0, 2].sum() == 0 and got[0, 3].sum() == 0
