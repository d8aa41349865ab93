"""The surveillance camera as a MAVLink camera component of the vehicle.

Discovery waits for CAMERA_INFORMATION itself, never for the ACK of the request: ArduPilot ACKs
MAV_CMD_REQUEST_MESSAGE(CAMERA_INFORMATION) and sends nothing when it has no camera, PX4 denies
it (docs/autopilots.md 2.5, 3.8). A camera found is commanded at its component id, and a result other than
ACCEPTED keeps the resolution where it was. Without a camera the resolution the policy chose is
kept as the commanded payload state (the MDP cannot see it otherwise), and the summary says so.

Resolution <-> MAV_CMD_SET_CAMERA_ZOOM (the simulator's camera documents the same mapping):
ZOOM_TYPE_RANGE, param2 = 100 * index / (number of resolutions - 1).
"""

from __future__ import annotations

from acr_flight.bridge.commander import Commander, Pending
from acr_flight.bridge.telemetry import VehicleState
from acr_flight.bridge.wire import mav


class Camera:
    def __init__(self, commander: Commander, state: VehicleState, num_resolutions: int):
        self.commander, self.state, self.levels = commander, state, num_resolutions
        self.commanded_index = 0  # the payload state the bridge asked for (the mission starts at 720p)
        self.discovery: Pending | None = None
        self._zoom: tuple[Pending, int] | None = None  # the zoom on its way, and the index it asks for

    @property
    def component(self) -> int | None:
        return self.state.camera_compid

    def discover(self) -> Pending:
        """Ask every component of the vehicle for CAMERA_INFORMATION; ``component`` is set when one sends it."""
        self.discovery = self.commander.command_long(
            mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_CAMERA_INFORMATION, component=0, what="camera discovery"
        )
        return self.discovery

    def request_status(self) -> list[Pending]:
        """The camera's resolution report at 1 Hz (the project's ACR_CAMERA_STATUS, from the camera)."""
        if self.component is None:
            return []
        return [
            self.commander.command_long(
                mav.MAV_CMD_SET_MESSAGE_INTERVAL,
                msg_id,
                1e6,
                component=self.component,
                what=f"camera stream {msg_id}",
            )
            for msg_id in (mav.MAVLINK_MSG_ID_ACR_CAMERA_STATUS, mav.MAVLINK_MSG_ID_ACR_USER_DETECTION)
        ]

    def set_resolution(self, index: int) -> Pending | None:
        """Command resolution ``index``; None (nothing sent) without a camera, where the commanded
        state is all there is."""
        if self.component is None:
            self.commanded_index = index
            return None
        pct = 100.0 * index / max(self.levels - 1, 1)
        pending = self.commander.command_long(
            mav.MAV_CMD_SET_CAMERA_ZOOM,
            mav.ZOOM_TYPE_RANGE,
            pct,
            component=self.component,
            what=f"camera to {pct:.0f} %",
        )
        self._zoom = (pending, index)
        return pending

    def settle(self) -> str | None:
        """Take the last zoom's answer once it came: ACCEPTED moves the commanded state; anything
        else leaves it and is returned as the refusal to report."""
        if self._zoom is None or not self._zoom[0].done:
            return None
        pending, index = self._zoom
        self._zoom = None
        if pending.accepted:
            self.commanded_index = index
            return None
        return pending.outcome()

    @property
    def resolution_index(self) -> int:
        """What the MDP observes: the camera's own report where it sends one, else the commanded state."""
        if self.component is not None and self.state.camera_resolution_index is not None:
            return self.state.camera_resolution_index
        return self.commanded_index

    def describe(self) -> str:
        if self.component is None:
            return "none found (CAMERA_INFORMATION never came): resolution is the commanded payload state"
        return f"MAVLink camera, component {self.component}"
