"""Kalman filters (filterpy) that turn noisy telemetry into the positions the MDP observes."""

from __future__ import annotations

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter


def _constant_velocity_filter(xy: np.ndarray, sigma_m: float, accel_sigma: float) -> KalmanFilter:
    """State (x, vx, y, vy); measurements (x, y) with ``sigma_m`` noise."""
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.x = np.array([xy[0], 0.0, xy[1], 0.0])
    kf.H = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
    kf.P = np.diag([max(sigma_m, 1.0) ** 2, 25.0, max(sigma_m, 1.0) ** 2, 25.0])
    kf.R = np.eye(2) * max(sigma_m, 1e-3) ** 2
    kf._accel_sigma = accel_sigma  # noqa: SLF001 - process noise scale, read in predict_to
    return kf


class PositionTrack:
    """One moving point (a vehicle or a user) tracked through time-stamped fixes.

    With zero measurement noise it returns the last fix exactly, so a noiseless
    mission sees exactly what the simulator reports.
    """

    def __init__(self, xy, t_s: float, sigma_m: float, accel_sigma: float = 1.0):
        self.sigma_m = sigma_m
        self.t_s = t_s
        self.last_fix = np.asarray(xy, dtype=float)
        self.kf = _constant_velocity_filter(self.last_fix, sigma_m, accel_sigma)

    def _predict_to(self, t_s: float) -> None:
        dt = t_s - self.t_s
        if dt <= 0:
            return
        f = np.array([[1.0, dt], [0.0, 1.0]])
        self.kf.F = np.kron(np.eye(2), f)
        q = Q_discrete_white_noise(dim=2, dt=dt, var=self.kf._accel_sigma**2)  # noqa: SLF001
        self.kf.Q = np.kron(np.eye(2), q)
        self.kf.predict()
        self.t_s = t_s

    def update(self, xy, t_s: float) -> None:
        self.last_fix = np.asarray(xy, dtype=float)
        self._predict_to(t_s)
        self.kf.update(self.last_fix)

    def position(self, t_s: float | None = None) -> np.ndarray:
        if self.sigma_m <= 0:
            return self.last_fix.copy()
        x = self.kf.x
        dt = 0.0 if t_s is None else max(0.0, t_s - self.t_s)
        return np.array([x[0] + x[1] * dt, x[2] + x[3] * dt])


class UserMap:
    """The users' last known positions, from the ground station's briefing and camera detections."""

    def __init__(self, sigma_m: float, accel_sigma: float = 0.01):
        """``accel_sigma``: the process noise of a user's motion; users are static by default
        (the paper; docs/model.md), so the tracks lean hard on a still model."""
        self.sigma_m = sigma_m
        self.accel_sigma = accel_sigma
        self.tracks: dict[int, PositionTrack] = {}

    def observe(self, user_id: int, xy, t_s: float) -> None:
        tr = self.tracks.get(user_id)
        if tr is None:
            self.tracks[user_id] = PositionTrack(xy, t_s, self.sigma_m, accel_sigma=self.accel_sigma)
        else:
            tr.update(xy, t_s)

    def positions(self, n: int) -> np.ndarray:
        """(N, 2) positions of users 0..n-1; raises if one was never heard of."""
        missing = [i for i in range(n) if i not in self.tracks]
        if missing:
            raise RuntimeError(
                f"no briefing or detection yet for users {missing[:5]}{'...' if len(missing) > 5 else ''}"
            )
        return np.stack([self.tracks[i].position() for i in range(n)])
