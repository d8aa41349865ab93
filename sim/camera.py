"""The surveillance camera: resolution, coverage and user detections (MAVLink camera protocol).

Mapping (documented for ground stations): the camera's resolutions are the mission's list
Q = [720, 1080, 2160] p; R(q) = R_0 sqrt(q_0 / q) is the ground coverage radius.
- MAV_CMD_SET_CAMERA_ZOOM, ZOOM_TYPE_STEP: param2 > 0 one step up (higher resolution,
  narrower footprint), < 0 one step down; ZOOM_TYPE_RANGE: param2 in percent, index =
  round(pct / 100 * (len(Q) - 1)), so 0 % = 720p, 50 % = 1080p, 100 % = 2160p.
- The parameter ACR_CAM_RES holds the resolution in p; setting it to a value of Q switches.
- CAMERA_SETTINGS.zoomLevel and VIDEO_STREAM_INFORMATION.resolution_v report the same.
Every change sends ACR_CAMERA_STATUS at once, and it repeats at 1 Hz.
"""

from __future__ import annotations

import math

import numpy as np

from acr_sim.flavour import mav

_CAM_FLAGS = (
    mav.CAMERA_CAP_FLAGS_CAPTURE_VIDEO | mav.CAMERA_CAP_FLAGS_HAS_BASIC_ZOOM | mav.CAMERA_CAP_FLAGS_HAS_VIDEO_STREAM
)


def resolutions(v) -> np.ndarray:
    return v.fleet.p.resolutions_p


def index(v) -> int:
    return int(v.fleet.res_idx[v.index])


def radius_m(v) -> float:
    if v.world.is_non_agent(v):
        return float(v.fleet.p.non_agent_radius_m)
    return float(v.fleet.p.coverage_radius_m[index(v)])


def set_index(v, idx: int) -> int:
    """Switch resolution; non-agent UAVs keep their fixed camera."""
    if v.failed or v.world.is_non_agent(v) or not 0 <= idx < len(resolutions(v)):
        return mav.MAV_RESULT_DENIED
    if idx != index(v):
        v.fleet.res_idx[v.index] = idx
        v.params.values["ACR_CAM_RES"] = float(resolutions(v)[idx])
        v.events.append(f"camera {int(resolutions(v)[idx])}p")
        v.link.send(status(v))
    return mav.MAV_RESULT_ACCEPTED


def set_resolution_p(v, q: float) -> bool:
    hits = np.flatnonzero(resolutions(v) == q)
    return bool(hits.size) and set_index(v, int(hits[0])) == mav.MAV_RESULT_ACCEPTED


def zoom(v, zoom_type: int, value: float) -> int:
    levels = len(resolutions(v))
    if zoom_type == mav.ZOOM_TYPE_STEP:
        step = 1 if value > 0 else -1 if value < 0 else 0
        return set_index(v, min(max(index(v) + step, 0), levels - 1))
    if zoom_type == mav.ZOOM_TYPE_RANGE and 0 <= value <= 100:
        return set_index(v, int(round(value / 100 * (levels - 1))))
    return mav.MAV_RESULT_UNSUPPORTED


def zoom_pct(v) -> float:
    levels = len(resolutions(v))
    return 100.0 * index(v) / (levels - 1) if levels > 1 else 0.0


def _q(v) -> int:
    if v.world.is_non_agent(v):
        return int(v.fleet.p.non_agent_resolution_p)
    return int(resolutions(v)[index(v)])


def status(v):
    return v.link.mav.acr_camera_status_encode(v.boot_ms(), radius_m(v), _q(v), index(v))


def information(v):
    q = int(resolutions(v)[-1])
    return v.link.mav.camera_information_encode(
        v.boot_ms(),
        list(b"ACR".ljust(32, b"\0")),
        list(b"SurveyCam".ljust(32, b"\0")),
        1,
        4.5,
        6.17,
        4.55,
        q * 16 // 9,
        q,
        0,
        _CAM_FLAGS,
        0,
        b"",
    )


def settings(v):
    return v.link.mav.camera_settings_encode(v.boot_ms(), mav.CAMERA_MODE_VIDEO, zoom_pct(v), math.nan)


def video_stream_information(v):
    q = _q(v)
    return v.link.mav.video_stream_information_encode(
        1,
        1,
        mav.VIDEO_STREAM_TYPE_RTSP,
        mav.VIDEO_STREAM_STATUS_FLAGS_RUNNING,
        30.0,
        q * 16 // 9,
        q,
        8_000_000,
        0,
        70,
        b"survey",
        b"",
    )


def detections(v) -> list:
    """ACR_USER_DETECTION for every user inside the coverage circle (airborne, healthy only)."""
    w = v.world
    if v.failed or not v.airborne:
        return []
    d = np.hypot(w.users_xy[:, 0] - v.pos[0], w.users_xy[:, 1] - v.pos[1])
    seen = np.flatnonzero(d <= radius_m(v))
    xy = w.users_xy[seen]
    if w.detection_sigma_m > 0 and seen.size:
        xy = xy + w.noise_rng.normal(0.0, w.detection_sigma_m, xy.shape)
    t = v.boot_ms()
    out = []
    for uid, (x, y) in zip(seen, xy):
        lat, lon = v.lat_lon_e7(x, y)
        out.append(v.link.mav.acr_user_detection_encode(t, float(x), float(y), lat, lon, int(uid), seen.size))
    return out
