"""The filterpy tracks behind the bridge's positions: exact without noise, smoothing with it."""

import numpy as np

from acr_flight.bridge.estimation import PositionTrack, UserMap


def test_noiseless_track_returns_the_fix_exactly():
    tr = PositionTrack((10.0, 20.0), 0.0, sigma_m=0.0)
    tr.update((13.5, 20.25), 1.0)
    assert tr.position().tolist() == [13.5, 20.25]


def test_noisy_static_user_converges_on_its_position():
    rng = np.random.default_rng(0)
    users = UserMap(sigma_m=5.0)
    truth = np.array([800.0, 1300.0])
    for k in range(200):
        users.observe(3, truth + rng.normal(0, 5.0, 2), float(k))
    # One fix is off by ~6 m on average; 200 of them, filtered, by well under 1.5 m.
    assert np.linalg.norm(users.tracks[3].position() - truth) < 1.5


def test_moving_vehicle_is_tracked_with_its_velocity():
    rng = np.random.default_rng(1)
    tr = PositionTrack((0.0, 0.0), 0.0, sigma_m=2.0)
    for k in range(1, 120):
        t = k * 0.1
        tr.update(np.array([5.5 * t, 0.0]) + rng.normal(0, 2.0, 2), t)
    assert abs(tr.kf.x[1] - 5.5) < 1.0  # vx estimated from fixes alone
    assert np.linalg.norm(tr.position() - [5.5 * 11.9, 0.0]) < 2.0


def test_positions_refuse_unknown_users():
    users = UserMap(0.0)
    users.observe(0, (1.0, 2.0), 0.0)
    try:
        users.positions(2)
    except RuntimeError as e:
        assert "[1]" in str(e)
    else:
        raise AssertionError("a user never heard of must not get a made-up position")
