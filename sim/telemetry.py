"""Telemetry streams: what each vehicle sends unasked, at rates in sim time.

Rates are per message name and follow SET_MESSAGE_INTERVAL. A stream is due at most once per
world tick, so a long lockstep advance sends each stream once (the latest state) instead of
flooding the client with every message it would have sent in real time.
"""

from __future__ import annotations

import math

from acr_sim import camera
from acr_sim.flavour import Nav, mav

#: Default stream rates, Hz (PX4-like; positions at 10 Hz).
DEFAULT_RATES_HZ = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "BATTERY_STATUS": 1.0,
    "GLOBAL_POSITION_INT": 10.0,
    "LOCAL_POSITION_NED": 10.0,
    "ATTITUDE": 10.0,
    "EXTENDED_SYS_STATE": 1.0,
    "HOME_POSITION": 0.5,
    "GPS_RAW_INT": 1.0,
    "SYSTEM_TIME": 1.0,
    "VFR_HUD": 1.0,
    "MISSION_CURRENT": 1.0,
    "ACR_CAMERA_STATUS": 1.0,
    "ACR_USER_DETECTION": 1.0,
}

_SENSORS = (
    mav.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mav.MAV_SYS_STATUS_SENSOR_GPS
    | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mav.MAV_SYS_STATUS_SENSOR_BATTERY
)
#: A 4S lithium pack: 16.8 V full, 13.2 V empty, linear in state of charge.
_CELLS, _V_FULL, _V_EMPTY = 4, 4.2, 3.3


class Streams:
    """Per-message intervals and next due times (sim seconds)."""

    def __init__(self, rates_hz: dict[str, float]):
        self.default_s = {n: 1.0 / r for n, r in rates_hz.items()}
        self.interval_s = dict(self.default_s)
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

    def set_interval(self, name: str, interval_us: float, now_s: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 off, 0 default, else microseconds."""
        if name not in ENCODERS:
            return False
        if interval_us < 0:
            self.interval_s.pop(name, None)
            self.next_s.pop(name, None)
        else:
            dflt = self.default_s.get(name, 1.0)
            self.interval_s[name] = dflt if interval_us == 0 else interval_us / 1e6
            self.next_s[name] = now_s
        self.soonest_s = min(self.next_s.values(), default=math.inf)
        return True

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


def battery_fraction(v) -> float:
    f = v.fleet
    return float(f.energy_wh[v.index] / f.capacity_wh)


def _volts(v) -> float:
    return _CELLS * (_V_EMPTY + (_V_FULL - _V_EMPTY) * battery_fraction(v))


def _heading_cdeg(v) -> int:
    return int(round(math.degrees(v.fleet.yaw[v.index]) * 100)) % 36000


def system_status(v) -> int:
    if v.failed:
        return mav.MAV_STATE_FLIGHT_TERMINATION
    if v.fleet.energy_wh[v.index] < v.world.reserve_wh:
        return mav.MAV_STATE_CRITICAL
    return mav.MAV_STATE_ACTIVE if v.armed else mav.MAV_STATE_STANDBY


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
    volts = _volts(v)
    amps = v.fleet.power_w[v.index] / volts
    return v.link.mav.sys_status_encode(
        _SENSORS,
        _SENSORS,
        0 if v.failed else _SENSORS,
        200,
        int(volts * 1000),
        int(amps * 100),
        int(round(battery_fraction(v) * 100)),
        0,
        0,
        0,
        0,
        0,
        0,
    )


def battery_status(v):
    f, i = v.fleet, v.index
    volts = _volts(v)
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
        int(used_wh / volts * 1000),
        int(used_wh * 36),
        int(round(battery_fraction(v) * 100)),
        remaining_s,
        mav.MAV_BATTERY_CHARGE_STATE_FAILED if v.failed else mav.MAV_BATTERY_CHARGE_STATE_OK,
    )


def global_position_int(v):
    x, y, z = reported_position(v)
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
    x, y, z = reported_position(v)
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
        int(v.now_s * 1e6),
    )


def gps_raw_int(v):
    x, y, z = reported_position(v)
    lat, lon = v.lat_lon_e7(x, y)
    speed = math.hypot(*v.fleet.vel[v.index, :2])
    cog = int(round(math.degrees(math.atan2(v.fleet.vel[v.index, 0], v.fleet.vel[v.index, 1])) * 100)) % 36000
    acc_mm = int(max(v.world.gps_sigma_m, 0.3) * 1000)
    fix, satellites = (mav.GPS_FIX_TYPE_3D_FIX, 14) if v.gps_fix else (mav.GPS_FIX_TYPE_NO_FIX, 0)
    return v.link.mav.gps_raw_int_encode(
        int(v.now_s * 1e6),
        fix,
        lat,
        lon,
        int((v.home_amsl_m + z) * 1000),
        80,
        120,
        int(speed * 100),
        cog,
        satellites,
        int((v.home_amsl_m + z) * 1000),
        acc_mm,
        acc_mm,
        100,
        0,
        0,
    )


def system_time(v):
    return v.link.mav.system_time_encode(v.world.epoch_us + int(v.now_s * 1e6), v.boot_ms())


def vfr_hud(v):
    f, i = v.fleet, v.index
    speed = float(math.hypot(*f.vel[i, :2]))
    throttle = int(100 * f.power_w[i] / max(f.p.cruise_power_w, 1.0))
    return v.link.mav.vfr_hud_encode(
        speed, speed, _heading_cdeg(v) // 100, throttle, float(v.home_amsl_m + f.pos[i, 2]), float(f.vel[i, 2])
    )


def mission_current(v):
    return v.mission.current_message(v)


ENCODERS = {
    "HEARTBEAT": heartbeat,
    "SYS_STATUS": sys_status,
    "BATTERY_STATUS": battery_status,
    "GLOBAL_POSITION_INT": global_position_int,
    "LOCAL_POSITION_NED": local_position_ned,
    "ATTITUDE": attitude,
    "EXTENDED_SYS_STATE": extended_sys_state,
    "HOME_POSITION": home_position,
    "GPS_RAW_INT": gps_raw_int,
    "SYSTEM_TIME": system_time,
    "VFR_HUD": vfr_hud,
    "MISSION_CURRENT": mission_current,
    "ACR_CAMERA_STATUS": camera.status,
    "ACR_USER_DETECTION": camera.detections,
}

#: MAVLink message id -> stream name, for SET_MESSAGE_INTERVAL and REQUEST_MESSAGE.
BY_ID = {getattr(mav, "MAVLINK_MSG_ID_" + name): name for name in ENCODERS}


def emit(v, names) -> None:
    for name in names:
        out = ENCODERS[name](v)
        for msg in out if isinstance(out, list) else (out,):
            v.link.send(msg)
