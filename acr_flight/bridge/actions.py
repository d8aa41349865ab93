"""One agent's action on the wire, the same for the central loop and the onboard agents: the
MDP's move or camera step (``model.apply_actions``, the env's own code) turned into a setpoint at
the agent's own survey altitude or a camera command, and the MDP's positions read back from where
the vehicles report (``on_waypoints``)."""

from __future__ import annotations

import numpy as np

from acr_flight import model
from acr_flight.bridge.commander import Pending
from acr_flight.bridge.vehicle import Vehicle
from acr_flight.config import MissionConfig

#: Moves fly this much above the cruise speed, so that one, with its acceleration and braking,
#: ends inside its decision step (alpha is exactly one minute at cruise). The power model is
#: flat above cruise, so the energy of a step is unchanged.
MOVE_SPEED_FACTOR = 1.1


def on_waypoints(measured_xy: np.ndarray, waypoint_xy: np.ndarray | None, arrival_m) -> np.ndarray:
    """The MDP's positions are the waypoints of its moves: an agent reported within its arrival
    radius (``arrival_m``: one, or one per agent; ``tolerance.Tolerances``) of its waypoint is
    placed on it, so fix quantisation and noise neither accumulate from step to step nor break
    the MDP's exact ties; one that is farther (blown off, failing) is placed where it reports."""
    if waypoint_xy is None:
        return measured_xy
    on = np.linalg.norm(measured_xy - waypoint_xy, axis=-1) < np.asarray(arrival_m)
    return np.where(on[..., None], waypoint_xy, measured_xy)


def move_speed_mps(cfg: MissionConfig) -> float:
    """The speed every move, return and hold is flown at (``MOVE_SPEED_FACTOR`` above cruise)."""
    return MOVE_SPEED_FACTOR * cfg.fleet.cruise_speed_mps


def plan_action(p: model.MdpParams, xy: np.ndarray, res_idx: int, action: int) -> tuple[np.ndarray, int, float]:
    """An agent's action as the MDP has it (``model.apply_actions``): its new waypoint, resolution
    index and the distance it flies."""
    target, new_res, flown = model.apply_actions(
        p, np.asarray(xy)[None, None], np.array([[res_idx]]), np.array([[True]]), np.array([[action]])
    )
    return target[0, 0], int(new_res[0, 0]), float(flown[0, 0])


def command_action(
    p: model.MdpParams, cfg: MissionConfig, v: Vehicle, index: int, xy: np.ndarray, res_idx: int, action: int
) -> tuple[np.ndarray, int, float, Pending | None]:
    """Send one agent's action: a move at its own survey altitude, or a camera resolution. Returns
    ``plan_action``'s figures and the command on its way (None: nothing needed an answer)."""
    target, new_res, flown = plan_action(p, xy, res_idx, action)
    pending = None
    if action >= 8:
        if new_res != res_idx:
            pending = v.camera.set_resolution(new_res)
    else:
        speed = move_speed_mps(cfg)
        pending = v.flight.goto(*target, cfg.survey_altitude_of(index), speed)
    return target, new_res, flown, pending


def say_settled(v: Vehicle, pending: Pending | None, events, step: int) -> bool:
    """Once the fleet has settled ``pending`` (an agent's action on the wire): a camera that refused
    the resolution, or a command that went unanswered or was refused, as an event (one withheld from
    a vehicle the pilot in command has is neither); True where the camera refused."""
    refusal = v.camera.settle()
    if refusal is not None:
        events.add("camera", f"camera refused: {refusal}: resolution unchanged", step, v.name)
        return True
    if pending is not None and not pending.accepted and pending.withheld is None:
        events.add("command", f"command dropped ({pending.outcome()})", step, v.name)
    return False


def home_on_reserve(v: Vehicle, events, step: int, fleet) -> None:
    """An agent whose usable energy is spent (the env's drop-out) flies home on its reserve (RTL, at
    its own return altitude) and leaves the CommNet; the caller marks it returning."""
    events.add("battery", "battery at reserve: RTL, masked", step, v.name)
    rtl = v.flight.rtl()
    if fleet.settle([rtl]):
        events.add("command", f"RTL not acknowledged ({rtl.outcome()})", step, v.name)
