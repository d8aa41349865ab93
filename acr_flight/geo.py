"""Map frame <-> geodetic, the one flat-earth conversion of the project.

Map frame: metres from the mission's south-west corner, x east, y north. Over a few
kilometres a local tangent plane (equirectangular about the corner) is exact to well
under a metre, and both the simulator and the bridge must agree on it bit for bit.
"""

from __future__ import annotations

import math

#: WGS-84 equatorial radius; the sphere is a fine model at map scale.
EARTH_RADIUS_M = 6378137.0


def _m_per_deg(lat0_deg: float) -> tuple[float, float]:
    north = math.pi * EARTH_RADIUS_M / 180.0
    return north, north * math.cos(math.radians(lat0_deg))


def map_to_geodetic(origin, x_m, y_m):
    """(x east, y north) metres from ``origin`` (a config ``map.origin``) -> (lat_deg, lon_deg).

    Works on floats or numpy arrays alike.
    """
    north, east = _m_per_deg(origin.lat_deg)
    return origin.lat_deg + y_m / north, origin.lon_deg + x_m / east


def geodetic_to_map(origin, lat_deg, lon_deg):
    """The inverse of ``map_to_geodetic``: (lat_deg, lon_deg) -> (x_m, y_m)."""
    north, east = _m_per_deg(origin.lat_deg)
    return (lon_deg - origin.lon_deg) * east, (lat_deg - origin.lat_deg) * north
