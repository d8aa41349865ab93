"""Telemetry: the autopilot's messages and the streams that carry them, at rates in sim time.

What is sent unasked is the flavour's (``Flavour.unasked_hz``: PX4 streams everything, ArduPilot
only HEARTBEAT and TIMESYNC); SET_MESSAGE_INTERVAL and REQUEST_DATA_STREAM change the rates per
message. A stream is due at most once per world tick, so a long lockstep advance sends each
stream once (the latest state) instead of flooding the client with every message it would have
sent in real time. Encoders return None where the real stack sends nothing (no position before a
GPS fix on PX4, no home before it is set). STATUSTEXT goes out as each flavour sends it.
"""

from __future__ import annotations

import math

from acr_flight import gnss

from .estimator import EKF_USABLE
from .flavour import Nav, apm, mav

#: PX4 counts a GCS as connected for this long (vehicle s) after its last HEARTBEAT.
GCS_TIMEOUT_S = 3.0
_TEXT_BYTES = 50
#: The smallest accuracy a fixed receiver reports (m): none claims a perfect fix, noise or not.
GPS_ACC_FLOOR_M = 0.3

_SENSORS = (
    mav.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mav.MAV_SYS_STATUS_SENSOR_GPS
    | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mav.MAV_SYS_STATUS_SENSOR_BATTERY
    | mav.MAV_SYS_STATUS_PREARM_CHECK
)
#: Where ArduPilot's SITL GPS puts a vehicle before its fix (deg; measured 37.117, 125.703 for a
#: home at 37.5, 127.0): a position no bridge may take for the vehicle's.
_FIXLESS_OFFSET_DEG = (-0.383, -1.297)


