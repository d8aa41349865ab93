"""Kinematic multirotors: the fleet's physics in numpy, each vehicle's autopilot logic in Python.

Physics (``Fleet``) integrates every vehicle at once at a fixed dt: a horizontal position
controller with speed, acceleration and braking limits, a vertical one with climb and
descent limits, yaw towards the direction of travel, and the battery drained by the paper's
power model. ``Vehicle`` is one autopilot: modes, arming, takeoff, land, RTL, setpoints.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from acr_flight.geo import map_to_geodetic
from acr_flight.model import MdpParams, flight_power_w
from acr_sim.flavour import Flavour, Mode, Nav, mav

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
        vz_des = np.clip(vz_des, -self.descent_max, self.climb_max)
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


@dataclass
class Setpoint:
    """The last SET_POSITION_TARGET_* (map frame), and when it came (sim seconds)."""

    pos: tuple[float, float, float] | None
    vel: tuple[float, float, float] | None
    t_s: float


class Vehicle:
    """One simulated autopilot. The world calls ``update`` every physics tick while it has work."""

    def __init__(self, index: int, sysid: int, flavour: Flavour, fleet: Fleet, home_xy, home_amsl_m: float, params):
        self.index = index
        self.sysid = sysid
        self.flavour = flavour
        self.fleet = fleet
        self.home = (float(home_xy[0]), float(home_xy[1]))
        self.home_amsl_m = home_amsl_m
        self.params = params
        self.mode: Mode = flavour.by_name(flavour.boot_mode)
        self.phase = ""  # sub-state of TAKEOFF / RTL / LAND / MISSION behaviours
        self.takeoff_alt_m = 0.0
        self.setpoint: Setpoint | None = None
        self.failed = ""  # why it failed: "" = healthy, "battery", "malfunction"
        self.silent = False  # a malfunctioning non-agent says nothing at all
        self.gps_fix = True  # False after a GPS fix-loss fault: GPS_RAW_INT reports no fix, arming refused
        self.commanded_speed_mps: float | None = None  # DO_CHANGE_SPEED's, kept until changed
        self.now_s = 0.0
        self.events: deque[str] = deque(maxlen=500)
        self.mission = None  # set by the world: sim.mission.Mission
        self.world = None  # set by the world: users, origin, noise
        self.link = None  # set by the world: sim.mavlink_link.Link
        self.streams = None  # set by the world: sim.telemetry.Streams

    def boot_ms(self) -> int:
        return int(self.now_s * 1000) & 0xFFFFFFFF

    def lat_lon_e7(self, x: float, y: float) -> tuple[int, int]:
        lat, lon = map_to_geodetic(self.world.origin, x, y)
        return int(round(lat * 1e7)), int(round(lon * 1e7))

    # ------------------------------------------------------------ state

    @property
    def pos(self) -> np.ndarray:
        return self.fleet.pos[self.index]

    @property
    def armed(self) -> bool:
        return bool(self.fleet.armed[self.index])

    @property
    def airborne(self) -> bool:
        return self.pos[2] > GROUND_M

    def param_si(self, key: str) -> float:
        name, scale = self.flavour.param_names[key]
        return self.params[name] * scale

    def landed_state(self) -> int:
        if not self.airborne:
            return mav.MAV_LANDED_STATE_ON_GROUND
        if self.mode.nav is Nav.TAKEOFF or self.phase == "climb_takeoff":
            return mav.MAV_LANDED_STATE_TAKEOFF
        if self.phase == "descend":
            return mav.MAV_LANDED_STATE_LANDING
        return mav.MAV_LANDED_STATE_IN_AIR

    def snapshot(self) -> dict:
        """A plain view of the vehicle's true state for tests and tools."""
        f, i = self.fleet, self.index
        return {
            "sysid": self.sysid,
            "x_m": float(f.pos[i, 0]),
            "y_m": float(f.pos[i, 1]),
            "alt_m": float(f.pos[i, 2]),
            "speed_mps": float(np.hypot(f.vel[i, 0], f.vel[i, 1])),
            "armed": self.armed,
            "mode": self.mode.name,
            "landed_state": self.landed_state(),
            "energy_wh": float(f.energy_wh[i]),
            "resolution_p": int(f.p.resolutions_p[f.res_idx[i]]),
            "failed": self.failed,
        }

    # ------------------------------------------------------------ targets

    def _go(self, x: float, y: float, alt: float, speed_mps: float | None = None) -> None:
        """A new target at ``speed_mps`` (this leg only), else DO_CHANGE_SPEED's speed, else cruise:
        PX4 and ArduPilot keep a commanded speed across later setpoints until it is changed."""
        f, i = self.fleet, self.index
        f.target[i] = (x, y, alt)
        f.vel_mode[i] = False
        if speed_mps and speed_mps > 0:
            f.speed_max[i] = speed_mps
        else:
            f.speed_max[i] = self.commanded_speed_mps or self.param_si("cruise_mps")
        f.climb_max[i] = self.param_si("climb_mps")
        f.descent_max[i] = self.param_si("climb_mps")

    def hold_here(self) -> None:
        x, y, z = self.pos
        self._go(x, y, z)

    def _enter(self, name: str) -> None:
        new = self.flavour.by_name(name)
        if new is not self.mode:
            self.events.append(f"mode {self.mode.name} -> {new.name}")
        self.mode = new
        self.phase = ""

    # ------------------------------------------------------------ actions (return MAV_RESULT)

    def set_mode(self, name: str) -> int:
        mode = self.flavour.by_name(name)
        if mode is None or self.failed:
            return mav.MAV_RESULT_DENIED if self.failed else mav.MAV_RESULT_UNSUPPORTED
        if mode.nav is Nav.OFFBOARD and not self._setpoint_fresh(0.5):
            return mav.MAV_RESULT_DENIED  # PX4 wants a setpoint stream (> 2 Hz) first
        if mode.nav is Nav.MISSION and (self.mission is None or not self.mission.items):
            return mav.MAV_RESULT_DENIED
        if mode.nav in (Nav.RTL, Nav.LAND, Nav.TAKEOFF) and not self.armed:
            return mav.MAV_RESULT_DENIED
        self._enter(mode.name)
        if mode.nav is Nav.HOLD or mode.nav is Nav.GUIDED:
            self.hold_here()
        elif mode.nav is Nav.RTL:
            self.phase = "climb"
        elif mode.nav is Nav.LAND:
            self._start_descent(self.pos[0], self.pos[1])
        elif mode.nav is Nav.TAKEOFF:
            self._start_takeoff(self.param_si("takeoff_alt_m"))
        elif mode.nav is Nav.OFFBOARD:
            self._apply_setpoint()
        elif mode.nav is Nav.MISSION:
            self.mission.start(self)
        return mav.MAV_RESULT_ACCEPTED

    def arm(self, force: bool = False) -> int:
        if self.failed or self.fleet.energy_wh[self.index] <= 0:
            return mav.MAV_RESULT_DENIED
        if not self.gps_fix and not force:
            return mav.MAV_RESULT_DENIED  # both autopilots refuse to arm in a position mode without a fix
        if self.armed:
            return mav.MAV_RESULT_ACCEPTED
        if not force and self.mode.name not in self.flavour.arm_modes:
            return mav.MAV_RESULT_DENIED
        self.fleet.armed[self.index] = True
        self.hold_here()
        self.events.append("armed")
        return mav.MAV_RESULT_ACCEPTED

    def disarm(self, force: bool = False) -> int:
        if not self.armed:
            return mav.MAV_RESULT_ACCEPTED
        if self.airborne and not force:
            return mav.MAV_RESULT_DENIED
        self.fleet.armed[self.index] = False
        self.fleet.falling[self.index] = self.airborne
        if not self.airborne:
            self.fleet.pos[self.index, 2] = 0.0  # touchdown
        self.phase = ""
        self.events.append("disarmed")
        return mav.MAV_RESULT_ACCEPTED

    def takeoff(self, alt_rel_m: float) -> int:
        """NAV_TAKEOFF: climb to alt_rel_m above home (NaN = the takeoff-altitude parameter)."""
        if not self.armed or self.failed:
            return mav.MAV_RESULT_DENIED
        if self.flavour.takeoff_mode is None and self.mode.nav is not Nav.GUIDED:
            return mav.MAV_RESULT_DENIED  # ArduCopter takes off in GUIDED only
        if math.isnan(alt_rel_m):
            alt_rel_m = self.param_si("takeoff_alt_m")
        if alt_rel_m <= 0:
            return mav.MAV_RESULT_DENIED
        if self.flavour.takeoff_mode is not None:
            self._enter(self.flavour.takeoff_mode)
        self._start_takeoff(alt_rel_m)
        return mav.MAV_RESULT_ACCEPTED

    def _start_takeoff(self, alt_rel_m: float) -> None:
        self.takeoff_alt_m = alt_rel_m
        self.phase = "climb_takeoff"
        x, y, _ = self.pos
        self._go(x, y, alt_rel_m)

    def land(self) -> int:
        if not self.armed or self.failed:
            return mav.MAV_RESULT_DENIED
        return self.set_mode("LAND")

    def rtl(self) -> int:
        if not self.armed or self.failed:
            return mav.MAV_RESULT_DENIED
        return self.set_mode("RTL")

    def reposition(self, x: float, y: float, alt: float, speed_mps: float | None, change_mode: bool) -> int:
        """DO_REPOSITION: fly to (x, y, alt) and hold there (PX4 LOITER, ArduPilot GUIDED)."""
        if not self.armed or not self.airborne or self.failed:
            return mav.MAV_RESULT_DENIED
        target_mode = self.flavour.hold_mode
        if self.mode.name != target_mode:
            if self.flavour.takeoff_mode is None and not change_mode:
                return mav.MAV_RESULT_DENIED  # ArduPilot repositions only in GUIDED
            self._enter(target_mode)
        self.phase = ""
        self._go(x, y, alt, speed_mps)
        return mav.MAV_RESULT_ACCEPTED

    def set_speed(self, speed_mps: float) -> int:
        """DO_CHANGE_SPEED's param 2: a speed in m/s, -1 no change, -2 back to the default (cruise)."""
        if speed_mps == -1:
            return mav.MAV_RESULT_ACCEPTED
        if speed_mps == -2:
            self.commanded_speed_mps = None
            self.fleet.speed_max[self.index] = self.param_si("cruise_mps")
            return mav.MAV_RESULT_ACCEPTED
        if speed_mps <= 0:
            return mav.MAV_RESULT_DENIED
        self.commanded_speed_mps = float(speed_mps)
        self.fleet.speed_max[self.index] = speed_mps
        return mav.MAV_RESULT_ACCEPTED

    # ------------------------------------------------------------ setpoints

    def receive_setpoint(self, pos, vel) -> bool:
        """SET_POSITION_TARGET_*: remembered always (PX4 needs the stream before OFFBOARD),
        flown only in the flavour's setpoint mode."""
        if self.failed:
            return False
        self.setpoint = Setpoint(pos, vel, self.now_s)
        if self.mode.name == self.flavour.setpoint_mode and self.armed:
            self._apply_setpoint()
            return True
        return False

    def _setpoint_fresh(self, max_age_s: float) -> bool:
        return self.setpoint is not None and self.now_s - self.setpoint.t_s <= max_age_s

    def _apply_setpoint(self) -> None:
        sp, f, i = self.setpoint, self.fleet, self.index
        if sp is None:
            return
        self.phase = ""
        if sp.pos is not None:
            self._go(*sp.pos)
        if sp.vel is not None and sp.pos is None:
            f.vel_sp[i] = sp.vel
            f.vel_mode[i] = True

    # ------------------------------------------------------------ failures

    def fail(self, why: str) -> None:
        """Battery empty or malfunction: motors stop, the vehicle falls and is out for good."""
        if self.failed:
            return
        self.failed = why
        f, i = self.fleet, self.index
        f.alive[i] = False
        f.falling[i] = self.airborne
        f.armed[i] = False
        f.vel_mode[i] = False
        self.phase = ""
        self.events.append(f"failed: {why}")

    def lose_gps_fix(self) -> None:
        """A GPS fault: no fix from now on (the vehicle keeps flying on its estimate)."""
        if self.gps_fix:
            self.gps_fix = False
            self.events.append("gps fix lost")

    # ------------------------------------------------------------ per-tick logic

    def update(self, now_s: float) -> None:
        self.now_s = now_s
        if self.failed or not self.armed:
            return
        nav, x, y, z = self.mode.nav, *self.pos
        if self.phase == "climb_takeoff" and z >= self.takeoff_alt_m - 0.3:
            self.phase = ""
            if self.flavour.takeoff_mode is not None and nav is Nav.TAKEOFF:
                self._enter(self.flavour.hold_mode)
                self.hold_here()
        elif nav is Nav.OFFBOARD and not self._setpoint_fresh(self.params["COM_OF_LOSS_T"]):
            self._offboard_lost()
        elif nav is Nav.RTL:
            self._rtl_step(x, y, z)
        elif nav is Nav.MISSION and self.mission is not None:
            self.mission.step(self)
        if self.phase == "descend" and not self.airborne:
            self.disarm()
            self.events.append("landed")

    def _rtl_step(self, x: float, y: float, z: float) -> None:
        rtl_alt = max(self.param_si("rtl_alt_m"), 0.0)
        hx, hy = self.home
        if self.phase == "climb":
            self._go(x, y, max(z, rtl_alt))
            if z >= rtl_alt - 0.5 or math.hypot(hx - x, hy - y) < 1.0:
                self.phase = "return"
                self._go(hx, hy, max(z, rtl_alt))
        elif self.phase == "return" and math.hypot(hx - x, hy - y) < 1.0:
            self._start_descent(hx, hy)

    def _start_descent(self, x: float, y: float) -> None:
        self.phase = "descend"
        self._go(x, y, -1.0)  # aim below ground so the touchdown happens at land speed
        self.fleet.descent_max[self.index] = self.param_si("land_mps")

    def _offboard_lost(self) -> None:
        """PX4's offboard-loss failsafe, COM_OBL_RC_ACT: 3 = RTL, 4 = land, else hold (LOITER)."""
        self.events.append("offboard setpoints lost")
        action = int(self.params["COM_OBL_RC_ACT"])
        if action == 3:
            self.set_mode("RTL")
        elif action == 4:
            self.set_mode("LAND")
        else:
            self._enter(self.flavour.hold_mode)
            self.hold_here()

    def busy(self) -> bool:
        """Whether ``update`` has anything to do this tick."""
        return self.armed and (self.phase != "" or self.mode.nav in (Nav.OFFBOARD, Nav.RTL, Nav.MISSION))
