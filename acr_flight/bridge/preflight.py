"""Preflight checks of one agent, the same for the central loop and the onboard agents: what keeps
it on the ground whatever the others do (battery, modes, camera), whether its reported accuracy
is good enough for the mission (``tolerance``), the users' positions known, and its backend's
parameters set before take-off."""

from __future__ import annotations

import logging

from acr_flight.bridge import tolerance
from acr_flight.bridge.actions import move_speed_mps
from acr_flight.bridge.commander import MAX_TRIES, mode_params
from acr_flight.bridge.estimation import UserMap
from acr_flight.bridge.fleet import Fleet
from acr_flight.bridge.vehicle import Vehicle
from acr_flight.bridge.wire import LinkError
from acr_flight.config import MissionConfig
from acr_flight.model import MdpParams

log = logging.getLogger(__name__)

#: Tries (RESEND_S apart) of a parameter the flight backend can do without.
OPTIONAL_PARAM_TRIES = 2


def accuracy_problems(agents: list[Vehicle], cfg: MissionConfig) -> tuple[dict[str, tolerance.Tolerances], list[str]]:
    """Each agent's tolerances from the accuracy it reports, and why any is too poor to fly."""
    tols, problems = {}, []
    for v in agents:
        tol = tolerance.from_report(v.state.gps_accuracy, cfg)
        problems += tolerance.problems(v.name, tol, cfg)
        if tol is not None:
            tols[v.name] = tol
    return tols, problems


def agent_problems(v: Vehicle, require_camera: bool = False) -> list[str]:
    """What keeps one agent on the ground whatever the others do: no battery above the reserve,
    no mode to fly or come home in, no camera where one is required."""
    problems = []
    e = v.cfg.energy
    if v.battery_wh() < 0.01 * (e.battery_wh + e.reserve_wh):  # below 1 %, what battery_remaining resolves
        problems.append(f"{v.name}: no usable battery above the {v.cfg.energy.reserve_wh} Wh reserve")
    for mode in (v.flight.flight_mode, "RTL", "LAND"):
        try:
            mode_params(v.state, mode)
        except LinkError as e:
            problems.append(f"{v.name}: {e}")
    if require_camera and v.camera.component is None:
        problems.append(f"{v.name}: no MAVLink camera answered (CAMERA_INFORMATION), and --require-camera")
    return problems


def say_camera(events, v: Vehicle) -> None:
    """What answered as the agent's camera (or that none did), as a preflight event."""
    events.add("camera", f"camera: {v.camera.describe()}", uav=v.name)


def apply_settings(fleet: Fleet, agents: list[Vehicle], cfg: MissionConfig) -> list[str]:
    """Set each agent's backend parameters (its own return altitude, the speed); returns the
    required ones that would not take."""
    speed = move_speed_mps(cfg)
    requests = []
    for v in agents:
        for name, value, required in v.flight.settings(cfg.survey_altitude_of(v.flight.uav), speed):
            requests.append((v, v.param(name, value, MAX_TRIES if required else OPTIONAL_PARAM_TRIES), required))
    fleet.settle([r for _, r, _ in requests])
    problems = []
    for v, r, required in requests:
        if not r.accepted:
            if required:
                problems.append(f"{v.name}: {r.outcome()}")
            else:
                log.info("%s: %s (optional)", v.name, r.outcome())
    return problems


def users_problems(fleet: Fleet, users: UserMap, p: MdpParams) -> list[str]:
    """The users' positions: the operator's briefing, or the ground station's on the mesh (it briefs
    once per decision step, so one step of waiting, in the vehicles' time, is enough)."""
    n = p.num_users
    if fleet.wait(lambda: len(users.tracks) >= n, "briefing", p.step_s + 5.0, tick_s=1.0, quiet=True):
        return []
    return [
        f"users unknown: {len(users.tracks)} of {n} briefed within {p.step_s + 5:.0f} s: "
        "give --briefing FILE, or a --mesh with a ground station"
    ]
