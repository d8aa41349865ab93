"""Means across seeds with their 95 % confidence intervals (Student's t, n - 1 degrees of freedom).

A sweep trains each scheme at several seeds; every figure and number of ``acr evaluate --sweep``
is the mean over those seeds with this interval, so two schemes whose intervals do not overlap
differ by more than the seed-to-seed spread of the training.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

LEVEL = 0.95


def mean_interval(values, axis: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean, low, high) along ``axis`` (the seeds); with one seed the interval is the mean itself."""
    x = np.asarray(values, dtype=float)
    n = x.shape[axis]
    mean = x.mean(axis=axis)
    if n < 2:
        return mean, mean.copy(), mean.copy()
    half = stats.t.ppf(0.5 + LEVEL / 2, n - 1) * x.std(axis=axis, ddof=1) / np.sqrt(n)
    return mean, mean - half, mean + half
