"""acr_flight.geo against an independent geodesic computation (geographiclib's WGS-84 geodesics):
the map's east/north metres must be where a surveyor's distance and bearing from the corner put
them, to within 0.1 m over the whole paper map."""

from __future__ import annotations

import math

import numpy as np
import pytest
from geographiclib.geodesic import Geodesic

from acr_flight import geo
from acr_flight.config import load_config

ORIGIN = load_config().map.origin  # 37.5 N, 127.0 E: the paper map's south-west corner
POINTS = [(x, y) for x in (0.0, 600.0, 1200.0, 2400.0) for y in (0.0, 600.0, 1200.0, 2400.0) if x or y]


@pytest.mark.parametrize("x,y", POINTS)
def test_map_points_lie_where_the_geodesic_puts_them(x, y):
    lat, lon = geo.map_to_geodetic(ORIGIN, x, y)
    line = Geodesic.WGS84.Inverse(ORIGIN.lat_deg, ORIGIN.lon_deg, lat, lon)
    azimuth = math.radians(line["azi1"])
    east, north = line["s12"] * math.sin(azimuth), line["s12"] * math.cos(azimuth)
    assert math.hypot(east - x, north - y) < 0.1, (east, north)


@pytest.mark.parametrize("x,y", POINTS)
def test_geodetic_to_map_inverts_a_geodesic_step(x, y):
    """Walk the geodesic from the corner to a point (geographiclib Direct), then ask geo where it is."""
    dist, azimuth = math.hypot(x, y), math.degrees(math.atan2(x, y))
    end = Geodesic.WGS84.Direct(ORIGIN.lat_deg, ORIGIN.lon_deg, azimuth, dist)
    mx, my = geo.geodetic_to_map(ORIGIN, end["lat2"], end["lon2"])
    assert math.hypot(mx - x, my - y) < 0.1


def test_round_trip_and_arrays():
    xs, ys = np.array([0.0, 1200.0, 2400.0]), np.array([2400.0, 1200.0, 0.0])
    lat, lon = geo.map_to_geodetic(ORIGIN, xs, ys)
    bx, by = geo.geodetic_to_map(ORIGIN, lat, lon)
    assert np.allclose(bx, xs, atol=1e-3) and np.allclose(by, ys, atol=1e-3)
    # the map centre docs/autopilots.md 0.6 measured against WGS-84 ENU (the old sphere was 3.7 m off)
    assert geo.map_to_geodetic(ORIGIN, 1200.0, 1200.0) == pytest.approx((37.51081128, 127.01357271), abs=2e-8)
