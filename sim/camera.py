"""The surveillance camera: a MAVLink camera component of its own (MAV_COMP_ID_CAMERA = 100) on the
vehicle's link and system id, as real cameras are; the autopilot does not handle camera commands.

It sends its own HEARTBEAT (MAV_TYPE_CAMERA), answers REQUEST_MESSAGE for CAMERA_INFORMATION,
CAMERA_SETTINGS and VIDEO_STREAM_INFORMATION, and streams ACR_CAMERA_STATUS (resolution and
coverage radius) and ACR_USER_DETECTION (users inside its footprint): unasked in the PX4 world,
only once asked (SET_MESSAGE_INTERVAL to component 100) in the ArduPilot world. Every change of
resolution also sends ACR_CAMERA_STATUS at once.

Mapping (documented for ground stations): the camera's resolutions are the mission's list
Q = [720, 1080, 2160] p; R(q) = R_0 sqrt(q_0 / q) is the ground coverage radius.
- MAV_CMD_SET_CAMERA_ZOOM, ZOOM_TYPE_STEP: param2 > 0 one step up (higher resolution,
  narrower footprint), < 0 one step down; ZOOM_TYPE_RANGE: param2 in percent, index =
  round(pct / 100 * (len(Q) - 1)), so 0 % = 720p, 50 % = 1080p, 100 % = 2160p.
- Its parameter ACR_CAM_RES holds the resolution in p; setting it to a value of Q switches.
- CAMERA_SETTINGS.zoomLevel and VIDEO_STREAM_INFORMATION.resolution_v report the same.
"""

from __future__ import annotations

import math

import numpy as np

from .commands import Cmd
from .flavour import mav
from .params import Params
from .telemetry import Streams

COMPID = mav.MAV_COMP_ID_CAMERA
_CAM_FLAGS = (
    mav.CAMERA_CAP_FLAGS_CAPTURE_VIDEO | mav.CAMERA_CAP_FLAGS_HAS_BASIC_ZOOM | mav.CAMERA_CAP_FLAGS_HAS_VIDEO_STREAM
)
_STREAM_HZ = {"ACR_CAMERA_STATUS": 1.0, "ACR_USER_DETECTION": 1.0}


