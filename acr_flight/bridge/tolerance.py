"""How close counts as "there", sized from the accuracy each vehicle reports of itself.

The waypoint arrival radius, the altitude tolerance and the geofence margin are the one rule
here, fed by what a vehicle says in GPS_RAW_INT (``telemetry.GpsAccuracy``), never by a setting
of our own simulator: on a real vehicle only the vehicle knows how good its position is.

- One sigma per horizontal axis and vertically: ``h_acc`` / ``v_acc`` (mm, MAVLink 2 extension
  fields) where the vehicle fills them in, else ``eph`` / ``epv`` (DOP x 100) times
  ``gnss.ASSUMED_UERE_M`` (5 m). Both stacks fill ``h_acc`` / ``v_acc`` (docs/autopilots.md 0.7); neither
  estimator sends a figure in metres that the other also sends (ArduPilot's EKF_STATUS_REPORT
  variances are test ratios, ESTIMATOR_STATUS is PX4's alone), so the GPS report it is.
- ``arrival_m`` = ``fence_margin_m`` = ``SIGMAS`` x horizontal and ``altitude_m`` = ``SIGMAS``
  x vertical: 3 sigma keeps a vehicle that is there from reading as elsewhere in all but ~1 % of
  fixes. Floors (``ARRIVAL_FLOOR_M``, ``ALTITUDE_FLOOR_M``): an RTK fix does not make a
  multirotor's position controller settle closer than that. Ceiling: the altitude tolerance is
  at most half the agents' vertical separation, so an agent within it of its own level is nearer
  that level than a neighbour's (3 sigma of a real GPS's v_acc is more: PX4 SIH says 1.78 m).
- Refusals at preflight (``problems``), for figures too poor for the mission: an arrival radius
  over ``MAX_ARRIVAL_FRACTION`` of the move alpha (the MDP's neighbouring waypoints would blur;
  there is no clamp below this, the vehicle is refused instead), or a vertical sigma itself over
  half the vertical separation (a one-sigma error would put it at a neighbour's level). A vehicle
  that reports no accuracy at all is refused too: nothing would size its tolerances.

The tolerances are taken once, at preflight, on the ground, and kept for the mission; they are
recorded per vehicle in summary.json (``tolerances``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from acr_flight.bridge.telemetry import GpsAccuracy
from acr_flight.config import MissionConfig
from acr_flight.gnss import UNKNOWN_DOP, sigma_from_dop_m

#: Tolerances are this many sigma of the reported accuracy.
SIGMAS = 3.0
#: The smallest arrival radius: fix quantisation and a position controller's settling.
ARRIVAL_FLOOR_M = 2.0
#: The smallest altitude tolerance.
ALTITUDE_FLOOR_M = 1.0
#: An arrival radius over this share of the move alpha refuses the vehicle.
MAX_ARRIVAL_FRACTION = 0.25
#: h_acc / v_acc above this (mm) are "unknown" (UINT32_MAX, or a receiver with no solution).
UNKNOWN_ACC_MM = 1_000_000


@dataclass(frozen=True)
class Tolerances:
    """One vehicle's tolerances (metres) and where they came from."""

    arrival_m: float
    altitude_m: float
    fence_margin_m: float
    source: str  # which GPS_RAW_INT fields: "h_acc/v_acc", "eph/epv", or a mix such as "h_acc/epv"
    horizontal_sigma_m: float
    vertical_sigma_m: float

    def record(self) -> dict:
        """summary.json's form, rounded to the centimetre."""
        return {k: round(v, 2) if isinstance(v, float) else v for k, v in asdict(self).items()}


def sigma_m(acc_mm: int, dop_x100: int) -> tuple[float | None, str]:
    """One axis' sigma from a GPS_RAW_INT pair: the accuracy in mm if given, else the DOP times
    ``gnss.ASSUMED_UERE_M``; (None, "none") when neither is known."""
    if 0 < acc_mm < UNKNOWN_ACC_MM:
        return acc_mm / 1000.0, "acc"
    if 0 < dop_x100 < UNKNOWN_DOP:  # 0: unknown too, no DOP is 0
        return sigma_from_dop_m(dop_x100), "dop"
    return None, "none"


def from_report(gps: GpsAccuracy | None, cfg: MissionConfig) -> Tolerances | None:
    """The tolerances a GPS_RAW_INT report gives for the mission ``cfg``; None where there is no
    report, or it gives no accuracy on an axis."""
    if gps is None:
        return None
    h, h_src = sigma_m(gps.h_acc_mm, gps.eph)
    v, v_src = sigma_m(gps.v_acc_mm, gps.epv)
    if h is None or v is None:
        return None
    source = ("h_acc" if h_src == "acc" else "eph") + "/" + ("v_acc" if v_src == "acc" else "epv")
    return Tolerances(
        arrival_m=max(ARRIVAL_FLOOR_M, SIGMAS * h),
        altitude_m=max(ALTITUDE_FLOOR_M, min(SIGMAS * v, altitude_ceiling_m(cfg))),
        fence_margin_m=SIGMAS * h,
        source=source,
        horizontal_sigma_m=h,
        vertical_sigma_m=v,
    )


def vertical_separation_m(cfg: MissionConfig) -> float | None:
    """The smallest gap between two agents' survey altitudes (None with one agent)."""
    alts = sorted(cfg.survey_altitude_of(i) for i in range(cfg.fleet.num_agents))
    gaps = [b - a for a, b in zip(alts, alts[1:])]
    return min(gaps) if gaps else None


def altitude_ceiling_m(cfg: MissionConfig) -> float:
    """The largest altitude tolerance: half the vertical separation (infinite with one agent)."""
    separation = vertical_separation_m(cfg)
    return math.inf if separation is None else separation / 2


def problems(name: str, tol: Tolerances | None, cfg: MissionConfig) -> list[str]:
    """Why a vehicle's reported accuracy is too poor for this mission, one line each (empty: fit)."""
    if tol is None:
        return [f"{name}: reports no position accuracy (GPS_RAW_INT h_acc/v_acc, eph/epv): tolerances unknown"]
    out = []
    alpha = cfg.actions.alpha_m
    if tol.arrival_m > MAX_ARRIVAL_FRACTION * alpha:
        out.append(
            f"{name}: horizontal accuracy {tol.horizontal_sigma_m:.1f} m ({tol.source}) makes an arrival radius of "
            f"{tol.arrival_m:.1f} m, over {MAX_ARRIVAL_FRACTION:g} of the {alpha:g} m move: too poor for this mission"
        )
    separation = vertical_separation_m(cfg)
    if separation is not None and tol.vertical_sigma_m > separation / 2:
        out.append(
            f"{name}: vertical accuracy {tol.vertical_sigma_m:.1f} m ({tol.source}), over half the agents' "
            f"{separation:g} m vertical separation: too poor for this mission"
        )
    return out
