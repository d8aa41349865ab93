"""One simulated autopilot: modes, pre-arm checks, arming and the auto-disarm, take-off, setpoints,
repositions, speeds, RTL and landing, and its own failsafes (battery, geofence), as PX4 or
ArduCopter do them (``Flavour``). Commands and mode changes from any ground station on its link
are obeyed alike, as the real stacks obey them.

The autopilot flies the vehicle only through the physics' targets and limits (``physics.Fleet``);
its position estimate warms up in vehicle time (``estimator.Estimator``). Every action returns the
MAV_RESULT the real stack gives, and changes the state only where the real stack would.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from acr_flight.geo import map_to_geodetic

from .estimator import Estimator
from .flavour import Flavour, Mode, Nav, mav
from .physics import GROUND_M, Fleet
from .telemetry import emit, statustext

if TYPE_CHECKING:
    from .camera import Camera

log = logging.getLogger(__name__)

#: Below this height a landing slows from the descent speed to the landing speed (ArduPilot's
#: LAND_ALT_LOW and PX4's MPC_LAND_ALT1 both default to 10 m).
SLOW_LANDING_BELOW_M = 10.0
#: ArduPilot repeats its failing pre-arm check this often while disarmed (vehicle s).
PREARM_TEXT_EVERY_S = 30.0
#: In the air the failsafes are looked at this often (vehicle s), hovering or not.
FAILSAFE_CHECK_S = 1.0
#: PX4's OFFBOARD wants a setpoint stream above 2 Hz before it switches.
OFFBOARD_STREAM_S = 0.5
#: COM_OBL_RC_ACT -> the mode PX4 falls back to when the offboard stream is lost.
_OFFBOARD_FALLBACK = {0: "POSCTL", 1: "ALTCTL", 2: "MANUAL", 3: "RTL", 4: "LAND", 5: "LOITER"}


@dataclass
class Setpoint:
    """The last SET_POSITION_TARGET_* (map frame), and when it came (world seconds)."""

    pos: tuple[float, float, float] | None
    vel: tuple[float, float, float] | None
    t_s: float


class Autopilot:
    """The world calls ``update`` every physics tick while ``busy``."""

    def __init__(
        self,
        index: int,
        sysid: int,
        flavour: Flavour,
        fleet: Fleet,
        home_xy,
        home_amsl_m: float,
        params,
        estimator: Estimator,
        boot_offset_s: float,
        world,
        link,
        streams,
        mission,
    ):
        """``world``: the simulator (users, origin, noise); ``link``: the vehicle's
        ``mavlink_link.Link``; ``streams``: its ``telemetry.Streams``; ``mission``: its
        ``mission.Mission``."""
        self.index = index
        self.sysid = sysid
        self.flavour = flavour
        self.fleet = fleet
        self.home = (float(home_xy[0]), float(home_xy[1]))
        self.home_amsl_m = home_amsl_m
        self.params = params
        self.estimator = estimator
        #: its clock (time_boot_ms) reads this at the world's start, as a separately booted autopilot's
        self.boot_offset_s = boot_offset_s
        self.mode: Mode = flavour.mode(flavour.boot_mode)
        self.phase = ""  # sub-state of TAKEOFF / RTL / LAND / MISSION behaviours
        self.phase_until_s = 0.0
        self.takeoff_alt_m = 0.0
        self.rtl_alt_m = 0.0
        self.setpoint: Setpoint | None = None
        self.failed = ""  # why it failed: "" = healthy, "battery", "malfunction"
        self.silent = False  # a malfunctioning non-agent says nothing at all
        self.commanded_speed_mps: float | None = None  # PX4: DO_CHANGE_SPEED's, kept until changed
        self.wp_speed_mps: float | None = None  # ArduPilot: the GUIDED WP sub-mode's speed; None outside it
        self.offboard_failsafe = False  # PX4 left OFFBOARD for a lost stream (and returns when it is back)
        self.armed_on_ground_s: float | None = None  # since when it sits armed on the ground
        self.last_fixed_pos: tuple[float, float, float] | None = None
        self.text_id = 0
        self.now_s = 0.0
        self.events: deque[str] = deque(maxlen=500)
        self._milestones = estimator.milestones()
        self._milestones_done = 0
        self._next_prearm_text_s = PREARM_TEXT_EVERY_S
        self._next_check_s = 0.0
        self._was_airborne = False
        self.failsafes_fired: set[str] = set()  # "battery", "fence": each acts once, as on the real stacks
        self.world, self.link, self.streams, self.mission = world, link, streams, mission
        self.camera: Camera | None = None  # the world adds one (it needs the vehicle), unless it has none

    # ------------------------------------------------------------ clock and frames

    @property
    def clock_s(self) -> float:
        return self.now_s + self.boot_offset_s

    def boot_ms(self) -> int:
        return int(self.clock_s * 1000) & 0xFFFFFFFF

    def lat_lon_e7(self, x: float, y: float) -> tuple[int, int]:
        lat, lon = map_to_geodetic(self.world.origin, x, y)
        return int(round(lat * 1e7)), int(round(lon * 1e7))

    def command_alt_to_rel(self, alt: float, frame_is_amsl: bool) -> float:
        """A command's altitude as height above home: PX4 reads NAV_TAKEOFF's param7 and
        DO_REPOSITION's z as AMSL whatever the frame says (measured); ArduPilot honours the frame."""
        return alt - self.home_amsl_m if frame_is_amsl or self.flavour.amsl_command_altitudes else alt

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

    def param_si(self, key: str, default: float = 0.0) -> float:
        """A behaviour's parameter in SI units; ``default`` where the flavour has no such parameter."""
        entry = self.flavour.param_names.get(key)
        return default if entry is None else self.params[entry[0]] * entry[1]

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
            "position_ok": self.estimator.position_ok(self.now_s),
        }

    def say(self, key: str, severity: int = mav.MAV_SEVERITY_INFO) -> None:
        """The flavour's STATUSTEXT for ``key``, if it has one."""
        text = self.flavour.texts.get(key)
        if text is not None:
            statustext(self, severity, text)

    # ------------------------------------------------------------ targets

    def _go(self, x: float, y: float, alt: float, speed_mps: float) -> None:
        f, i = self.fleet, self.index
        f.target[i] = (x, y, alt)
        f.vel_mode[i] = False
        f.speed_max[i] = speed_mps
        f.climb_max[i] = self.param_si("climb_mps")
        f.descent_max[i] = self.param_si("descent_mps")

    def hold_here(self) -> None:
        x, y, z = self.pos
        self._go(x, y, z, self.param_si("cruise_mps"))

    def leg_speed(self, requested_mps: float | None = None) -> float:
        """The speed of a new leg. ArduPilot: its WP sub-mode's speed, which starts at WPNAV_SPEED
        on the first setpoint after a take-off or mode change and then follows DO_CHANGE_SPEED.
        PX4: the leg's own speed (DO_REPOSITION param1), else DO_CHANGE_SPEED's, else MPC_XY_CRUISE,
        at most MPC_XY_VEL_MAX."""
        if self.flavour.speed_resets_on_first_setpoint:
            if self.wp_speed_mps is None:
                self.wp_speed_mps = self.param_si("cruise_mps")
            return self.wp_speed_mps
        if requested_mps is not None and requested_mps > 0:
            return min(requested_mps, self.param_si("setpoint_mps"))
        return min(self.commanded_speed_mps or self.param_si("cruise_mps"), self.param_si("setpoint_mps"))

    def _enter(self, name: str) -> None:
        new = self.flavour.mode(name)
        if new is not self.mode:
            self.events.append(f"mode {self.mode.name} -> {new.name}")
            log.debug("sysid %d: mode %s -> %s", self.sysid, self.mode.name, new.name)
        self.mode = new
        self.phase = ""
        self.wp_speed_mps = None

    # ------------------------------------------------------------ pre-arm checks

    def arm_check(self) -> str | None:
        """The text key of the first pre-arm check that fails, or None."""
        t = self.now_s
        if self.failed or self.fleet.energy_wh[self.index] <= 0:
            return "battery"
        if not self.estimator.home_set(t):
            return "no_home"
        if not self.estimator.position_ok(t):
            return "not_ready"
        if self.mode.name not in self.flavour.arm_modes:
            return "mode_not_armable"
        if self.mode.nav is Nav.OFFBOARD and not self._setpoint_fresh(OFFBOARD_STREAM_S):
            return "mode_not_armable"
        return None

    # ------------------------------------------------------------ actions (return MAV_RESULT)

    def set_mode(self, name: str) -> int:
        mode = self.flavour.by_name(name)
        if mode is None:
            return mav.MAV_RESULT_UNSUPPORTED
        if self.failed:
            return mav.MAV_RESULT_DENIED
        nav = mode.nav
        if nav is Nav.OFFBOARD and not self._setpoint_fresh(OFFBOARD_STREAM_S):
            if not self.flavour.offboard_without_stream_accepted:
                return mav.MAV_RESULT_DENIED
            if not self.airborne:  # PX4: on the ground it enters OFFBOARD (and then refuses to arm)
                self._enter(mode.name)
            return mav.MAV_RESULT_ACCEPTED  # in the air it ACKs and stays where it is
        if nav is Nav.MISSION and (self.mission is None or not self.mission.items):
            return mav.MAV_RESULT_DENIED
        if nav in (Nav.RTL, Nav.LAND, Nav.TAKEOFF) and not self.armed:
            return mav.MAV_RESULT_DENIED
        self._enter(mode.name)
        self.offboard_failsafe = False
        if nav is Nav.HOLD or nav is Nav.GUIDED:
            self.hold_here()
        elif nav is Nav.RTL:
            self._start_rtl()
        elif nav is Nav.LAND:
            self._start_descent(self.pos[0], self.pos[1])
        elif nav is Nav.TAKEOFF:
            self._start_takeoff(self.param_si("takeoff_alt_m"))
        elif nav is Nav.OFFBOARD:
            self._apply_setpoint()
        elif nav is Nav.MISSION:
            self.mission.start(self)
        return mav.MAV_RESULT_ACCEPTED

    def arm(self, force: bool = False) -> int:
        """Arm if the pre-arm checks pass (``force``: skip them, as both stacks' magic number does)."""
        if self.armed:
            return mav.MAV_RESULT_ACCEPTED
        if self.failed:
            return self.flavour.arm_refusal
        reason = None if force else self.arm_check()
        if reason is not None:
            self.say(reason, mav.MAV_SEVERITY_CRITICAL)
            return self.flavour.arm_refusal
        self.fleet.armed[self.index] = True
        self.hold_here()
        self.armed_on_ground_s = self.now_s
        if self.mode.nav is Nav.TAKEOFF and self.phase != "climb_takeoff":
            self._enter(self.flavour.hold_mode)  # PX4 after a NAV_TAKEOFF while disarmed (measured)
        self.events.append("armed")
        self.say("armed")
        return mav.MAV_RESULT_ACCEPTED

    def disarm(self, force: bool = False, why: str = "disarmed") -> int:
        if not self.armed:
            return mav.MAV_RESULT_ACCEPTED
        if self.airborne and not force:
            return mav.MAV_RESULT_DENIED
        self.fleet.armed[self.index] = False
        self.fleet.falling[self.index] = self.airborne
        if not self.airborne:
            self.fleet.pos[self.index, 2] = 0.0  # touchdown
        self.phase = ""
        self.armed_on_ground_s = None
        self.events.append(why)
        self.say(why)
        return mav.MAV_RESULT_ACCEPTED

    def takeoff(self, alt_rel_m: float) -> int:
        """NAV_TAKEOFF: climb to alt_rel_m above home (NaN: the take-off altitude parameter)."""
        f = self.flavour
        if self.failed:
            return mav.MAV_RESULT_DENIED
        if not self.armed:
            if not f.takeoff_when_disarmed or f.takeoff_mode is None:
                return mav.MAV_RESULT_FAILED
            self._enter(f.takeoff_mode)  # PX4: ACCEPTED and in TAKEOFF, but nothing flies
            return mav.MAV_RESULT_ACCEPTED
        if f.takeoff_mode is None and (self.mode.nav is not Nav.GUIDED or self.airborne):
            return mav.MAV_RESULT_FAILED  # ArduCopter takes off from the ground in GUIDED only
        if math.isnan(alt_rel_m):
            alt_rel_m = self.param_si("takeoff_alt_m")
        if alt_rel_m <= 0:
            return mav.MAV_RESULT_DENIED
        if f.takeoff_mode is not None:
            self._enter(f.takeoff_mode)
        self.wp_speed_mps = None
        self._start_takeoff(alt_rel_m)
        return mav.MAV_RESULT_ACCEPTED

    def _start_takeoff(self, alt_rel_m: float) -> None:
        self.takeoff_alt_m = alt_rel_m
        self.phase = "climb_takeoff"
        x, y, _ = self.pos
        self._go(x, y, alt_rel_m, self.param_si("cruise_mps"))
        self.fleet.climb_max[self.index] = self.param_si("takeoff_climb_mps")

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
        f = self.flavour
        if self.mode.name != f.hold_mode:
            if f.takeoff_mode is None and not change_mode:
                return mav.MAV_RESULT_DENIED  # ArduPilot repositions only in GUIDED
            self._enter(f.hold_mode)
        self.phase = ""
        self._go(x, y, alt, self.leg_speed(speed_mps if f.reposition_speed_honoured else None))
        return mav.MAV_RESULT_ACCEPTED

    def set_speed(self, speed_mps: float) -> int:
        """DO_CHANGE_SPEED's param 2: a speed in m/s, -1 no change, -2 back to the default."""
        f, i = self.fleet, self.index
        if speed_mps == -1:
            return mav.MAV_RESULT_ACCEPTED
        if speed_mps == -2:
            self.commanded_speed_mps = None
            speed_mps = self.param_si("cruise_mps")
        elif speed_mps <= 0:
            return mav.MAV_RESULT_DENIED
        else:
            self.commanded_speed_mps = float(speed_mps)
        if self.flavour.speed_resets_on_first_setpoint:
            if self.wp_speed_mps is None and self.mode.nav is not Nav.MISSION:
                return mav.MAV_RESULT_ACCEPTED  # not in the WP sub-mode: the first setpoint resets it
            self.wp_speed_mps = float(speed_mps)
        f.speed_max[i] = speed_mps
        return mav.MAV_RESULT_ACCEPTED

    # ------------------------------------------------------------ setpoints

    def receive_setpoint(self, pos, vel) -> bool:
        """SET_POSITION_TARGET_*: remembered always (PX4 needs the stream before OFFBOARD),
        flown only in the flavour's setpoint mode (ArduPilot: once in the air)."""
        if self.failed:
            return False
        self.setpoint = Setpoint(pos, vel, self.now_s)
        if self.offboard_failsafe and self.armed:
            self.offboard_failsafe = False
            self._enter("OFFBOARD")  # PX4 goes back to OFFBOARD when the stream returns (measured)
        if self.mode.name != self.flavour.setpoint_mode or not self.armed:
            return False
        if not self.airborne and not self.flavour.setpoints_on_ground:
            return False
        self._apply_setpoint()
        return True

    def _setpoint_fresh(self, max_age_s: float) -> bool:
        return self.setpoint is not None and self.now_s - self.setpoint.t_s <= max_age_s

    def _apply_setpoint(self) -> None:
        """A position target flies at the WP speed (ArduPilot) or, on PX4, at the velocity given
        with it (a carrot's feed-forward), else at up to MPC_XY_VEL_MAX; a velocity alone is flown."""
        sp, f, i = self.setpoint, self.fleet, self.index
        if sp is None:
            return
        self.phase = ""
        if sp.pos is not None:
            if self.flavour.speed_resets_on_first_setpoint:
                speed = self.leg_speed()
            elif sp.vel is not None and math.hypot(sp.vel[0], sp.vel[1]) > 0.1:
                speed = math.hypot(sp.vel[0], sp.vel[1])
            else:
                speed = self.param_si("setpoint_mps")
            self._go(*sp.pos, speed)
        elif sp.vel is not None:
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
        log.info("sysid %d failed: %s", self.sysid, why)

    def lose_gps_fix(self) -> None:
        """A GPS fault: no fix from now on (the vehicle keeps flying on its estimate)."""
        if self.estimator.fix_lost_s is None:
            self.estimator.lose_fix(self.now_s)
            self.events.append("gps fix lost")

    # ------------------------------------------------------------ per-tick logic

    def busy(self, now_s: float) -> bool:
        """Whether ``update`` has anything to do this tick (a vehicle hovering in a hold or guided
        mode has nothing to do)."""
        if now_s >= self._next_check_s:
            return True
        if not self.armed:
            return False
        return not self.airborne or self.phase != "" or self.mode.nav in (Nav.OFFBOARD, Nav.RTL, Nav.MISSION)

    def update(self, now_s: float) -> None:
        self.now_s = now_s
        self._announce(now_s)
        if self.failed or not self.armed:
            return
        if self.airborne:
            if not self._was_airborne:
                self._was_airborne = True
                self.say("took_off")
            self.armed_on_ground_s = None
        elif self.phase not in ("climb_takeoff", "landed"):
            if self.armed_on_ground_s is None:
                self.armed_on_ground_s = now_s
            if now_s - self.armed_on_ground_s >= self.param_si("auto_disarm_s"):
                self.disarm(why="auto_disarmed")
                return
        if self.airborne:
            self._check_failsafes()
        nav, (x, y, z) = self.mode.nav, self.pos
        if self.phase == "climb_takeoff" and z >= self.takeoff_alt_m - 0.3:
            self.phase = ""
            if self.flavour.takeoff_mode is not None and nav is Nav.TAKEOFF:
                self._enter(self.flavour.hold_mode)
                self.hold_here()
        elif nav is Nav.OFFBOARD and not self._setpoint_fresh(self.param_si("offboard_loss_s")):
            self._offboard_lost()
        elif nav is Nav.RTL:
            self._rtl_step(x, y, z)
        elif nav is Nav.MISSION and self.mission is not None:
            self.mission.step(self)
        if self.phase == "descend":
            slow = z < SLOW_LANDING_BELOW_M
            self.fleet.descent_max[self.index] = self.param_si("land_mps" if slow else "descent_mps")
            if not self.airborne:
                self._touchdown()
        elif self.phase == "landed" and now_s >= self.phase_until_s:
            self._landing_disarm()

    def _check_failsafes(self) -> None:
        """The battery's critical level, then the geofence: each, once crossed, sends the vehicle
        into its action's mode (unless it is already coming down) and says so."""
        fs, params = self.flavour.failsafes, self.params
        fired = None
        if "battery" not in self.failsafes_fired:
            level = params[fs.battery_level_param]
            if fs.battery_level_in_mah:
                level /= max(params[self.flavour.capacity_param], 1.0)
            if level > 0 and self.fleet.energy_wh[self.index] <= level * self.fleet.capacity_wh:
                fired = "battery", fs.battery_actions.get(int(params[fs.battery_action_param]))
        if fired is None and "fence" not in self.failsafes_fired and self._outside_fence(fs):
            fired = "fence", fs.fence_actions.get(int(params[fs.fence_action_param]))
        if fired is None:
            return
        kind, mode = fired
        self.failsafes_fired.add(kind)
        self.events.append(f"{kind} failsafe: {mode or 'warning only'}")
        self.say(f"{kind}_failsafe", mav.MAV_SEVERITY_CRITICAL)
        if mode is not None and self.mode.nav not in (Nav.RTL, Nav.LAND):
            self.set_mode(mode)

    def _outside_fence(self, fs) -> bool:
        params = self.params
        if fs.fence_enable_param is not None and params[fs.fence_enable_param] <= 0:
            return False
        radius, ceiling = params[fs.fence_radius_param], params[fs.fence_alt_param]
        x, y, z = self.pos
        return (radius > 0 and math.hypot(x - self.home[0], y - self.home[1]) > radius) or (0 < ceiling < z)

    def _announce(self, now_s: float) -> None:
        """Warm-up milestones (ArduPilot's texts, home and origin once set) and ArduPilot's
        repeated pre-arm text while disarmed and not ready."""
        est = self.estimator
        while self._milestones_done < len(self._milestones) and now_s >= self._milestones[self._milestones_done][0]:
            what = self._milestones[self._milestones_done][1]
            self._milestones_done += 1
            if what == "gps_detected":
                self.say("gps_detected")
            elif what == "home" and est.home_set(now_s):
                self.say("origin_set")
                emit(self, ["GPS_GLOBAL_ORIGIN", "HOME_POSITION"])
            elif what == "ready" and est.position_ok(now_s):
                self.say("using_gps")
        left = self._milestones[self._milestones_done :]
        pending = left[0][0] if left else math.inf
        if self.armed and self.airborne:
            pending = min(pending, now_s + FAILSAFE_CHECK_S)
        if "prearm" in self.flavour.texts and not self.armed and not est.position_ok(now_s):
            if now_s >= self._next_prearm_text_s:
                self._next_prearm_text_s = now_s + PREARM_TEXT_EVERY_S
                self.say("prearm" if est.home_set(now_s) else "prearm_no_home", mav.MAV_SEVERITY_CRITICAL)
            pending = min(pending, self._next_prearm_text_s)
        self._next_check_s = pending

    def _start_rtl(self) -> None:
        """Return at the RTL altitude, or higher if already higher; PX4's return cone lowers it
        near home (RTL_CONE_ANG, never below RTL_DESCEND_ALT)."""
        x, y, z = self.pos
        alt = max(self.param_si("rtl_alt_m"), 0.0)
        cone = self.param_si("rtl_cone_deg")
        if 0 < cone < 90:
            d = math.hypot(self.home[0] - x, self.home[1] - y)
            alt = min(alt, max(self.param_si("rtl_descend_alt_m"), d / math.tan(math.radians(cone))))
        self.rtl_alt_m = max(float(z), alt)
        self.phase = "climb"
        self.say("rtl")

    def _rtl_step(self, x: float, y: float, z: float) -> None:
        hx, hy = self.home
        cruise = self.param_si("cruise_mps")
        if self.phase == "climb":
            self._go(x, y, self.rtl_alt_m, cruise)
            if z >= self.rtl_alt_m - 0.5 or math.hypot(hx - x, hy - y) < 1.0:
                self.phase = "return"
                self._go(hx, hy, self.rtl_alt_m, cruise)
        elif self.phase == "return" and math.hypot(hx - x, hy - y) < 1.0:
            self._at_home()
        elif self.phase == "loiter_home" and self.now_s >= self.phase_until_s:
            final = self.param_si("rtl_final_alt_m")
            if final > 0:  # ArduPilot's RTL_ALT_FINAL: stay up there
                self.phase = "descend_to"
                self._go(hx, hy, final, cruise)
            else:
                self._start_descent(hx, hy)
        elif self.phase == "descend_to" and z <= self.fleet.target[self.index, 2] + 0.3:
            delay = self.param_si("rtl_land_delay_s", -1.0)
            self.phase = "hover" if delay < 0 else "loiter_home"
            self.phase_until_s = self.now_s + max(delay, 0.0)

    def _at_home(self) -> None:
        """ArduPilot loiters RTL_LOIT_TIME, then lands (or holds at RTL_ALT_FINAL); PX4 lands at
        once with RTL_LAND_DELAY 0, else first descends to RTL_DESCEND_ALT and waits there."""
        hx, hy = self.home
        if "rtl_loiter_s" in self.flavour.param_names:
            self.phase = "loiter_home"
            self.phase_until_s = self.now_s + self.param_si("rtl_loiter_s")
        elif self.param_si("rtl_land_delay_s") == 0:
            self._start_descent(hx, hy)
        else:
            self.phase = "descend_to"
            self._go(hx, hy, min(self.param_si("rtl_descend_alt_m"), float(self.pos[2])), self.param_si("cruise_mps"))

    def _start_descent(self, x: float, y: float) -> None:
        self.phase = "descend"
        self._go(x, y, -1.0, self.param_si("cruise_mps"))  # aim below ground: touchdown at landing speed

    def _touchdown(self) -> None:
        """ArduPilot disarms at touchdown; PX4 detects the landing and disarms COM_DISARM_LAND later."""
        self._was_airborne = False
        self.say("landed")
        self.events.append("landed")
        self.phase = "landed"
        self.phase_until_s = self.now_s + self.param_si("landing_disarm_s")
        if self.now_s >= self.phase_until_s:
            self._landing_disarm()

    def _landing_disarm(self) -> None:
        self.disarm(why="landing_disarmed")
        if self.flavour.mode_after_landing is not None:
            self._enter(self.flavour.mode_after_landing)

    def _offboard_lost(self) -> None:
        """PX4's offboard-loss failsafe: the COM_OBL_RC_ACT mode, back to OFFBOARD with the stream."""
        self.events.append("offboard setpoints lost")
        self.say("offboard_lost", mav.MAV_SEVERITY_WARNING)
        fallback = _OFFBOARD_FALLBACK.get(int(self.params["COM_OBL_RC_ACT"]), "POSCTL")
        self.set_mode(fallback)
        self.offboard_failsafe = True
