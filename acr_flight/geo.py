"""Map frame <-> geodetic on the WGS-84 ellipsoid, the one conversion of the project.

Map frame: metres from the mission's south-west corner, x east, y north, on the local
tangent plane (east-north-up) at the corner's latitude, longitude and altitude
(``map.origin``). The conversion is PROJ's topocentric transform through pyproj (exact
WGS-84, ~5-10 us a call; pymap3d's scalar path measured ~1 ms for map -> geodetic, too slow
for the simulator's telemetry). The simulator and the bridge both call it, so they agree to
well under a millimetre.

Altitudes are not converted: vehicles report height above home (relative) and AMSL
separately. The tangent plane lies 0.9 m below the ellipsoid at the far corner of the
paper's 2.4 km map; horizontal positions are unaffected by that to well under a millimetre.
"""

from __future__ import annotations

import threading

from pyproj import Transformer

_local = threading.local()  # pyproj transformers are not to be shared between threads


def _transformer(lat0_deg: float, lon0_deg: float, alt0_m: float) -> Transformer:
    cache = _local.__dict__.setdefault("transformers", {})
    key = (lat0_deg, lon0_deg, alt0_m)
    tr = cache.get(key)
    if tr is None:
        tr = cache[key] = Transformer.from_pipeline(
            "+proj=pipeline +step +proj=cart +ellps=WGS84 "
            f"+step +proj=topocentric +ellps=WGS84 +lat_0={lat0_deg!r} +lon_0={lon0_deg!r} +h_0={alt0_m!r}"
        )
    return tr


def map_to_geodetic(origin, x_m, y_m):
    """(x east, y north) metres from ``origin`` (a config ``map.origin``) -> (lat_deg, lon_deg).

    Works on floats or numpy arrays alike.
    """
    lon, lat, _ = _transformer(origin.lat_deg, origin.lon_deg, origin.alt_m).transform(
        x_m, y_m, 0.0 * x_m, direction="INVERSE"
    )
    return lat, lon


def geodetic_to_map(origin, lat_deg, lon_deg):
    """The inverse of ``map_to_geodetic``: (lat_deg, lon_deg) -> (x_m, y_m)."""
    x, y, _ = _transformer(origin.lat_deg, origin.lon_deg, origin.alt_m).transform(
        lon_deg, lat_deg, origin.alt_m + 0.0 * lat_deg
    )
    return x, y
