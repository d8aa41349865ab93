"""GNSS accuracy as GPS_RAW_INT carries it, shared by the simulator (which reports it) and the
bridge (which sizes its tolerances from it, ``bridge.tolerance``), so the two read it alike.

``h_acc`` / ``v_acc`` are taken as one sigma per horizontal axis and vertically, in mm. ``eph``
/ ``epv`` are DOPs x 100; a DOP times the user-equivalent range error is a position sigma.
"""

from __future__ import annotations

#: Metres of user-equivalent range error (1 sigma) that turn a DOP into a position sigma where a
#: vehicle sends no h_acc / v_acc: a single-frequency civil receiver's figure is 3-6 m in the
#: GNSS literature; the upper middle is taken, so a DOP-only vehicle gets the wider tolerances.
ASSUMED_UERE_M = 5.0
#: GPS_RAW_INT's eph / epv when unknown.
UNKNOWN_DOP = 65535


def sigma_from_dop_m(dop_x100: int) -> float:
    """A position sigma (m) from eph or epv."""
    return dop_x100 / 100.0 * ASSUMED_UERE_M


def dop_from_sigma(sigma_m: float) -> int:
    """The eph or epv that ``sigma_from_dop_m`` reads back as ``sigma_m`` (at least 1)."""
    return min(max(1, round(sigma_m / ASSUMED_UERE_M * 100.0)), UNKNOWN_DOP - 1)
