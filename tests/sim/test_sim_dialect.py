"""The dialect module is what mavgen makes of acr.xml, and mavutil speaks it."""

from __future__ import annotations

import math

import numpy as np

from acr_flight import dialect
from acr_flight.config import load_config
from acr_flight.geo import geodetic_to_map, map_to_geodetic

mav = dialect.mavlink_module()


def test_regenerating_gives_the_committed_module(tmp_path):
    generated = dialect.generate(tmp_path)
    committed = dialect.XML_PATH.with_name("acr.py")
    assert generated.read_text() == committed.read_text()


def test_acr_messages_live_in_the_project_range_and_round_trip():
    ids = [
        getattr(mav, f"MAVLINK_MSG_ID_ACR_{n}")
        for n in ("CAMERA_STATUS", "USER_DETECTION", "USER_BRIEFING", "LEADER_EMBEDDING", "SIM_CONTROL", "SIM_TIME")
    ]
    assert all(45000 <= i <= 45099 for i in ids)
    link = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    values = [float(np.float32(x)) for x in np.linspace(-1, 1, 32)]
    buf = link.acr_leader_embedding_encode(7, values, 2, 1, 0, 1, 0, 1, 2, 32).pack(link)
    back = mav.MAVLink(None).parse_buffer(buf)[0]
    assert back.values == values and back.num_chunks == 2 and back.target_system == 2


def test_mavutil_connection_uses_the_dialect():
    conn = dialect.connect("udpin:127.0.0.1:0")
    try:
        assert hasattr(conn.mav, "acr_camera_status_encode")
        assert conn.WIRE_PROTOCOL_VERSION == "2.0"
    finally:
        conn.close()


def test_geodetic_round_trip():
    """The sim and the bridge share acr_flight.geo; its accuracy is geo's own test."""
    origin = load_config().map.origin
    lat, lon = map_to_geodetic(origin, 2400.0, 1200.0)
    x, y = geodetic_to_map(origin, lat, lon)
    # under a millimetre (geo.py): the way back puts the point on the ellipsoid, not the tangent plane
    assert math.isclose(x, 2400.0, abs_tol=1e-3) and math.isclose(y, 1200.0, abs_tol=1e-3)
