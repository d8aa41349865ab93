"""One vehicle over MAVLink: what the bridge hears from it and the commands it sends.

Everything here is plain MAVLink (common.xml plus the project's dialect), so the
same code drives the simulator and a real PX4 or ArduPilot vehicle.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from pymavlink import mavutil

from acr_flight import dialect, geo
from acr_flight.bridge.estimation import PositionTrack, UserMap
from acr_flight.config import MissionConfig

mav = dialect.mavlink_module()

#: Our own MAVLink identity: a companion computer (onboard agent) component.
BRIDGE_SYSID = 245
BRIDGE_COMPID = mav.MAV_COMP_ID_ONBOARD_COMPUTER


class LinkError(RuntimeError):
    """A vehicle that does not answer, refuses a command, or cannot be reached."""


@dataclass
class Telemetry:
    """The latest of what a vehicle reported, in map metres and sim seconds."""

    sysid: int | None = None
    autopilot: int | None = None
    custom_mode: int | None = None
    armed: bool = False
    heartbeat_wall_s: float | None = None
    heartbeats: int = 0
    heartbeat_sim_s: float | None = None
    sim_time_s: float = 0.0
    xy: PositionTrack | None = None
    rel_alt_m: float = 0.0
    fix_type: int | None = None  # GPS_RAW_INT's, None until one is heard
    battery_remaining_pct: float | None = None
    energy_consumed_wh: float | None = None
    resolution_index: int = 0
    briefing_step: int = -1  # latest ground-station step heard
    resolution_p: int | None = None
    failed: bool = False
    statustext: list[str] = field(default_factory=list)


class VehicleLink:
    """A pymavlink connection to one vehicle, polled without blocking.

    ``poll()`` drains the socket into ``telemetry`` and the shared ``users``
    map; commands wait for their COMMAND_ACK while polling, with retries.
    """

    def __init__(
        self,
        url: str,
        cfg: MissionConfig,
        users: UserMap | None = None,
        source_system: int = BRIDGE_SYSID,
        signing_key: bytes | None = None,
        link_id: int = 0,
    ):
        self.url = url
        self.cfg = cfg
        self.users = users
        try:
            self.conn = dialect.connect(
                url, source_system=source_system, source_component=BRIDGE_COMPID, autoreconnect=False
            )
        except OSError as e:
            raise LinkError(f"{url}: cannot open the link ({e.strerror or e})") from None
        if signing_key is not None:
            # link_id apart per link: leader-link frames relayed between links keep the sender's
            # (system, component, link) stream, whose timestamps must rise for replay checks.
            self.conn.setup_signing(signing_key, sign_outgoing=True, allow_unsigned_callback=None, link_id=link_id)
        self.rejected_signature = 0  # frames dropped for a missing, wrong or replayed signature
        self.rejected_malformed = 0  # datagrams the MAVLink parser could not make sense of
        self.index = 0  # the agent's index in the mission, for the geofence
        self.fence = None  # failsafe.Geofence: every position this link sends goes through it
        self.use_setpoints = False  # ArduPilot: SET_POSITION_TARGET_GLOBAL_INT instead of DO_REPOSITION
        self.setpoint_sender = None  # (index, x, y, alt) -> MAV_RESULT: another backend (MAVSDK offboard)
        self.rtl_override = None  # index -> MAV_RESULT: another backend's RTL
        self.telemetry = Telemetry()
        self.acks: dict[int, int] = {}
        self.embeddings: list = []  # ACR_LEADER_EMBEDDING messages, consumed by the leader link
        self.peer_states: dict[int, object] = {}  # agent index -> its latest ACR_AGENT_STATE
        self.uav_briefing: dict[int, object] = {}  # non-agent index -> its latest ACR_UAV_BRIEFING
        self.sim_time_reports: list[float] = []

    # ------------------------------------------------------------ hearing

    def poll(self) -> int:
        """Handle every message waiting on the socket; returns how many."""
        if not isinstance(self.conn, mavutil.mavudp):
            return self._poll_stream()
        n = 0
        while True:
            try:
                data = self.conn.recv()
            except OSError:
                break
            if not data:
                break
            for msg in self._parse_datagram(data):
                n += 1
                self._handle(msg)
        return n

    def _parse_datagram(self, data: bytes) -> list:
        """The frames of one UDP datagram, parsed from a fresh parser state.

        pymavlink's parser keeps a half-read frame from one datagram to the next, so one
        truncated or garbled datagram could swallow the valid frames that follow it (the
        fuzz test found VehicleLink deaf after 3000 such datagrams); a datagram boundary is
        a frame boundary on UDP, as the simulator's parser also assumes.
        """
        rx = self.conn.mav
        rx.buf, rx.buf_index = bytearray(), 0
        rx.expected_length, rx.have_prefix_error = mav.HEADER_LEN_V1 + 2, False
        try:
            msgs = rx.parse_buffer(data) or []
        except Exception:  # pymavlink raises more than MAVError on some garbage (struct, index errors)
            self.rejected_malformed += 1
            return []
        for m in msgs:
            if m.get_type() != "BAD_DATA":
                self.conn.post_message(m)
        return msgs

    def _poll_stream(self) -> int:
        """A byte stream (TCP, serial): frames may straddle reads, so the parser keeps its state."""
        n = 0
        while True:
            try:
                msg = self.conn.recv_msg()
            except (OSError, ValueError):
                break
            if msg is None:
                break
            n += 1
            self._handle(msg)
        return n

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        tel = self.telemetry
        src = msg.get_srcSystem()
        if kind == "BAD_DATA":
            if getattr(msg, "reason", "") == "Invalid signature":
                self.rejected_signature += 1
            return
        if kind == "ACR_USER_BRIEFING":
            tel.briefing_step = max(tel.briefing_step, msg.step)
            if self.users is not None:
                self.users.observe(msg.user_id, (msg.x_m, msg.y_m), tel.sim_time_s)
            return
        if kind == "ACR_USER_DETECTION":  # the camera's own sighting refines that user's track
            if self.users is not None:
                self.users.observe(msg.user_id, (msg.x_m, msg.y_m), msg.time_boot_ms / 1e3)
            return
        if kind == "ACR_LEADER_EMBEDDING":
            self.embeddings.append(msg)
            return
        if kind == "ACR_AGENT_STATE":
            old = self.peer_states.get(msg.sender)
            if old is None or msg.step >= old.step:
                self.peer_states[msg.sender] = msg
            return
        if kind == "ACR_UAV_BRIEFING":
            self.uav_briefing[msg.uav_index] = msg
            return
        if kind == "ACR_SIM_TIME":
            tel.sim_time_s = max(tel.sim_time_s, msg.time_usec / 1e6)
            self.sim_time_reports.append(msg.time_usec / 1e6)
            return
        if tel.sysid is None and kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            tel.sysid = src
        if src != tel.sysid:
            return
        if kind == "HEARTBEAT":
            tel.autopilot = msg.autopilot
            tel.custom_mode = msg.custom_mode
            tel.armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
            if msg.system_status in (mav.MAV_STATE_FLIGHT_TERMINATION, mav.MAV_STATE_EMERGENCY):
                tel.failed = True
            tel.heartbeat_wall_s = time.monotonic()
            tel.heartbeats += 1
            tel.heartbeat_sim_s = tel.sim_time_s
        elif kind == "GLOBAL_POSITION_INT":
            tel.sim_time_s = max(tel.sim_time_s, msg.time_boot_ms / 1e3)
            x, y = geo.geodetic_to_map(self.cfg.map.origin, msg.lat / 1e7, msg.lon / 1e7)
            if tel.xy is None:
                tel.xy = PositionTrack((x, y), tel.sim_time_s, self.cfg.sim.gps_noise_sigma_m)
            else:
                tel.xy.update((x, y), tel.sim_time_s)
            tel.rel_alt_m = msg.relative_alt / 1e3
        elif kind == "GPS_RAW_INT":
            tel.fix_type = msg.fix_type
        elif kind == "BATTERY_STATUS":
            if msg.energy_consumed >= 0:
                tel.energy_consumed_wh = msg.energy_consumed * 100.0 / 3600.0  # hJ -> Wh
            if msg.battery_remaining >= 0:
                tel.battery_remaining_pct = float(msg.battery_remaining)
        elif kind == "ACR_CAMERA_STATUS":
            tel.resolution_index = int(msg.resolution_index)
            tel.resolution_p = int(msg.resolution_p)
        elif kind == "SYSTEM_TIME":
            tel.sim_time_s = max(tel.sim_time_s, msg.time_boot_ms / 1e3)
        elif kind == "COMMAND_ACK":
            self.acks[msg.command] = msg.result
        elif kind == "STATUSTEXT":
            tel.statustext.append(msg.text)

    # ------------------------------------------------------------ derived state

    def battery_wh(self) -> float:
        """The MDP's battery: usable energy left above the reserve kept for the way home.

        The pack holds ``energy.battery_wh`` usable plus ``energy.reserve_wh``;
        BATTERY_STATUS's consumed energy (or remaining %) is counted against it.
        """
        tel, e = self.telemetry, self.cfg.energy
        if tel.energy_consumed_wh is not None:
            return max(e.battery_wh - tel.energy_consumed_wh, 0.0)
        if tel.battery_remaining_pct is not None:
            return max((e.battery_wh + e.reserve_wh) * tel.battery_remaining_pct / 100.0 - e.reserve_wh, 0.0)
        return e.battery_wh

    def position_xy(self) -> np.ndarray | None:
        tel = self.telemetry
        return None if tel.xy is None else tel.xy.position()

    def heartbeat_age_s(self, sim_now_s: float) -> float:
        """Sim seconds since the last HEARTBEAT."""
        t = self.telemetry.heartbeat_sim_s
        return float("inf") if t is None else sim_now_s - t

    # ------------------------------------------------------------ commands

    @property
    def target(self) -> int:
        if self.telemetry.sysid is None:
            raise LinkError(f"{self.url}: no heartbeat heard yet")
        return self.telemetry.sysid

    def command(self, cmd: int, *params: float, timeout_s: float = 1.5, retries: int = 3, pump=None) -> int:
        """COMMAND_LONG with retries until a COMMAND_ACK; returns its MAV_RESULT.

        ``pump`` is called while waiting (the mission passes one that keeps
        every link drained and, in lockstep, lets the clock tick).
        """
        p = list(params) + [0.0] * (7 - len(params))
        return self._until_acked(
            cmd,
            lambda attempt: self.conn.mav.command_long_send(self.target, 1, cmd, attempt, *p),
            timeout_s,
            retries,
            pump,
        )

    def command_int(
        self,
        cmd: int,
        frame: int,
        params: tuple[float, float, float, float],
        x: int,
        y: int,
        z: float,
        timeout_s: float = 1.5,
        retries: int = 3,
        pump=None,
    ) -> int:
        """COMMAND_INT (positions as degE7 integers, with a frame), retried like ``command``."""
        return self._until_acked(
            cmd,
            lambda _: self.conn.mav.command_int_send(self.target, 1, frame, cmd, 0, 0, *params, x, y, z),
            timeout_s,
            retries,
            pump,
        )

    def _until_acked(self, cmd: int, send, timeout_s: float, retries: int, pump) -> int:
        """Send (``send(attempt)``) and wait for the COMMAND_ACK, a bounded number of times."""
        for attempt in range(retries + 1):
            self.acks.pop(cmd, None)
            send(attempt)
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                (pump or self.poll)()
                if cmd in self.acks:
                    return self.acks.pop(cmd)
                time.sleep(0.001)
        raise LinkError(f"{self.url}: no COMMAND_ACK for command {cmd} after {retries + 1} tries")

    def mode_params(self, name: str) -> tuple[float, ...]:
        """MAV_CMD_DO_SET_MODE parameters for a mode name, in the vehicle's own flavour."""
        mapping = self.conn.mode_mapping() or {}
        if name not in mapping:
            raise LinkError(f"{self.url}: the vehicle offers no mode {name!r} (has {sorted(mapping)})")
        value = mapping[name]
        if isinstance(value, tuple):  # PX4: (base flags, main mode, sub mode)
            return tuple(float(v) for v in value)
        return (float(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(value))

    def set_mode(self, name: str, pump=None) -> int:
        return self.command(mav.MAV_CMD_DO_SET_MODE, *self.mode_params(name), pump=pump)

    def mode_name(self) -> str | None:
        mapping = self.conn.mode_mapping() or {}
        cm = self.telemetry.custom_mode
        for name, value in mapping.items():
            if isinstance(value, tuple):
                if cm == (int(value[1]) << 16) | (int(value[2]) << 24):
                    return name
            elif cm == value:
                return name
        return None

    def reposition(self, x_m: float, y_m: float, rel_alt_m: float, speed_mps: float = -1.0, pump=None) -> int:
        """MAV_CMD_DO_REPOSITION to a map point, in the global frame with relative altitude
        (speed -1: the vehicle's default)."""
        lat, lon = geo.map_to_geodetic(self.cfg.map.origin, x_m, y_m)
        return self.command_int(
            mav.MAV_CMD_DO_REPOSITION,
            mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            (float(speed_mps), float(mav.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE), 0.0, float("nan")),
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            float(rel_alt_m),
            pump=pump,
        )

    def goto(self, x_m: float, y_m: float, rel_alt_m: float, speed_mps: float = -1.0, pump=None) -> int:
        """Fly to a map point through the geofence, by whichever backend flies this vehicle."""
        if self.setpoint_sender is not None:  # it fences what it streams itself
            return self.setpoint_sender(self.index, x_m, y_m, rel_alt_m)
        if self.fence is not None:
            fenced = self.fence.admit(
                self.index, x_m, y_m, rel_alt_m, "set_position_target" if self.use_setpoints else "do_reposition"
            )
            if fenced is None:
                return mav.MAV_RESULT_DENIED
            x_m, y_m, rel_alt_m = fenced
        if self.use_setpoints:
            # No ACK exists for a setpoint: each copy is followed by an ACKed request on the same
            # link, which the vehicle handles after it (so a lockstep sim cannot run ahead of it);
            # the second copy covers one lost on the way.
            for _ in range(2):
                self.set_position_target(x_m, y_m, rel_alt_m)
                self.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, pump=pump)
            return mav.MAV_RESULT_ACCEPTED
        return self.reposition(x_m, y_m, rel_alt_m, speed_mps=speed_mps, pump=pump)

    def set_position_target(self, x_m: float, y_m: float, rel_alt_m: float) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT (position only): ArduPilot GUIDED flies to it and holds."""
        lat, lon = geo.map_to_geodetic(self.cfg.map.origin, x_m, y_m)
        ignore_all_but_position = 0b110111111000
        self.conn.mav.set_position_target_global_int_send(
            0,
            self.target,
            1,
            mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            ignore_all_but_position,
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            float(rel_alt_m),
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
        )

    def rtl(self, pump=None) -> int:
        """Return to launch, by whichever backend flies this vehicle."""
        if self.rtl_override is not None:
            return self.rtl_override(self.index)
        return self.command(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, pump=pump)

    def arm_and_take_off(self, rel_alt_m: float, pump=None) -> None:
        """Arm and climb to ``rel_alt_m``: ArduPilot takes off in GUIDED, PX4 in its TAKEOFF mode."""
        if self.telemetry.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA:
            self._expect_accepted(self.set_mode("GUIDED", pump=pump), "GUIDED")
        self._expect_accepted(self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, pump=pump), "arm")
        nan = float("nan")
        self._expect_accepted(
            self.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, rel_alt_m, pump=pump), "takeoff"
        )

    def _expect_accepted(self, result: int, what: str) -> None:
        if result != mav.MAV_RESULT_ACCEPTED:
            raise LinkError(f"{self.url}: {what} refused by the vehicle (MAV_RESULT {result})")

    def close(self) -> None:
        try:
            self.conn.close()
        except OSError:
            pass
