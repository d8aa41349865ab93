"""The tolerance rule (``bridge.tolerance``): from a vehicle's own accuracy report to its arrival
radius, altitude tolerance and fence margin, with the floors, the ceiling and the refusals. The
reports are the figures the real stacks send (docs/autopilots.md 0.7)."""

from __future__ import annotations

import math

import pytest

from acr_flight import gnss
from acr_flight.bridge import tolerance
from acr_flight.bridge.telemetry import GpsAccuracy
from acr_flight.config import load_config

CFG = load_config()  # the paper's: alpha 333 m, survey altitudes 5 m apart
PX4_SIH = GpsAccuracy(h_acc_mm=900, v_acc_mm=1780, eph=70, epv=110)
ARDUCOPTER_SITL = GpsAccuracy(h_acc_mm=300, v_acc_mm=300, eph=121, epv=200)


def test_px4_sih_report_gives_three_sigma_with_the_altitude_capped_at_half_the_separation():
    tol = tolerance.from_report(PX4_SIH, CFG)
    assert tol.source == "h_acc/v_acc"
    assert (tol.horizontal_sigma_m, tol.vertical_sigma_m) == (0.9, 1.78)
    assert tol.arrival_m == pytest.approx(2.7) and tol.fence_margin_m == pytest.approx(2.7)
    assert tol.altitude_m == 2.5  # 3 x 1.78 m would overlap the neighbour's level, 5 m away
    assert tolerance.problems("uav_0", tol, CFG) == []


def test_arducopter_sitl_report_is_raised_to_the_floors():
    tol = tolerance.from_report(ARDUCOPTER_SITL, CFG)
    assert (tol.arrival_m, tol.altitude_m) == (tolerance.ARRIVAL_FLOOR_M, tolerance.ALTITUDE_FLOOR_M)
    assert tol.fence_margin_m == pytest.approx(0.9)  # no floor: a margin only ever forgives
    assert tol.record() == {
        "arrival_m": 2.0,
        "altitude_m": 1.0,
        "fence_margin_m": 0.9,
        "source": "h_acc/v_acc",
        "horizontal_sigma_m": 0.3,
        "vertical_sigma_m": 0.3,
    }


def test_without_h_acc_and_v_acc_the_dops_are_read_with_the_assumed_uere():
    """A MAVLink 1 sender (or an old receiver driver) leaves h_acc / v_acc at 0."""
    tol = tolerance.from_report(GpsAccuracy(0, 0, eph=121, epv=40), CFG)
    assert tol.source == "eph/epv"
    assert tol.horizontal_sigma_m == pytest.approx(1.21 * gnss.ASSUMED_UERE_M)
    assert tol.arrival_m == pytest.approx(3 * 1.21 * gnss.ASSUMED_UERE_M)
    assert tol.altitude_m == pytest.approx(min(3 * 0.4 * gnss.ASSUMED_UERE_M, 2.5))
    mixed = tolerance.from_report(GpsAccuracy(500, 0, eph=121, epv=40), CFG)
    assert mixed.source == "h_acc/epv" and mixed.horizontal_sigma_m == 0.5


def test_the_simulators_dop_reads_back_as_its_sigma():
    for sigma in (0.3, 1.0, 2.0, 7.5):
        assert gnss.sigma_from_dop_m(gnss.dop_from_sigma(sigma)) == pytest.approx(sigma, abs=0.03)


@pytest.mark.parametrize(
    "report",
    [
        GpsAccuracy(0, 0, gnss.UNKNOWN_DOP, gnss.UNKNOWN_DOP),
        GpsAccuracy(0, 300, 0, gnss.UNKNOWN_DOP),  # nothing horizontal
        GpsAccuracy(2**32 - 1, 2**32 - 1, gnss.UNKNOWN_DOP, gnss.UNKNOWN_DOP),  # UINT32_MAX: unknown
        None,  # no GPS_RAW_INT heard
    ],
)
def test_a_vehicle_that_reports_no_accuracy_is_refused(report):
    assert tolerance.from_report(report, CFG) is None
    (line,) = tolerance.problems("uav_2", None, CFG)
    assert line.startswith("uav_2: reports no position accuracy")


def test_horizontal_accuracy_too_poor_for_the_move_refuses_in_one_line():
    limit_sigma = tolerance.MAX_ARRIVAL_FRACTION * CFG.actions.alpha_m / tolerance.SIGMAS  # 27.75 m
    fit = tolerance.from_report(GpsAccuracy(int(limit_sigma * 1000) - 10, 300, 0, 0), CFG)
    assert tolerance.problems("uav_0", fit, CFG) == []
    poor = tolerance.from_report(GpsAccuracy(int(limit_sigma * 1000) + 10, 300, 0, 0), CFG)
    (line,) = tolerance.problems("uav_0", poor, CFG)
    assert line == (
        "uav_0: horizontal accuracy 27.8 m (h_acc/v_acc) makes an arrival radius of 83.3 m, "
        "over 0.25 of the 333 m move: too poor for this mission"
    )
    # the same receiver flies a mission of longer moves
    assert tolerance.problems("uav_0", poor, load_config(actions__alpha_m=400.0, actions__beta_m=283.0)) == []


def test_vertical_accuracy_worse_than_half_the_separation_refuses():
    fit = tolerance.from_report(GpsAccuracy(300, 2500, 0, 0), CFG)
    assert tolerance.problems("uav_1", fit, CFG) == [] and fit.altitude_m == 2.5
    poor = tolerance.from_report(GpsAccuracy(300, 2600, 0, 0), CFG)
    assert tolerance.problems("uav_1", poor, CFG) == [
        "uav_1: vertical accuracy 2.6 m (h_acc/v_acc), over half the agents' 5 m vertical separation: "
        "too poor for this mission"
    ]
    wider = load_config(fleet__altitude_step_m=10.0)
    assert tolerance.problems("uav_1", tolerance.from_report(GpsAccuracy(300, 2600, 0, 0), wider), wider) == []


def test_a_single_agent_has_no_separation_to_keep():
    one = load_config(fleet__num_agents=1)
    tol = tolerance.from_report(GpsAccuracy(300, 9000, 0, 0), one)
    assert tolerance.vertical_separation_m(one) is None and tolerance.altitude_ceiling_m(one) == math.inf
    assert tol.altitude_m == pytest.approx(27.0) and tolerance.problems("uav_0", tol, one) == []