class Camera:
    def __init__(self, v, streams_unasked: bool):
        self.v = v
        self.enc = v.link.encoder(COMPID)
        everything = {"HEARTBEAT": 1.0} | _STREAM_HZ
        self.streams = Streams(everything if streams_unasked else {"HEARTBEAT": 1.0}, defaults_hz=everything)
        self.params = Params({"ACR_CAM_RES": float(self.resolutions[self.index])}, on_set=self._param_set)
        self._encoders = {
            "HEARTBEAT": self.heartbeat,
            "ACR_CAMERA_STATUS": self.status,
            "ACR_USER_DETECTION": self.detections,
        }
        self._requestable = {
            mav.MAVLINK_MSG_ID_CAMERA_INFORMATION: self.information,
            mav.MAVLINK_MSG_ID_CAMERA_SETTINGS: self.settings,
            mav.MAVLINK_MSG_ID_VIDEO_STREAM_INFORMATION: self.video_stream_information,
            mav.MAVLINK_MSG_ID_ACR_CAMERA_STATUS: self.status,
        }
        self._stream_ids = {getattr(mav, "MAVLINK_MSG_ID_" + name): name for name in self._encoders}

    # ------------------------------------------------------------ state

    @property
    def resolutions(self) -> np.ndarray:
        return self.v.fleet.p.resolutions_p

    @property
    def index(self) -> int:
        return int(self.v.fleet.res_idx[self.v.index])

    @property
    def non_agent(self) -> bool:
        return self.v.world.is_non_agent(self.v)

    def radius_m(self) -> float:
        p = self.v.fleet.p
        return float(p.non_agent_radius_m if self.non_agent else p.coverage_radius_m[self.index])

    def resolution_p(self) -> int:
        p = self.v.fleet.p
        return int(p.non_agent_resolution_p if self.non_agent else self.resolutions[self.index])

    def set_index(self, idx: int) -> int:
        """Switch resolution; non-agent UAVs keep their fixed camera."""
        v = self.v
        if v.failed or self.non_agent or not 0 <= idx < len(self.resolutions):
            return mav.MAV_RESULT_DENIED
        if idx != self.index:
            v.fleet.res_idx[v.index] = idx
            self.params.values["ACR_CAM_RES"] = float(self.resolutions[idx])
            v.events.append(f"camera {int(self.resolutions[idx])}p")
            self.send(self.status())
        return mav.MAV_RESULT_ACCEPTED

    def zoom(self, zoom_type: int, value: float) -> int:
        levels = len(self.resolutions)
        if zoom_type == mav.ZOOM_TYPE_STEP:
            step = 1 if value > 0 else -1 if value < 0 else 0
            return self.set_index(min(max(self.index + step, 0), levels - 1))
        if zoom_type == mav.ZOOM_TYPE_RANGE and 0 <= value <= 100:
            return self.set_index(int(round(value / 100 * (levels - 1))))
        return mav.MAV_RESULT_UNSUPPORTED

    def zoom_pct(self) -> float:
        levels = len(self.resolutions)
        return 100.0 * self.index / (levels - 1) if levels > 1 else 0.0

    def _param_set(self, name: str, value: float) -> None:
        """ACR_CAM_RES: a resolution of the list switches; any other value is refused (unchanged)."""
        hits = np.flatnonzero(self.resolutions == value)
        if hits.size:
            self.set_index(int(hits[0]))

    # ------------------------------------------------------------ wire

    def send(self, msg) -> None:
        self.v.link.send(msg, self.enc)

    def emit_due(self, now_s: float) -> None:
        for name in self.streams.due(now_s):
            out = self._encoders[name]()
            for msg in out if isinstance(out, list) else (out,):
                self.send(msg)

    def handle(self, msg) -> None:
        """Messages the world routed to component 100 (or broadcast to the vehicle's components)."""
        if getattr(msg, "target_system", 0) not in (0, self.v.sysid):
            return
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            c = Cmd(msg)
            result = self._command(c)
            self.send(self.enc.command_ack_encode(c.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        elif kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            self.params.handle(msg, self.send, self.enc)

    def _command(self, c: Cmd) -> int:
        cmd, p = c.command, c.p
        if cmd == mav.MAV_CMD_SET_CAMERA_ZOOM:
            return self.zoom(int(p[0]) if math.isfinite(p[0]) else -1, p[1])
        if cmd == mav.MAV_CMD_REQUEST_CAMERA_INFORMATION:
            return self._request(mav.MAVLINK_MSG_ID_CAMERA_INFORMATION)
        if cmd == mav.MAV_CMD_REQUEST_CAMERA_SETTINGS:
            return self._request(mav.MAVLINK_MSG_ID_CAMERA_SETTINGS)
        if cmd == mav.MAV_CMD_REQUEST_MESSAGE and math.isfinite(p[0]):
            return self._request(int(p[0]))
        if cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL and math.isfinite(p[0]):
            name = self._stream_ids.get(int(p[0]))
            if name is None:
                return mav.MAV_RESULT_DENIED
            self.streams.set_interval(name, p[1], self.v.now_s)
            return mav.MAV_RESULT_ACCEPTED
        return mav.MAV_RESULT_UNSUPPORTED

    def _request(self, msg_id: int) -> int:
        encode = self._requestable.get(msg_id)
        if encode is None:
            return mav.MAV_RESULT_DENIED
        self.send(encode())
        return mav.MAV_RESULT_ACCEPTED

    # ------------------------------------------------------------ messages

    def heartbeat(self):
        return self.enc.heartbeat_encode(mav.MAV_TYPE_CAMERA, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE, 3)

    def status(self):
        return self.enc.acr_camera_status_encode(self.v.boot_ms(), self.radius_m(), self.resolution_p(), self.index)

    def information(self):
        q = int(self.resolutions[-1])
        return self.enc.camera_information_encode(
            self.v.boot_ms(),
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

    def settings(self):
        return self.enc.camera_settings_encode(self.v.boot_ms(), mav.CAMERA_MODE_VIDEO, self.zoom_pct(), math.nan)

    def video_stream_information(self):
        q = self.resolution_p()
        return self.enc.video_stream_information_encode(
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

    def detections(self) -> list:
        """ACR_USER_DETECTION for every user inside the coverage circle (airborne, healthy only)."""
        v, w = self.v, self.v.world
        if v.failed or not v.airborne:
            return []
        d = np.hypot(w.users_xy[:, 0] - v.pos[0], w.users_xy[:, 1] - v.pos[1])
        seen = np.flatnonzero(d <= self.radius_m())
        xy = w.users_xy[seen]
        if w.detection_sigma_m > 0 and seen.size:
            xy = xy + w.noise_rng.normal(0.0, w.detection_sigma_m, xy.shape)
        t = v.boot_ms()
        out = []
        for uid, (x, y) in zip(seen, xy):
            lat, lon = v.lat_lon_e7(x, y)
            out.append(self.enc.acr_user_detection_encode(t, float(x), float(y), lat, lon, int(uid), seen.size))
        return out
