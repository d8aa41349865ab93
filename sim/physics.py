"""The vehicles' physics, apart from their autopilots (as ArduPilot's SITL keeps its flight model
apart from the flight code): kinematic multirotors integrated all at once in numpy at a fixed dt.

A horizontal position controller with speed, acceleration and braking limits, or a velocity
setpoint; a vertical one with climb and descent limits; yaw towards the direction of travel; a
fall when the motors stop in the air; and the pack drained by the paper's power model (eqs. 4-5)
plus the camera's power at its resolution. The autopilots (``autopilot.Autopilot``) set targets
and limits; nothing here knows about modes or MAVLink.
"""

from __future__ import annotations

import math

import numpy as np

from acr_flight.model import MdpParams, flight_power_w

FALL_SPEED_MPS = 10.0
#: A vehicle within this height of the ground counts as landed.
GROUND_M = 0.05


class Fleet:
    """State of every vehicle as arrays, map frame: x east, y north, z up from home (m)."""

    def __init__(
        self,
        n: int,
        p: MdpParams,
        accel_mps2: float,
        climb_mps: float,
        yaw_rate_dps: float,
        capacity_wh: float | None = None,
    ):
        self.p = p
        self.accel = accel_mps2
        self.yaw_rate = math.radians(yaw_rate_dps)
        self.pos = np.zeros((n, 3))
        self.vel = np.zeros((n, 3))
        self.yaw = np.zeros(n)  # rad, 0 = north, clockwise (MAVLink)
        self.target = np.zeros((n, 3))
        self.vel_sp = np.zeros((n, 3))
        self.vel_mode = np.zeros(n, bool)
        self.speed_max = np.full(n, p.cruise_speed_mps)
        #: the airframe's own vertical speed limit; the autopilots' climb and descent limits below it
        self.vertical_limit = climb_mps
        self.climb_max = np.full(n, climb_mps)
        self.descent_max = np.full(n, climb_mps)
        self.armed = np.zeros(n, bool)
        self.alive = np.ones(n, bool)
        self.falling = np.zeros(n, bool)
        #: The pack holds the MDP's usable energy plus the reserve kept for the way home.
        self.capacity_wh = p.battery_wh if capacity_wh is None else capacity_wh
        self.energy_wh = np.full(n, self.capacity_wh)
        self.res_idx = np.zeros(n, np.int64)
        self.power_w = np.zeros(n)

    def integrate(self, dt: float) -> np.ndarray:
        """Advance dt seconds; returns the indices of vehicles whose battery just ran out."""
        fly = self.armed & self.alive
        d = self.target[:, :2] - self.pos[:, :2]
        dist = np.hypot(d[:, 0], d[:, 1])
        speed = np.minimum(np.minimum(self.speed_max, np.sqrt(2 * self.accel * dist)), dist / dt)
        v_des = d * (speed / np.maximum(dist, 1e-9))[:, None]
        v_des = np.where(self.vel_mode[:, None], self.vel_sp[:, :2], v_des)
        dv = v_des - self.vel[:, :2]
        dv_mag = np.hypot(dv[:, 0], dv[:, 1])
        self.vel[:, :2] += dv * np.minimum(1.0, self.accel * dt / np.maximum(dv_mag, 1e-12))[:, None]
        dz = self.target[:, 2] - self.pos[:, 2]
        vz_des = np.where(self.vel_mode, self.vel_sp[:, 2], dz)  # 1/s position gain
        lim = self.vertical_limit
        vz_des = np.clip(vz_des, -np.minimum(self.descent_max, lim), np.minimum(self.climb_max, lim))
        self.vel[:, 2] += np.clip(vz_des - self.vel[:, 2], -self.accel * dt, self.accel * dt)
        idle = ~fly & ~self.falling
        self.vel[idle] = 0.0
        self.vel[self.falling, :2] *= 0.5
        self.vel[self.falling, 2] = -FALL_SPEED_MPS
        self.pos += self.vel * dt
        ground = self.pos[:, 2] <= 0.0
        self.pos[ground, 2] = 0.0
        self.vel[ground, 2] = np.maximum(self.vel[ground, 2], 0.0)
        self.vel[ground & ~fly] = 0.0
        self.falling &= ~ground
        self._turn(dt)
        hspeed = np.hypot(self.vel[:, 0], self.vel[:, 1])
        self.power_w = np.where(fly, flight_power_w(self.p, hspeed) + self.p.camera_power_w[self.res_idx], 0.0)
        self.energy_wh = np.maximum(self.energy_wh - self.power_w * dt / 3600.0, 0.0)
        return np.flatnonzero(self.alive & (self.energy_wh <= 0.0))

    def _turn(self, dt: float) -> None:
        moving = np.hypot(self.vel[:, 0], self.vel[:, 1]) > 0.5
        heading = np.arctan2(self.vel[:, 0], self.vel[:, 1])
        err = (heading - self.yaw + np.pi) % (2 * np.pi) - np.pi
        step = np.clip(err, -self.yaw_rate * dt, self.yaw_rate * dt)
        self.yaw = np.where(moving, (self.yaw + step + np.pi) % (2 * np.pi) - np.pi, self.yaw)
