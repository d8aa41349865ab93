"""One simulated autopilot: modes, pre-arm checks, arming and the auto-disarm, take-off, setpoints,
repositions, speeds, RTL and landing, and its own failsafes (battery, geofence), as PX4 or
ArduCopter do them (``Flavour``). Commands and mode changes from any ground station on its link
are obeyed alike, as the real stacks obey them.

The autopilot flies the vehicle only through the physics' targets and limits (``physics.Fleet``);
its position estimate warms up in vehicle time (``estimator.Estimator``). RTL and landing
(``return_home``), the failsafes (``failsafes``) and the warm-up texts (``announcements``) are
classes of their own that it runs. Every action returns the
MAV_RESULT the real stack gives, and changes the state only where the real stack would.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from typing import TYPE_CHECKING

import numpy as np

from acr_flight.geo import map_to_geodetic

from .announcements import Announcements
from .estimator import Estimator
from .failsafes import FailsafeMonitor
from .flavour import Flavour, Mode, Nav, mav
from .guidance import Guidance, Setpoint
from .physics import GROUND_M, Fleet
from .return_home import ReturnHome
from .telemetry import statustext

if TYPE_CHECKING:
    from .camera import Camera

log = logging.getLogger(__name__)

#: In the air the failsafes are looked at this often (vehicle s), hovering or not.
FAILSAFE_CHECK_S = 1.0
#: PX4's OFFBOARD wants a setpoint stream above 2 Hz before it switches.
OFFBOARD_STREAM_S = 0.5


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
        self.guidance = Guidance(self)
        self.failed = ""  # why it failed: "" = healthy, "battery", "malfunction"
        self.silent = False  # a malfunctioning non-agent says nothing at all
        self.offboard_failsafe = False  # PX4 left OFFBOARD for a lost stream (and returns when it is back)
        self.armed_on_ground_s: float | None = None  # since when it sits armed on the ground
        self.disarmed_at_s: float | None = None  # when it last disarmed (world time)
        self.last_fixed_pos: tuple[float, float, float] | None = None
        self.text_id = 0
        self.now_s = 0.0
        self.events: deque[str] = deque(maxlen=500)
        self._next_check_s = 0.0
        self.was_airborne = False
        self.world, self.link, self.streams, self.mission = world, link, streams, mission
        self.camera: Camera | None = None  # the world adds one (it needs the vehicle), unless it has none
        self.homing = ReturnHome(self)
        self.failsafes = FailsafeMonitor(self)
        self.announcements = Announcements(self)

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

    def enter(self, name: str) -> None:
        new = self.flavour.mode(name)
        if new is not self.mode:
            self.events.append(f"mode {self.mode.name} -> {new.name}")
            log.debug("sysid %d: mode %s -> %s", self.sysid, self.mode.name, new.name)
        self.mode = new
        self.phase = ""
        self.guidance.wp_speed_mps = None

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
        if self.mode.nav is Nav.OFFBOARD and not self.guidance.setpoint_fresh(OFFBOARD_STREAM_S):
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
        if nav is Nav.OFFBOARD and not self.guidance.setpoint_fresh(OFFBOARD_STREAM_S):
            if not self.flavour.offboard_without_stream_accepted:
                return mav.MAV_RESULT_DENIED
            if not self.airborne:  # PX4: on the ground it enters OFFBOARD (and then refuses to arm)
                self.enter(mode.name)
            return mav.MAV_RESULT_ACCEPTED  # in the air it ACKs and stays where it is
        if nav is Nav.MISSION and (self.mission is None or not self.mission.items):
            return mav.MAV_RESULT_DENIED
        if nav in (Nav.RTL, Nav.LAND, Nav.TAKEOFF) and not self.armed:
            return mav.MAV_RESULT_DENIED
        self.enter(mode.name)
        self.offboard_failsafe = False
        if nav is Nav.HOLD or nav is Nav.GUIDED:
            self.guidance.hold_here()
        elif nav is Nav.RTL:
            self.homing.start_rtl()
        elif nav is Nav.LAND:
            self.homing.start_descent(self.pos[0], self.pos[1])
        elif nav is Nav.TAKEOFF:
            self._start_takeoff(self.param_si("takeoff_alt_m"))
        elif nav is Nav.OFFBOARD:
            self.guidance.apply_setpoint()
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
        self.guidance.hold_here()
        self.armed_on_ground_s = self.now_s
        if self.mode.nav is Nav.TAKEOFF and self.phase != "climb_takeoff":
            self.enter(self.flavour.hold_mode)  # PX4 after a NAV_TAKEOFF while disarmed (measured)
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
        self.disarmed_at_s = self.now_s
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
            self.enter(f.takeoff_mode)  # PX4: ACCEPTED and in TAKEOFF, but nothing flies
            return mav.MAV_RESULT_ACCEPTED
        if f.takeoff_mode is None and (self.mode.nav is not Nav.GUIDED or self.airborne):
            return mav.MAV_RESULT_FAILED  # ArduCopter takes off from the ground in GUIDED only
        if math.isnan(alt_rel_m):
            alt_rel_m = self.param_si("takeoff_alt_m")
        if alt_rel_m <= 0:
            return mav.MAV_RESULT_DENIED
        if f.takeoff_mode is not None:
            self.enter(f.takeoff_mode)
        self.guidance.wp_speed_mps = None
        self._start_takeoff(alt_rel_m)
        return mav.MAV_RESULT_ACCEPTED

    def _start_takeoff(self, alt_rel_m: float) -> None:
        self.takeoff_alt_m = alt_rel_m
        self.phase = "climb_takeoff"
        x, y, _ = self.pos
        self.guidance.go(x, y, alt_rel_m, self.param_si("cruise_mps"))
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
            self.enter(f.hold_mode)
        self.phase = ""
        self.guidance.go(x, y, alt, self.guidance.leg_speed(speed_mps if f.reposition_speed_honoured else None))
        return mav.MAV_RESULT_ACCEPTED

    # ------------------------------------------------------------ setpoints

    def receive_setpoint(self, pos, vel) -> bool:
        """SET_POSITION_TARGET_*: remembered always (PX4 needs the stream before OFFBOARD),
        flown only in the flavour's setpoint mode (ArduPilot: once in the air)."""
        if self.failed:
            return False
        self.guidance.setpoint = Setpoint(pos, vel, self.now_s)
        if self.offboard_failsafe and self.armed:
            self.offboard_failsafe = False
            self.enter("OFFBOARD")  # PX4 goes back to OFFBOARD when the stream returns (measured)
        if self.mode.name != self.flavour.setpoint_mode or not self.armed:
            return False
        if not self.airborne and not self.flavour.setpoints_on_ground:
            return False
        self.guidance.apply_setpoint()
        return True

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
        self._next_check_s = self.announcements.announce(now_s)
        if self.armed and self.airborne:
            self._next_check_s = min(self._next_check_s, now_s + FAILSAFE_CHECK_S)
        if self.failed or not self.armed:
            return
        if self.airborne:
            if not self.was_airborne:
                self.was_airborne = True
                self.say("took_off")
            self.armed_on_ground_s = None
        elif self.phase not in ("climb_takeoff", "landed"):
            if self.armed_on_ground_s is None:
                self.armed_on_ground_s = now_s
            if now_s - self.armed_on_ground_s >= self.param_si("auto_disarm_s"):
                self.disarm(why="auto_disarmed")
                return
        if self.airborne:
            self.failsafes.check()
        nav, (x, y, z) = self.mode.nav, self.pos
        if self.phase == "climb_takeoff" and z >= self.takeoff_alt_m - 0.3:
            self.phase = ""
            if self.flavour.takeoff_mode is not None and nav is Nav.TAKEOFF:
                self.enter(self.flavour.hold_mode)
                self.guidance.hold_here()
        elif nav is Nav.OFFBOARD and not self.guidance.setpoint_fresh(self.param_si("offboard_loss_s")):
            self.failsafes.offboard_lost()
        elif nav is Nav.RTL:
            self.homing.step_rtl(x, y, z)
        elif nav is Nav.MISSION and self.mission is not None:
            self.mission.step(self)
        self.homing.step_landing(now_s, z)
