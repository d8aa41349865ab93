"""PX4 through MAVSDK: Action for arm, take-off, hold, RTL and land; offboard position setpoints
streamed from a background thread while the decision loop runs.

PX4 leaves OFFBOARD (its offboard-loss failsafe, COM_OF_LOSS_T) when setpoints stop for
longer than its timeout, and refuses to enter it without a fresh stream, so the stream
cannot wait for the decision loop: a thread re-sends each agent's current, fenced setpoint
at ``rate_hz`` (wall clock). PX4 wants more than 2 Hz; against a simulator running
``--speedup S`` the rate must be above 2 * S Hz of wall time, because the sim's failsafe
runs in sim time. A lockstep simulator cannot host a setpoint stream at all (its time
stands still between the bridge's requests), so this backend needs ``--speedup``.

The telemetry, leader link and briefing still come over the bridge's pymavlink link;
MAVSDK gets its own connection per vehicle. MAVSDK-Python has no MAVLink signing, so a
signed fleet of PX4 vehicles is flown with the pymavlink backend instead.
"""

from __future__ import annotations

import threading
import time

from acr_flight import geo
from acr_flight.bridge.failsafe import Geofence, altitude_tolerance_m
from acr_flight.bridge.vehicle_link import BRIDGE_SYSID, LinkError, mav

#: MAVSDK's own identity: the bridge's system, the mission-planner component (pymavlink uses 191).
MAVSDK_COMPID = mav.MAV_COMP_ID_MISSIONPLANNER
#: Tries of one Action call (MAVSDK retries each MAVLink command itself as well).
ACTION_TRIES = 3


class Px4Offboard:
    """One MAVSDK instance per agent; ``take_off(mission)`` then ``goto``/``rtl`` per agent."""

    def __init__(self, urls: list[str], fence: Geofence, rate_hz: float = 10.0, connect_timeout_s: float = 10.0):
        from mavsdk import Configuration, Mavsdk
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.offboard import Offboard

        self.fence, self.rate_hz = fence, rate_hz
        self.sdks, self.actions, self.offboards = [], [], []
        self.targets: list[tuple[float, float, float] | None] = [None] * len(urls)
        self.streamed = [0] * len(urls)  # setpoints the thread sent, per agent
        self.origin = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        try:
            for url in urls:
                sdk = Mavsdk(Configuration.create_manual(BRIDGE_SYSID, MAVSDK_COMPID, True))
                self.sdks.append(sdk)
                sdk.add_any_connection(url)
                system = sdk.first_autopilot(connect_timeout_s)
                if system is None:
                    raise LinkError(f"{url}: MAVSDK found no autopilot within {connect_timeout_s:.0f} s")
                self.actions.append(Action(system))
                self.offboards.append(Offboard(system))
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------ Action

    def _act(self, i: int, what: str, fn, *args) -> None:
        """A bounded number of tries, then a LinkError that names the agent and the call."""
        from mavsdk.exceptions import MavsdkError

        for attempt in range(ACTION_TRIES):
            try:
                fn(*args)
                return
            except MavsdkError as e:
                if attempt == ACTION_TRIES - 1:
                    raise LinkError(f"uav_{i}: MAVSDK {what} failed after {ACTION_TRIES} tries ({e})") from None
                time.sleep(0.2)

    def take_off(self, mission) -> None:
        """Arm and take off each agent to its own survey altitude, then switch it to OFFBOARD
        holding where it is, with the stream already running (PX4 needs it first)."""
        self.origin = mission.cfg.map.origin
        for i, act in enumerate(self.actions):
            self._act(i, "set_takeoff_altitude", act.set_takeoff_altitude, mission.cfg.survey_altitude_of(i))
        for i, act in enumerate(self.actions):
            self._act(i, "arm", act.arm)
            self._act(i, "takeoff", act.takeoff)
        tol_m = altitude_tolerance_m(mission.cfg)
        mission._wait(
            lambda: all(
                abs(l.telemetry.rel_alt_m - mission.cfg.survey_altitude_of(i)) < tol_m
                and l.mode_name() != "TAKEOFF"  # PX4 ends its take-off in LOITER
                for i, l in enumerate(mission.agents)
            ),
            "take-off to survey altitude",
            120.0,
        )
        self._start_stream()
        for i, link in enumerate(mission.agents):
            x, y = link.position_xy()
            self.goto(i, float(x), float(y), mission.cfg.survey_altitude_of(i))
            link.setpoint_sender = self.goto
            link.rtl_override = self.rtl
        time.sleep(3.0 / self.rate_hz)
        for i, off in enumerate(self.offboards):
            self._act(i, "offboard start", off.start)
            mission.failsafes.fly_in(i, "OFFBOARD")
        mission._wait(lambda: all(l.mode_name() == "OFFBOARD" for l in mission.agents), "OFFBOARD engaged", 10.0)
        mission.event("all agents at survey altitude, in OFFBOARD (MAVSDK)")

    def goto(self, i: int, x_m: float, y_m: float, rel_alt_m: float) -> int:
        """Fence the setpoint and make it agent i's streamed target."""
        fenced = self.fence.admit(i, x_m, y_m, rel_alt_m, "mavsdk offboard")
        if fenced is None:
            return mav.MAV_RESULT_DENIED
        with self._lock:
            self.targets[i] = fenced
        self._send(i, fenced)
        return mav.MAV_RESULT_ACCEPTED

    def hold(self, i: int) -> None:
        self._stop_target(i)
        self._act(i, "hold", self.actions[i].hold)

    def rtl(self, i: int) -> int:
        self._stop_target(i)
        self._act(i, "return_to_launch", self.actions[i].return_to_launch)
        return mav.MAV_RESULT_ACCEPTED

    def land(self, i: int) -> None:
        self._stop_target(i)
        self._act(i, "land", self.actions[i].land)

    def _stop_target(self, i: int) -> None:
        with self._lock:
            self.targets[i] = None

    # ------------------------------------------------------------ the stream

    def _start_stream(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._stream, name="px4-offboard-stream", daemon=True)
            self._thread.start()

    def _stream(self) -> None:
        period_s = 1.0 / self.rate_hz
        next_s = time.monotonic()
        while not self._stop.is_set():
            with self._lock:
                targets = list(enumerate(self.targets))
            for i, target in targets:
                if target is not None:
                    self._send(i, target)
            next_s += period_s
            self._stop.wait(max(0.0, next_s - time.monotonic()))

    def _send(self, i: int, target: tuple[float, float, float]) -> None:
        from mavsdk.plugins.offboard import PositionGlobalYaw

        x, y, alt = target
        lat, lon = geo.map_to_geodetic(self.origin, x, y)
        try:
            self.offboards[i].set_position_global(
                PositionGlobalYaw(lat, lon, alt, 0.0, PositionGlobalYaw.AltitudeType.REL_HOME)
            )
            self.streamed[i] += 1
        except Exception:  # one lost setpoint is harmless; the next tick sends it again
            pass

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
            self._thread = None
        for sdk in self.sdks:
            sdk.destroy()
        self.sdks = []
