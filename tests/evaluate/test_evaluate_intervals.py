"""The across-seeds arithmetic of ``acr evaluate --sweep``: the 95 % interval and the orderings."""

import numpy as np
import pytest

from acr_flight.evaluation.report import _order
from acr_flight.intervals import mean_interval


def test_interval_is_students_t_over_seeds():
    # Two seeds: t(0.975, 1) = 12.706; sd = 1/sqrt(2) * |a - b| = 1.414, so half = 12.706 * 1.414 / sqrt(2) = 12.706.
    mean, lo, hi = mean_interval([[10.0, 0.0], [12.0, 0.0]])
    assert mean == pytest.approx([11.0, 0.0])
    assert lo == pytest.approx([11.0 - 12.7062, 0.0], abs=1e-3) and hi == pytest.approx([11.0 + 12.7062, 0.0], abs=1e-3)
    # Five seeds: t(0.975, 4) = 2.776.
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    mean, lo, hi = mean_interval(x)
    assert hi - mean == pytest.approx(2.7764 * x.std(ddof=1) / np.sqrt(5), rel=1e-4)


def test_one_seed_has_no_spread():
    mean, lo, hi = mean_interval([[3.0, 4.0]])
    assert list(mean) == list(lo) == list(hi) == [3.0, 4.0]


def test_order_marks_overlapping_neighbours():
    values = {"comp2": [0.5, 0.45, 0.55], "proposed": [0.8, 0.75, 0.85], "comp1": [0.78, 0.7, 0.86], "x": None}
    assert _order(values) == "proposed ~ comp1 > comp2"
    assert _order({}) == "n/a"
