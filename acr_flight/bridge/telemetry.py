"""What one vehicle reports, decoded into its state: a dispatch table from message type to handler.

Only the vehicle's own system counts: its autopilot (component 1, learnt from the first
autopilot HEARTBEAT) for flight telemetry, any of its components for camera messages and
command ACKs. A position counts only with a 3D GPS fix, non-zero coordinates and, where the
vehicle reports its EKF, an absolute horizontal position estimate: ArduPilot sends
GLOBAL_POSITION_INT at lat = lon = 0 before its EKF has an origin, and a wrong lat/lon with
fix_type 1 (docs/autopilots.md 0.5).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink import mavutil

from acr_flight import geo
from acr_flight.bridge.clock import VehicleClock
from acr_flight.bridge.estimation import PositionTrack
from acr_flight.bridge.wire import mav

log = logging.getLogger(__name__)

#: EKF_STATUS_REPORT flags GUIDED flight needs: attitude, horizontal velocity, absolute
#: horizontal position and its prediction (docs/autopilots.md 1.4); CONST_POS_MODE means no GPS yet.
EKF_READY_FLAGS = mav.EKF_ATTITUDE | mav.EKF_VELOCITY_HORIZ | mav.EKF_POS_HORIZ_ABS | mav.EKF_PRED_POS_HORIZ_ABS
EKF_CONST_POS_MODE = mav.EKF_CONST_POS_MODE
#: A STATUSTEXT chunk this long is followed by more of the same text (MAVLink 2 chunking).
STATUSTEXT_CHUNK = 50
_AUTOPILOT = mav.MAV_COMP_ID_AUTOPILOT1


@dataclass(frozen=True)
class Home:
    lat_deg: float
    lon_deg: float
    amsl_m: float
    xy: tuple[float, float]  # map metres


@dataclass(frozen=True)
class StatusText:
    time_s: float  # the vehicle's clock
    severity: int
    text: str


@dataclass
class Battery:
    """BATTERY_STATUS of the first battery; None where the vehicle says it does not know."""

    remaining_pct: float | None = None
    consumed_mah: float | None = None
    consumed_wh: float | None = None  # energy_consumed (hJ) in Wh
    voltage_v: float | None = None
    current_a: float | None = None
    reports: int = 0


@dataclass(frozen=True)
class GpsAccuracy:
    """GPS_RAW_INT's own accuracy fields as sent: ``h_acc``/``v_acc`` in mm (MAVLink 2 extensions:
    0 where the sender leaves them out) and ``eph``/``epv`` (DOP x 100, UINT16_MAX unknown).
    ``bridge.tolerance`` turns them into metres."""

    h_acc_mm: int
    v_acc_mm: int
    eph: int
    epv: int


@dataclass
class VehicleState:
    sysid: int | None = None
    #: other systems whose autopilot HEARTBEAT came on this link (several vehicles behind one URL)
    other_systems: set[int] = field(default_factory=set)
    autopilot: int | None = None
    mav_type: int | None = None
    mode: str | None = None  # mavutil's name of the HEARTBEAT's custom mode
    armed: bool = False
    emergency: bool = False  # HEARTBEAT system_status EMERGENCY or FLIGHT_TERMINATION
    system_status: int | None = None  # HEARTBEAT's MAV_STATE
    heartbeats: int = 0
    messages: int = 0  # from the autopilot, for the liveness watch
    seen_ids: set[int] = field(default_factory=set)  # message ids the autopilot has sent
    clock: VehicleClock = field(default_factory=VehicleClock)
    fix_type: int | None = None
    satellites: int | None = None
    gps_accuracy: GpsAccuracy | None = None  # the latest GPS_RAW_INT's
    track: PositionTrack | None = None  # map metres, fixes only
    position_time_s: float | None = None
    rel_alt_m: float | None = None
    amsl_m: float | None = None
    home: Home | None = None
    ekf_flags: int | None = None
    prearm_ok: bool | None = None  # SYS_STATUS's pre-arm bit
    landed_state: int | None = None
    battery: Battery = field(default_factory=Battery)
    texts: list[StatusText] = field(default_factory=list)
    params: dict[str, tuple[float, int]] = field(default_factory=dict)  # name -> (raw value, MAV_PARAM_TYPE)
    camera_compid: int | None = None  # the component that sent CAMERA_INFORMATION
    camera_resolution_index: int | None = None  # ACR_CAMERA_STATUS

    @property
    def has_fix(self) -> bool:
        return (self.fix_type or 0) >= mav.GPS_FIX_TYPE_3D_FIX

    @property
    def ekf_ready(self) -> bool | None:
        """None when the vehicle reports no EKF (PX4, the simulator)."""
        if self.ekf_flags is None:
            return None
        return self.ekf_flags & EKF_READY_FLAGS == EKF_READY_FLAGS and not self.ekf_flags & EKF_CONST_POS_MODE

    def position_xy(self):
        return None if self.track is None else self.track.position()

    def last_texts(self, n: int = 3, since_s: float = -1.0) -> list[str]:
        return [t.text for t in self.texts if t.time_s >= since_s][-n:]


class TelemetryDecoder:
    """Feeds one link's messages into a ``VehicleState`` (and ACKs to ``on_ack``, ACR messages to
    ``acr_handlers``)."""

    def __init__(
        self,
        state: VehicleState,
        origin,
        gps_sigma_m: float,
        on_ack: Callable,
        acr_handlers: dict[str, Callable],
        on_reboot: Callable[[], object] = lambda: None,
        label: str = "vehicle",
        sysid: int | None = None,
    ):
        """``sysid``: the only system taken for the vehicle (``URL#SYSID``); None: the first autopilot heard."""
        self.state, self.origin, self.gps_sigma_m = state, origin, gps_sigma_m
        self.only_sysid = sysid
        self.on_ack, self.on_reboot, self.label = on_ack, on_reboot, label
        self.acr = acr_handlers
        self._chunks: dict[int, list[str]] = {}
        self._autopilot_handlers = {
            "HEARTBEAT": self._heartbeat,
            "GLOBAL_POSITION_INT": self._global_position,
            "GPS_RAW_INT": self._gps_raw,
            "HOME_POSITION": self._home,
            "EKF_STATUS_REPORT": self._ekf,
            "SYS_STATUS": self._sys_status,
            "EXTENDED_SYS_STATE": self._extended_sys_state,
            "BATTERY_STATUS": self._battery,
            "STATUSTEXT": self._statustext,
            "PARAM_VALUE": self._param_value,
        }
        self._any_component_handlers = {
            "COMMAND_ACK": self._ack,
            "CAMERA_INFORMATION": self._camera_information,
            "ACR_CAMERA_STATUS": self._camera_status,
        }

    def feed(self, msg) -> None:
        kind = msg.get_type()
        handler = self.acr.get(kind)
        if handler is not None:
            handler(msg)
            return
        st, src, comp = self.state, msg.get_srcSystem(), msg.get_srcComponent()
        autopilot_beat = kind == "HEARTBEAT" and comp == _AUTOPILOT and msg.autopilot != mav.MAV_AUTOPILOT_INVALID
        if st.sysid is None:
            if not autopilot_beat or self.only_sysid not in (None, src):
                return
            st.sysid = src
            log.info("%s: system id %d (autopilot %d, type %d)", self.label, src, msg.autopilot, msg.type)
        if src != st.sysid:
            if autopilot_beat:
                st.other_systems.add(src)
            return
        handler = self._any_component_handlers.get(kind)
        if handler is not None:
            handler(msg)
            return
        if comp != _AUTOPILOT:
            return
        st.messages += 1
        st.seen_ids.add(msg.get_msgId())
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms is not None and st.clock.observe(boot_ms):
            log.warning("%s: rebooted (time_boot_ms went back to %.1f s)", self.label, boot_ms / 1e3)
            self.on_reboot()
        handler = self._autopilot_handlers.get(kind)
        if handler is not None:
            handler(msg)

    # ------------------------------------------------------------ autopilot messages

    def _heartbeat(self, msg) -> None:
        st = self.state
        if msg.autopilot == mav.MAV_AUTOPILOT_INVALID:
            return  # another ground station or companion on the same link
        st.autopilot, st.mav_type = msg.autopilot, msg.type
        st.mode = mavutil.mode_string_v10(msg)
        st.armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        st.system_status = msg.system_status
        st.emergency = msg.system_status in (mav.MAV_STATE_FLIGHT_TERMINATION, mav.MAV_STATE_EMERGENCY)
        st.heartbeats += 1

    def _gps_raw(self, msg) -> None:
        self.state.fix_type, self.state.satellites = msg.fix_type, msg.satellites_visible
        self.state.gps_accuracy = GpsAccuracy(
            int(getattr(msg, "h_acc", 0)), int(getattr(msg, "v_acc", 0)), int(msg.eph), int(msg.epv)
        )

    def _global_position(self, msg) -> None:
        st = self.state
        if not st.has_fix or (msg.lat == 0 and msg.lon == 0):
            return
        if st.ekf_flags is not None and not st.ekf_flags & mav.EKF_POS_HORIZ_ABS:
            return
        now = st.clock.now_s
        x, y = geo.geodetic_to_map(self.origin, msg.lat / 1e7, msg.lon / 1e7)
        if st.track is None:
            st.track = PositionTrack((x, y), now, self.gps_sigma_m)
        else:
            st.track.update((x, y), now)
        st.position_time_s = now
        st.rel_alt_m, st.amsl_m = msg.relative_alt / 1e3, msg.alt / 1e3

    def _home(self, msg) -> None:
        if msg.latitude == 0 and msg.longitude == 0:
            return
        lat, lon = msg.latitude / 1e7, msg.longitude / 1e7
        x, y = geo.geodetic_to_map(self.origin, lat, lon)
        self.state.home = Home(lat, lon, msg.altitude / 1e3, (float(x), float(y)))

    def _ekf(self, msg) -> None:
        self.state.ekf_flags = msg.flags

    def _sys_status(self, msg) -> None:
        if msg.onboard_control_sensors_present & mav.MAV_SYS_STATUS_PREARM_CHECK:
            self.state.prearm_ok = bool(msg.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK)

    def _extended_sys_state(self, msg) -> None:
        self.state.landed_state = msg.landed_state

    def _battery(self, msg) -> None:
        if msg.id != 0:
            return
        b = self.state.battery
        b.remaining_pct = float(msg.battery_remaining) if msg.battery_remaining >= 0 else None
        b.consumed_mah = float(msg.current_consumed) if msg.current_consumed >= 0 else None
        b.consumed_wh = msg.energy_consumed * 100.0 / 3600.0 if msg.energy_consumed >= 0 else None  # hJ -> Wh
        b.voltage_v = msg.voltages[0] / 1e3 if msg.voltages[0] not in (0, 65535) else None
        b.current_a = msg.current_battery / 100.0 if msg.current_battery >= 0 else None
        b.reports += 1

    def _statustext(self, msg) -> None:
        """PX4 splits texts over 50 characters into chunks of one ``id`` and marks texts that
        are also sent as events with a trailing tab."""
        text, chunk_id = msg.text, getattr(msg, "id", 0)
        if chunk_id:
            parts = self._chunks.setdefault(chunk_id, [])
            parts.append(text)
            if len(text) >= STATUSTEXT_CHUNK:
                return
            text = "".join(self._chunks.pop(chunk_id))
        text = text.rstrip("\t\0 ")
        self.state.texts.append(StatusText(self.state.clock.now_s, msg.severity, text))
        log.log(
            logging.WARNING if msg.severity <= mav.MAV_SEVERITY_WARNING else logging.DEBUG,
            "%s says: %s",
            self.label,
            text,
        )

    def _param_value(self, msg) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        self.state.params[name.rstrip("\0")] = (float(msg.param_value), int(msg.param_type))

    # ------------------------------------------------------------ any component of the vehicle

    def _ack(self, msg) -> None:
        self.on_ack(msg)

    def _camera_information(self, msg) -> None:
        if self.state.camera_compid is None:
            log.info("%s: camera at component %d", self.label, msg.get_srcComponent())
        self.state.camera_compid = msg.get_srcComponent()

    def _camera_status(self, msg) -> None:
        self.state.camera_resolution_index = int(msg.resolution_index)