class Streams:
    """Per-message intervals and next due times (sim seconds)."""

    def __init__(self, rates_hz: dict[str, float], defaults_hz: dict[str, float] | None = None):
        """``rates_hz``: what is sent from the start; ``defaults_hz``: the rates an interval of 0
        ("default") restores (those of ``rates_hz`` unless given)."""
        self.default_s = {n: 1.0 / r for n, r in (rates_hz if defaults_hz is None else defaults_hz).items()}
        self.interval_s = {n: 1.0 / r for n, r in rates_hz.items()}
        self.next_s = {n: 0.0 for n in self.interval_s}
        self.soonest_s = 0.0

    def due(self, now_s: float) -> list[str]:
        if now_s < self.soonest_s:
            return []
        out = []
        for name, nxt in self.next_s.items():
            if now_s >= nxt:
                out.append(name)
                nxt += self.interval_s[name]
                self.next_s[name] = nxt if nxt > now_s else now_s + self.interval_s[name]
        self.soonest_s = min(self.next_s.values(), default=math.inf)
        return out

    def set_interval(self, name: str, interval_us: float, now_s: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 off, 0 the default (off if none), else us."""
        interval_s = self.default_s.get(name) if interval_us == 0 else interval_us / 1e6
        if interval_us < 0 or interval_s is None:
            self.interval_s.pop(name, None)
            self.next_s.pop(name, None)
        else:
            self.interval_s[name] = interval_s
            self.next_s[name] = now_s
        self.soonest_s = min(self.next_s.values(), default=math.inf)

    def interval_us(self, name: str) -> int:
        return int(self.interval_s[name] * 1e6) if name in self.interval_s else -1


# ---------------------------------------------------------------- helpers


def reported_position(v) -> tuple[float, float, float]:
    """True position plus GPS noise (sigma from cfg.sim.gps_noise_sigma_m)."""
    x, y, z = v.pos
    sigma = v.world.gps_sigma_m
    if sigma > 0:
        nx, ny, nz = v.world.noise_rng.normal(0.0, sigma, 3)
        return x + nx, y + ny, max(z + nz, 0.0)
    return float(x), float(y), float(z)


def estimated_position(v) -> tuple[float, float, float]:
    """What the estimator believes: the GPS position while there is a fix, else the last one
    (a vehicle that lost its fix reports where it was, stale)."""
    if v.estimator.has_fix(v.now_s) or v.last_fixed_pos is None:
        v.last_fixed_pos = reported_position(v)
    return v.last_fixed_pos


def pack_capacity_mah(v) -> float:
    return v.params[v.flavour.capacity_param]


def battery_used_mah(v) -> float:
    f = v.fleet
    return (f.capacity_wh - f.energy_wh[v.index]) / v.flavour.battery_volts * 1000.0


def battery_remaining_pct(v) -> int:
    """As ArduPilot's analog monitor computes it: mAh used against the capacity parameter."""
    capacity = pack_capacity_mah(v)
    if capacity <= 0:
        return -1
    return int(round(min(max(100.0 * (1.0 - battery_used_mah(v) / capacity), 0.0), 100.0)))


def _heading_cdeg(v) -> int:
    return int(round(math.degrees(v.fleet.yaw[v.index]) * 100)) % 36000


def system_status(v) -> int:
    if v.failed:
        return mav.MAV_STATE_FLIGHT_TERMINATION
    if v.fleet.energy_wh[v.index] < v.world.reserve_wh:
        return mav.MAV_STATE_CRITICAL
    return mav.MAV_STATE_ACTIVE if v.armed else mav.MAV_STATE_STANDBY


def statustext(v, severity: int, text: str) -> None:
    """Send a text as the flavour does: PX4 only to a link that heard a GCS heartbeat lately, with
    its trailing tab and in 50-byte chunks (one id per text); ArduPilot always, one frame."""
    link, f = v.link, v.flavour
    if f.statustext_needs_gcs and (link.gcs_heard_s is None or v.now_s - link.gcs_heard_s > GCS_TIMEOUT_S):
        return
    data = (text + f.text_suffix).encode()
    if len(data) <= _TEXT_BYTES or not f.text_suffix:
        link.send(link.mav.statustext_encode(severity, data[:_TEXT_BYTES], 0, 0))
        return
    v.text_id = v.text_id % 0xFFFF + 1
    for seq, start in enumerate(range(0, len(data), _TEXT_BYTES)):
        link.send(link.mav.statustext_encode(severity, data[start : start + _TEXT_BYTES], v.text_id, seq))


# ---------------------------------------------------------------- encoders


def heartbeat(v):
    base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
    if v.mode.nav is not Nav.HOLD:
        base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED | mav.MAV_MODE_FLAG_AUTO_ENABLED
    if v.armed:
        base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
    return v.link.mav.heartbeat_encode(
        mav.MAV_TYPE_QUADROTOR, v.flavour.autopilot, base, v.mode.custom_mode, system_status(v), 3
    )


def sys_status(v):
    """The pre-arm bit is PX4's own verdict; ArduPilot's reflects STABILIZE's checks and turns
    healthy once home is set, while arming in GUIDED is still refused (as measured)."""
    volts = v.flavour.battery_volts
    amps = v.fleet.power_w[v.index] / volts
    t = v.now_s
    healthy = _SENSORS
    if not v.estimator.has_fix(t):
        healthy &= ~mav.MAV_SYS_STATUS_SENSOR_GPS
    prearm_ok = v.estimator.home_set(t) if v.flavour.prearm_bit_from_home else v.arm_check() is None
    if not prearm_ok:
        healthy &= ~mav.MAV_SYS_STATUS_PREARM_CHECK
    return v.link.mav.sys_status_encode(
        _SENSORS,
        _SENSORS,
        0 if v.failed else healthy,
        200,
        int(volts * 1000),
        int(amps * 100),
        battery_remaining_pct(v),
        0,
        0,
        0,
        0,
        0,
        0,
    )


def battery_status(v):
    """An analog monitor's report: constant voltage, current, mAh and energy (hJ) used, and the
    remaining percentage of the capacity parameter."""
    f, i = v.fleet, v.index
    volts = v.flavour.battery_volts
    used_wh = f.capacity_wh - f.energy_wh[i]
    power = f.power_w[i]
    remaining_s = int(f.energy_wh[i] * 3600 / power) if power > 0 else 0
    return v.link.mav.battery_status_encode(
        0,
        mav.MAV_BATTERY_FUNCTION_ALL,
        mav.MAV_BATTERY_TYPE_LIPO,
        32767,
        [int(volts * 1000)] + [65535] * 9,
        int(power / volts * 100),
        int(battery_used_mah(v)),
        int(used_wh * 36),
        battery_remaining_pct(v),
        remaining_s,
        mav.MAV_BATTERY_CHARGE_STATE_FAILED if v.failed else mav.MAV_BATTERY_CHARGE_STATE_OK,
    )


def global_position_int(v):
    """PX4 sends none without a fix; ArduPilot sends zeros until its EKF has an origin. Then the
    estimate (stale once the fix is lost)."""
    t, est, zeros = v.now_s, v.estimator, v.flavour.zero_position_until_home
    if not (est.home_set(t) if zeros else est.has_fix(t)):
        return (
            v.link.mav.global_position_int_encode(v.boot_ms(), 0, 0, 0, 0, 0, 0, 0, _heading_cdeg(v)) if zeros else None
        )
    x, y, z = estimated_position(v)
    lat, lon = v.lat_lon_e7(x, y)
    vx_e, vy_n, vz_u = v.fleet.vel[v.index]
    return v.link.mav.global_position_int_encode(
        v.boot_ms(),
        lat,
        lon,
        int((v.home_amsl_m + z) * 1000),
        int(z * 1000),
        int(vy_n * 100),
        int(vx_e * 100),
        int(-vz_u * 100),
        _heading_cdeg(v),
    )


def local_position_ned(v):
    if not v.estimator.home_set(v.now_s):
        return None
    x, y, z = estimated_position(v)
    vx_e, vy_n, vz_u = v.fleet.vel[v.index]
    hx, hy = v.home
    return v.link.mav.local_position_ned_encode(v.boot_ms(), y - hy, x - hx, -z, vy_n, vx_e, -vz_u)


def attitude(v):
    f, i = v.fleet, v.index
    # Small-angle tilt from the horizontal velocity: enough for a ground station's horizon.
    yaw = f.yaw[i]
    vn, ve = f.vel[i, 1], f.vel[i, 0]
    fwd = vn * math.cos(yaw) + ve * math.sin(yaw)
    side = -vn * math.sin(yaw) + ve * math.cos(yaw)
    return v.link.mav.attitude_encode(v.boot_ms(), 0.02 * side, -0.02 * fwd, float(yaw), 0.0, 0.0, 0.0)


def extended_sys_state(v):
    return v.link.mav.extended_sys_state_encode(mav.MAV_VTOL_STATE_UNDEFINED, v.landed_state())


def home_position(v):
    if not v.estimator.home_set(v.now_s):
        return None
    lat, lon = v.lat_lon_e7(*v.home)
    return v.link.mav.home_position_encode(
        lat,
        lon,
        int(v.home_amsl_m * 1000),
        0.0,
        0.0,
        0.0,
        [1.0, 0.0, 0.0, 0.0],
        0.0,
        0.0,
        0.0,
        int(v.clock_s * 1e6),
    )


def gps_global_origin(v):
    if not v.estimator.home_set(v.now_s):
        return None
    lat, lon = v.lat_lon_e7(*v.home)
    return v.link.mav.gps_global_origin_encode(lat, lon, int(v.home_amsl_m * 1000), int(v.clock_s * 1e6))


def gps_raw_int(v):
    """Fixed: the flavour's fix type, and its accuracy as the noise it adds: h_acc = v_acc = the
    GPS sigma (at least ``GPS_ACC_FLOOR_M``), eph = epv the DOP that ``acr_flight.gnss`` reads
    back as the same sigma (docs/autopilots.md 0.7). Before: nothing usable (ArduPilot's SITL
    reports fix_type 1 with a few satellites and a wrong position once the receiver answers)."""
    t, est = v.now_s, v.estimator
    x, y, z = reported_position(v)
    lat, lon = v.lat_lon_e7(x, y)
    alt_mm = int((v.home_amsl_m + z) * 1000)
    speed = math.hypot(*v.fleet.vel[v.index, :2])
    cog = int(round(math.degrees(math.atan2(v.fleet.vel[v.index, 0], v.fleet.vel[v.index, 1])) * 100)) % 36000
    sigma = max(v.world.gps_sigma_m, GPS_ACC_FLOOR_M)
    acc_mm, dop = int(round(sigma * 1000)), gnss.dop_from_sigma(sigma)
    if est.has_fix(t):
        fix, satellites = v.flavour.gps_fix_type, 10
    elif est.gps_detected(t) and v.flavour.fixless_gps_position and est.fix_lost_s is None:
        fix, satellites, acc_mm, dop = mav.GPS_FIX_TYPE_NO_FIX, 3, 99_999, gnss.UNKNOWN_DOP
        lat += int(_FIXLESS_OFFSET_DEG[0] * 1e7)
        lon += int(_FIXLESS_OFFSET_DEG[1] * 1e7)
    else:
        fix, satellites, lat, lon, alt_mm, acc_mm = mav.GPS_FIX_TYPE_NO_FIX, 0, 0, 0, 0, 99_999
        dop = gnss.UNKNOWN_DOP
        if not est.gps_detected(t):
            fix = mav.GPS_FIX_TYPE_NO_GPS
    return v.link.mav.gps_raw_int_encode(
        int(v.clock_s * 1e6),
        fix,
        lat,
        lon,
        alt_mm,
        dop,
        dop,
        int(speed * 100),
        cog,
        satellites,
        alt_mm,
        acc_mm,
        acc_mm,
        100,
        0,
        0,
    )


def ekf_status_report(v):
    """ArduPilot's EKF3: uninitialised, then holding a constant position, then usable (0x33f)."""
    flags = v.estimator.ekf_flags(v.now_s)
    var = 0.05 if flags == EKF_USABLE else 0.9
    return apm.MAVLink_ekf_status_report_message(flags, var, var, var, 0.02, 0.02, 0.0)


def system_time(v):
    return v.link.mav.system_time_encode(v.world.epoch_us + int(v.now_s * 1e6), v.boot_ms())


def timesync(v):
    """ArduPilot asks the ground station for its clock every 10 s (ts1: its own, in ns)."""
    return v.link.mav.timesync_encode(0, int(v.clock_s * 1e9))


def vfr_hud(v):
    f, i = v.fleet, v.index
    speed = float(math.hypot(*f.vel[i, :2]))
    throttle = int(100 * f.power_w[i] / max(f.p.cruise_power_w, 1.0))
    return v.link.mav.vfr_hud_encode(
        speed, speed, _heading_cdeg(v) // 100, throttle, float(v.home_amsl_m + f.pos[i, 2]), float(f.vel[i, 2])
    )


def acr_sim_time(v):
    """The world's (lockstep) clock."""
    return v.link.mav.acr_sim_time_encode(v.world.now_us)


def mission_current(v):
    return v.mission.current_message(v)


def autopilot_version(v):
    return v.link.mav.autopilot_version_encode(
        _CAPABILITIES, (1 << 24) | (15 << 16), 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x1209, 0x5741, 1000 + v.sysid
    )


_CAPABILITIES = (
    mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)

ENCODERS = {
    "HEARTBEAT": heartbeat,
    "SYS_STATUS": sys_status,
    "BATTERY_STATUS": battery_status,
    "GLOBAL_POSITION_INT": global_position_int,
    "LOCAL_POSITION_NED": local_position_ned,
    "ATTITUDE": attitude,
    "EXTENDED_SYS_STATE": extended_sys_state,
    "HOME_POSITION": home_position,
    "GPS_GLOBAL_ORIGIN": gps_global_origin,
    "GPS_RAW_INT": gps_raw_int,
    "EKF_STATUS_REPORT": ekf_status_report,
    "SYSTEM_TIME": system_time,
    "TIMESYNC": timesync,
    "VFR_HUD": vfr_hud,
    "MISSION_CURRENT": mission_current,
    "AUTOPILOT_VERSION": autopilot_version,
    "ACR_SIM_TIME": acr_sim_time,
}


def emit(v, names) -> None:
    for name in names:
        out = ENCODERS[name](v)
        if out is not None:
            v.link.send(out)
