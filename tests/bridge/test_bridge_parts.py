"""The bridge's parts one at a time, each on real sockets where it has one: URLs, the geofence,
the leader link's chunks, waypoints, clocks and deadlines, liveness, telemetry decoding, the
battery mapping, parameter encodings, the commander, the pilot in command's rule (``authority``),
the failsafe watch and landing columns.

A scripted vehicle (a UDP socket and a pymavlink encoder) plays the autopilot's side."""

from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest

from acr_flight.bridge import leader_link, tolerance
from acr_flight.bridge.actions import on_waypoints
from acr_flight.bridge.backends import BACKENDS, ArduPilotGuided, Orders, Px4Reposition
from acr_flight.bridge.battery import BatteryGauge, consumed_wh
from acr_flight.bridge.clock import Deadline, VehicleClock
from acr_flight.bridge.events import EventLog
from acr_flight.bridge.failsafe import FailsafeWatch, Geofence
from acr_flight.bridge.fleet import LOST_AFTER_S, Fleet
from acr_flight.bridge.homecoming import _Agent, _groups
from acr_flight.bridge.mesh import MeshHub, MeshLink
from acr_flight.bridge.params import decode, encode
from acr_flight.bridge.telemetry import Battery, GpsAccuracy
from acr_flight.bridge.vehicle import Vehicle
from acr_flight.bridge.wire import LinkPool, Refusal, UrlError, check_endpoints, normalise_url, split_sysid
from acr_flight.config import load_config
from acr_flight.dialect import mavlink_module
from acr_flight.geo import map_to_geodetic
from acr_flight.launch import free_base_port
from helpers import tlog_systems

mav = mavlink_module()
CFG = load_config()


class Scripted:
    """The autopilot's end of a link: sends as system ``sysid``, reads what the bridge sends."""

    def __init__(self, port: int, sysid: int = 1, autopilot: int = mav.MAV_AUTOPILOT_ARDUPILOTMEGA):
        self.addr = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.enc = mav.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.autopilot = autopilot

    def send(self, msg, component: int = 1) -> None:
        self.enc.srcComponent = component
        self.sock.sendto(bytes(msg.pack(self.enc)), self.addr)

    def heartbeat(self, custom_mode: int = 4, armed: bool = False, status: int = mav.MAV_STATE_ACTIVE) -> None:
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        self.send(self.enc.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, self.autopilot, base, custom_mode, status))

    def at(self, time_s: float, x: float = 1200.0, y: float = 1200.0, fix: int = 3, alt_m: float = 0.0) -> None:
        lat, lon = map_to_geodetic(CFG.map.origin, x, y)
        la, lo = int(round(lat * 1e7)), int(round(lon * 1e7))
        t_us = int(time_s * 1e6)
        self.send(self.enc.gps_raw_int_encode(t_us, fix, la, lo, 0, 100, 100, 0, 0, 10))
        self.send(self.enc.global_position_int_encode(int(time_s * 1e3), la, lo, 0, int(alt_m * 1e3), 0, 0, 0, 0))

    def received(self) -> list:
        out = []
        while True:
            try:
                data = self.sock.recv(65535)
            except BlockingIOError:
                return out
            out += [m for m in mav.MAVLink(None).parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def vehicle():
    """A Vehicle on a free udpin port and the scripted autopilot talking to it."""
    made = []

    def make(
        name: str = "uav_0",
        sysid: int = 1,
        heartbeat: int = mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
        flown: bool = False,
        **kw,
    ):
        """``heartbeat``: the autopilot the scripted vehicle's HEARTBEAT names; ``flown``: an agent the
        bridge flies (its backend chosen once heard), not a watched vehicle; ``kw`` go to ``Vehicle``."""
        port = free_base_port(1)
        if flown:
            kw["orders"] = Orders(0, Geofence.from_config(CFG))
        v = Vehicle(name, f"udpin:127.0.0.1:{port}", CFG, users=None, **kw)
        s = Scripted(port, sysid, heartbeat)
        made.append((v, s))
        s.heartbeat()
        pump(v, lambda: v.state.sysid == sysid)
        if flown:
            v.choose_flight()
        return v, s

    yield make
    for v, s in made:
        v.close()
        s.close()


def pump(v, cond, timeout_s: float = 3.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, "condition never held"
        v.pump()
        time.sleep(0.002)


# ---------------------------------------------------------------- URLs


@pytest.mark.parametrize(
    "given,expected",
    [
        ("udpin:0.0.0.0:14540", "udpin:0.0.0.0:14540"),
        ("udpin://0.0.0.0:14540", "udpin:0.0.0.0:14540"),
        ("udp://:14540", "udpin:0.0.0.0:14540"),
        ("udpout://127.0.0.1:14580", "udpout:127.0.0.1:14580"),
        ("tcp:127.0.0.1:5760", "tcp:127.0.0.1:5760"),
        ("tcpout://127.0.0.1:5760", "tcp:127.0.0.1:5760"),
        ("serial:///dev/ttyUSB0:57600", "/dev/ttyUSB0,57600"),
        ("/dev/ttyACM0,115200", "/dev/ttyACM0,115200"),
    ],
)
def test_urls_in_pymavlink_or_mavsdk_spelling_name_the_same_link(given, expected):
    assert normalise_url(given) == expected


@pytest.mark.parametrize(
    "bad", ["", "14540", "http://x:1", "udpin:0.0.0.0:port", "udpout::14540", "tcp::5760", "udp:1:0"]
)
def test_bad_urls_are_one_line_errors(bad):
    with pytest.raises(UrlError) as e:
        normalise_url(bad)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize(
    "given, expected",
    [
        ("udpin:0.0.0.0:14549#12", ("udpin:0.0.0.0:14549", 12)),
        ("udpin://0.0.0.0:14549#1", ("udpin:0.0.0.0:14549", 1)),
        ("tcp:127.0.0.1:5760#255", ("tcp:127.0.0.1:5760", 255)),
        ("udpin:0.0.0.0:14540", ("udpin:0.0.0.0:14540", None)),
    ],
)
def test_a_sysid_after_hash_picks_one_vehicle_of_a_link(given, expected):
    assert split_sysid(normalise_url(given)) == expected
    assert normalise_url(given) == expected[0] + (f"#{expected[1]}" if expected[1] else "")


@pytest.mark.parametrize(
    "bad, says",
    [
        ("udpin:0.0.0.0:14549#0", "must be a number in 1..255, not '0'"),
        ("udpin:0.0.0.0:14549#256", "must be a number in 1..255, not '256'"),
        ("udpin:0.0.0.0:14549#", "must be a number in 1..255, not ''"),
        ("udpin:0.0.0.0:14549#x1", "not 'x1'"),
        ("udpin:0.0.0.0:14549#-3", "not '-3'"),
        ("udpin:0.0.0.0:port#3", "the port 'port' is not a number"),
    ],
)
def test_bad_sysids_are_one_line_errors(bad, says):
    with pytest.raises(UrlError) as e:
        normalise_url(bad)
    assert says in str(e.value) and "\n" not in str(e.value), e.value


@pytest.mark.parametrize(
    "urls, says",
    [
        (["udpin:0.0.0.0:14549#11", "udpin://0.0.0.0:14549#12", "udpin:0.0.0.0:14550"], None),
        (["udpin:0.0.0.0:14549", "udpin://0.0.0.0:14549"], "udpin:0.0.0.0:14549 is given 2 times"),
        (["udpin:0.0.0.0:14549#11", "udpin:0.0.0.0:14549"], "give each entry its vehicle's system id"),
        (["udpin:0.0.0.0:14549#11", "udpin://0.0.0.0:14549#11"], "udpin:0.0.0.0:14549#11 is given more than once"),
    ],
)
def test_a_shared_link_needs_a_distinct_sysid_on_every_entry(urls, says):
    if says is None:
        check_endpoints(urls)
        return
    with pytest.raises(UrlError) as e:
        check_endpoints(urls)
    assert says in str(e.value), e.value


def test_vehicles_of_one_link_share_its_socket_and_each_hears_and_answers_its_own_system(tmp_path):
    """Three scripted autopilots (systems 11, 12, 13) send to one port: the entries #11 and #12
    share one socket; each hears only its own system, its commands reach that system alone, and its
    .tlog holds its own frames. Nothing sent to 13, which no entry names."""
    port = free_base_port(1)
    pool = LinkPool()
    vs = [
        Vehicle(
            f"uav_{k}", f"udpin:127.0.0.1:{port}#{11 + k}", CFG, users=None, links=pool, tlog=tmp_path / f"{k}.tlog"
        )
        for k in range(2)
    ]
    assert vs[0].link.shared is vs[1].link.shared and len(pool.shared) == 1
    autopilots = [Scripted(port, sysid) for sysid in (11, 12, 13)]
    try:
        deadline = time.monotonic() + 3
        while not all(v.state.sysid is not None for v in vs):
            assert time.monotonic() < deadline, [v.state.sysid for v in vs]
            for a in autopilots:
                a.heartbeat()
            for v in vs:
                v.pump()
            time.sleep(0.01)
        assert [v.state.sysid for v in vs] == [11, 12] and all(v.link_problems() == [] for v in vs)
        for v in vs:
            v.commander.command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, what="arm")
        time.sleep(0.1)
        heard = [[m for m in a.received() if m.get_type() == "COMMAND_LONG"] for a in autopilots]
        assert [[m.target_system for m in h] for h in heard] == [[11], [12], []], heard
    finally:
        for v in vs:
            v.close()
        for a in autopilots:
            a.close()
    assert pool.shared == {}  # the socket closed with its last vehicle
    for k in range(2):
        assert tlog_systems(tmp_path / f"{k}.tlog") == {11 + k, 245}, k


def test_a_sysid_nobody_answers_for_is_never_taken_from_another_system_and_says_who_did():
    port = free_base_port(1)
    v = Vehicle("uav_0", f"udpin:127.0.0.1:{port}#12", CFG, users=None)
    autopilots = [Scripted(port, sysid) for sysid in (11, 13)]
    try:
        for a in autopilots:
            a.heartbeat()
        pump(v, lambda: "system ids 11, 13" in v.unheard())
        assert v.state.sysid is None and v.state.heartbeats == 0
        assert v.unheard() == f"uav_0 (udpin:127.0.0.1:{port}#12, where system ids 11, 13 answer)"
    finally:
        v.close()
        for a in autopilots:
            a.close()


def test_a_url_without_sysid_where_several_autopilots_answer_is_refused_naming_them(vehicle):
    v, s = vehicle("uav_1", sysid=3)
    port = int(v.url.rpartition(":")[2])
    others = [Scripted(port, sysid) for sysid in (250, 4, 9)]
    others[0].autopilot = mav.MAV_AUTOPILOT_INVALID  # a ground station: its beat does not count
    try:
        for o in others:
            o.heartbeat()
        pump(v, lambda: v.state.other_systems == {4, 9})
        with pytest.raises(Refusal) as e:
            v.refuse_shared_link()
    finally:
        for o in others:
            o.close()
    assert str(e.value) == (
        f"uav_1 ({v.url}): system ids 3, 4, 9 answer there; pick one with {v.url}#SYSID, e.g. {v.url}#3"
    )


# ---------------------------------------------------------------- the autopilot, from the HEARTBEAT


def _agent_args() -> dict:
    return {"orders": Orders(0, Geofence.from_config(CFG))}


@pytest.mark.parametrize("autopilot, backend", [(mav.MAV_AUTOPILOT_PX4, Px4Reposition),
                                                (mav.MAV_AUTOPILOT_ARDUPILOTMEGA, ArduPilotGuided)])  # fmt: skip
def test_each_vehicle_is_flown_as_the_autopilot_its_heartbeat_names(vehicle, autopilot, backend):
    v, _ = vehicle(heartbeat=autopilot, **_agent_args())
    assert v.flight is None  # nothing is known of it before it is heard
    assert type(v.choose_flight()) is backend and v.flight.uav == 0
    assert BACKENDS[autopilot] is backend


def test_an_override_that_contradicts_the_heartbeat_is_refused_naming_vehicle_url_and_heartbeat(vehicle):
    v, _ = vehicle("uav_2", heartbeat=mav.MAV_AUTOPILOT_ARDUPILOTMEGA, autopilot="px4", **_agent_args())
    with pytest.raises(Refusal) as e:
        v.choose_flight()
    assert str(e.value) == (
        f"uav_2 ({v.url}): --autopilot px4 given, but its HEARTBEAT says MAV_AUTOPILOT_ARDUPILOTMEGA (ardupilot)"
    )
    assert v.flight is None


def test_an_autopilot_the_bridge_does_not_fly_is_refused_in_one_line(vehicle):
    v, _ = vehicle(heartbeat=mav.MAV_AUTOPILOT_GENERIC, **_agent_args())
    with pytest.raises(Refusal) as e:
        v.choose_flight()
    assert "its HEARTBEAT says MAV_AUTOPILOT_GENERIC; the bridge flies" in str(e.value) and "\n" not in str(e.value)
    assert v.flight is None


# ---------------------------------------------------------------- geofence, waypoints


def test_geofence_clamps_into_the_map_pins_each_agents_altitude_and_refuses_nan():
    fence = Geofence.from_config(CFG)
    assert fence.admit(0, 1200.0, 1200.0, 50.2, "t") == (1200.0, 1200.0, 50.2)
    assert fence.admit(1, -30.0, 2500.0, 70.0, "t") == (0.0, 2400.0, 55.0)  # uav_1 flies at 55 m
    assert fence.admit(2, math.nan, 0.0, 60.0, "t") is None
    assert [s.clamped for s in fence.log] == [False, True]
    assert [uav for uav, _ in fence.take_breaches()] == [1, 2] and fence.take_breaches() == []


def test_on_waypoints_snaps_only_reports_within_each_agents_arrival_radius():
    way = np.array([[100.0, 100.0], [500.0, 500.0]])
    reports = np.array([[101.5, 100.0], [510.0, 500.0]])
    assert on_waypoints(reports, way, 2.0).tolist() == [[100.0, 100.0], [510.0, 500.0]]
    assert on_waypoints(reports, way, np.array([1.0, 12.0])).tolist() == [[101.5, 100.0], [500.0, 500.0]]


# ---------------------------------------------------------------- leader link chunks


def test_vectors_cross_the_mesh_bit_exact_in_chunks_and_reassemble_in_any_order():
    rng = np.random.default_rng(0)
    vec = rng.normal(size=64).astype(np.float32)
    with MeshHub() as hub:
        a = MeshLink(hub.url, 1, None, 60.0)
        b = MeshLink(hub.url, 2, None, 60.0, link_id=1)
        try:
            pump(b, lambda: (a.pump(), len(hub.members) >= 2)[1])
            assert leader_link.send_vector(a, vec, step=3, sender=0, kind=0, target_system=2) == 2
            pump(b, lambda: len(b.inbox.embeddings) >= 2)
            chunks = list(b.inbox.embeddings)
        finally:
            a.close()
            b.close()
    r = leader_link.Reassembler()
    assert r.feed(chunks[1]) is None  # the second chunk first
    (step, kind, sender), got = r.feed(chunks[0])
    assert (step, kind, sender) == (3, 0, 0) and got.tobytes() == vec.tobytes()
    r.feed(chunks[0])  # a half vector of step 3, then nothing more of it
    r.drop_before(4)
    assert r.parts == {}


# ---------------------------------------------------------------- clocks


def test_vehicle_clock_is_monotone_and_sees_reboots():
    c = VehicleClock()
    for ms in (1000, 9000, 8500):  # a late message is not a step back in time
        assert not c.observe(ms)
    assert c.now_s == 9.0
    assert c.observe(10) and c.reboots == 1 and c.now_s == 0.01


def test_deadline_expires_by_the_vehicles_time_or_the_wall():
    c = VehicleClock()
    c.observe(0)
    d = Deadline(c, vehicle_s=2.0, wall_s=60.0)
    c.observe(1500)
    assert not d.expired()
    c.observe(2100)
    assert d.expired()
    assert Deadline(c, vehicle_s=1e9, wall_s=0.0).expired()  # lockstep: time stands still, the wall ends it


# ---------------------------------------------------------------- telemetry, liveness


def test_positions_count_only_with_a_3d_fix_and_real_coordinates(vehicle):
    v, s = vehicle()
    s.at(1.0, fix=1)
    s.send(s.enc.global_position_int_encode(1500, 0, 0, 0, 0, 0, 0, 0, 0))
    s.send(s.enc.system_time_encode(0, 2000))
    pump(v, lambda: v.state.clock.now_s >= 2.0)
    assert v.position_xy() is None and v.ready_problems()[0].startswith("no 3D GPS fix")
    s.at(3.0, 800.0, 900.0, fix=3)
    pump(v, lambda: v.position_xy() is not None)
    assert v.position_xy() == pytest.approx([800.0, 900.0], abs=0.05)


def test_gps_accuracy_is_decoded_from_the_mavlink2_extensions_and_without_them(vehicle):
    """h_acc / v_acc ride in GPS_RAW_INT's MAVLink 2 extensions; a sender that leaves them out
    (a MAVLink 1 one, or one whose receiver gives none: MAVLink 2 cuts the zero bytes off the
    frame) leaves only eph / epv, which is where ``tolerance`` falls back to the DOPs."""
    v, s = vehicle()
    s.send(s.enc.gps_raw_int_encode(1_000_000, 3, 1, 1, 0, 121, 200, 0, 0, 10, 0, 300, 1780))
    pump(v, lambda: v.state.gps_accuracy is not None)
    assert v.state.gps_accuracy == GpsAccuracy(h_acc_mm=300, v_acc_mm=1780, eph=121, epv=200)
    assert tolerance.from_report(v.state.gps_accuracy, CFG).source == "h_acc/v_acc"
    s.send(s.enc.gps_raw_int_encode(2_000_000, 3, 1, 1, 0, 121, 200, 0, 0, 10))
    pump(v, lambda: v.state.gps_accuracy.h_acc_mm == 0)
    assert v.state.gps_accuracy == GpsAccuracy(h_acc_mm=0, v_acc_mm=0, eph=121, epv=200)
    assert tolerance.from_report(v.state.gps_accuracy, CFG).source == "eph/epv"


def test_ekf_flags_gate_readiness(vehicle):
    v, s = vehicle()
    s.send(s.enc.ekf_status_report_encode(mav.EKF_CONST_POS_MODE | 0x33F, 0, 0, 0, 0, 0))
    pump(v, lambda: v.state.ekf_flags is not None)
    assert v.state.ekf_ready is False
    s.send(s.enc.ekf_status_report_encode(0x33F, 0, 0, 0, 0, 0))
    pump(v, lambda: v.state.ekf_ready)


def test_statustext_chunks_reassemble_and_lose_px4s_event_tab(vehicle):
    v, s = vehicle()
    s.send(s.enc.statustext_encode(2, b"Arming denied: Resolve system health failures firs", 7, 0))
    s.send(s.enc.statustext_encode(2, b"t\t", 7, 1))
    s.send(s.enc.statustext_encode(6, b"Arm: Need Position Estimate", 0, 0))
    pump(v, lambda: len(v.state.texts) == 2)
    assert [t.text for t in v.state.texts] == [
        "Arming denied: Resolve system health failures first",
        "Arm: Need Position Estimate",
    ]


def test_a_silent_vehicle_is_lost_once_the_others_move_on_and_back_when_heard(vehicle):
    a, sa = vehicle("uav_0", 1)
    b, sb = vehicle("uav_1", 2)
    fleet = Fleet([a, b], [], lockstep=True)
    changes = []
    fleet.on_change = lambda v, lost: changes.append((v.name, lost))
    t = 0.0
    for _ in range(30):
        t += 0.5
        sa.send(sa.enc.system_time_encode(0, int(t * 1e3)))  # uav_1 says nothing
        fleet.pump()
        time.sleep(0.1)
    assert t > LOST_AFTER_S and changes == [("uav_1", True)] and fleet.lost(b)
    sb.send(sb.enc.system_time_encode(0, 1000))
    pump(b, lambda: (fleet.pump(), not fleet.lost(b))[1])
    assert changes[-1] == ("uav_1", False)


# ---------------------------------------------------------------- battery, parameters


def test_battery_maps_the_pack_fraction_above_the_reserve_onto_the_budget():
    gauge = BatteryGauge(battery_wh=100.0, reserve_wh=20.0, capacity_mah=10000.0)
    # mAh against the capacity: 40 % used of a pack whose reserve share is 1/6
    b = Battery(remaining_pct=60.0, consumed_mah=4000.0, consumed_wh=None, voltage_v=12.6, current_a=28.0)
    assert gauge.usable_wh(b) == pytest.approx(100.0 * (0.6 - 1 / 6) / (5 / 6))
    assert gauge.source(b) == "mAh / capacity" and consumed_wh(b) == pytest.approx(4.0 * 12.6)
    # a capacity that disagrees with the vehicle's own percentage is not used
    assert BatteryGauge(100.0, 20.0, 120.0).source(b) == "battery_remaining"
    # PX4 SIH: a percentage only, energy unknown; at the reserve it reads 0
    px4 = Battery(remaining_pct=17.0)
    assert BatteryGauge(100.0, 20.0).usable_wh(px4) == pytest.approx(0.0, abs=0.5) and consumed_wh(px4) is None
    assert BatteryGauge(100.0, 20.0).usable_wh(Battery()) == 100.0  # nothing reported: the budget


def test_px4_integer_parameters_travel_bytewise_ardupilots_as_values():
    raw = encode(45, mav.MAV_PARAM_TYPE_INT32, bytewise=True)
    assert raw != 45.0 and decode(raw, mav.MAV_PARAM_TYPE_INT32, bytewise=True) == 45
    assert encode(610, mav.MAV_PARAM_TYPE_INT16, bytewise=False) == 610.0
    assert decode(55.5, mav.MAV_PARAM_TYPE_REAL32, bytewise=True) == 55.5


# ---------------------------------------------------------------- commands


def test_commands_queue_per_id_match_acks_by_component_and_are_resent_until_answered(vehicle):
    v, s = vehicle()
    first = v.commander.command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 2e5)
    second = v.commander.command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 24, 5e5)
    zoom = v.commander.command_long(mav.MAV_CMD_SET_CAMERA_ZOOM, 0, 50, component=100)
    sent = []
    pump(v, lambda: (sent.extend(s.received()), len([m for m in sent if m.get_type() == "COMMAND_LONG"]) >= 2)[1])
    assert [(m.command, m.param1) for m in sent if m.get_type() == "COMMAND_LONG"] == [(511, 33), (531, 0)]
    ack = s.enc.command_ack_encode
    s.send(ack(mav.MAV_CMD_SET_CAMERA_ZOOM, mav.MAV_RESULT_UNSUPPORTED, 0, 0, 245, 191), component=1)  # not the camera
    s.send(ack(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAV_RESULT_ACCEPTED, 0, 0, 245, 191))
    pump(v, lambda: first.done)
    assert first.accepted and not zoom.done and not second.done
    # the second interval was sent once its turn came; its ACK is lost, so it goes again, confirmation 1
    pump(
        v,
        lambda: (sent.extend(s.received()), sum(m.get_type() == "COMMAND_LONG" and m.param1 == 24 for m in sent) >= 2)[
            1
        ],
        6.0,
    )
    assert [m.confirmation for m in sent if m.get_type() == "COMMAND_LONG" and m.param1 == 24] == [0, 1]
    s.send(ack(mav.MAV_CMD_SET_CAMERA_ZOOM, mav.MAV_RESULT_DENIED, 0, 0, 245, 191), component=100)
    pump(v, lambda: zoom.done)
    assert zoom.result == mav.MAV_RESULT_DENIED and "DENIED" in zoom.outcome()


# ---------------------------------------------------------------- failsafes, landing columns


GUIDED, RTL, LAND, LOITER = 4, 6, 9, 5  # ArduCopter's custom modes
FLIGHT_MESSAGES = {"COMMAND_LONG", "COMMAND_INT", "SET_POSITION_TARGET_GLOBAL_INT"}


def flight_messages(s: Scripted) -> list:
    """What the bridge sent that flies the vehicle (streams and parameter reads do not)."""
    return [
        m
        for m in s.received()
        if m.get_type() in FLIGHT_MESSAGES and getattr(m, "command", None) != mav.MAV_CMD_SET_MESSAGE_INTERVAL
    ]


def test_an_uncommanded_mode_hands_the_vehicle_to_the_pilot_and_nothing_flies_it_after(vehicle):
    v, s = vehicle(flown=True)
    s.send(s.enc.statustext_encode(6, b"GPS 1: detected u-blox", 0, 0))  # boot chatter
    pump(v, lambda: len(v.state.texts) == 1)
    events = EventLog()
    watch = FailsafeWatch([v], events)
    s.heartbeat(custom_mode=LOITER)
    pump(v, lambda: v.state.mode == "LOITER")
    assert not v.taken_over  # before the bridge commands anything, a mode is nobody's business
    waiting = v.commander.set_mode("GUIDED")  # never ACKed: re-sent until the takeover drops it
    s.heartbeat(custom_mode=GUIDED, armed=True)  # its heartbeat says what the bridge asked
    s.send(s.enc.statustext_encode(4, b"Battery 1 is low", 0, 0))
    pump(v, lambda: len(v.state.texts) == 2)
    watch.observe(3)
    assert not v.taken_over
    s.heartbeat(custom_mode=RTL, armed=True)  # another ground station sends it home
    pump(v, lambda: v.state.mode == "RTL")
    assert v.taken_over and waiting.withheld is not None
    assert [(e.kind, e.step, e.uav) for e in events.events] == [
        ("vehicle_says", 3, "uav_0"),
        ("taken_over", 3, "uav_0"),
    ]
    assert watch.takeovers[0].mode == "RTL" and "did not ask" in watch.takeovers[0].why
    flight_messages(s)  # what went before the takeover
    attempts = [v.flight.goto(1000.0, 1000.0, 30.0, 5.0), v.flight.rtl(), v.flight.land(), v.flight.arm()]
    attempts += [v.commander.set_mode("GUIDED"), v.flight.take_off(30.0)]
    assert all(p is not None and p.done and not p.accepted and p.withheld for p in attempts)
    streams = v.request_streams()  # still watched: streams go
    deadline = time.monotonic() + 2.5  # past the commander's re-send period
    while time.monotonic() < deadline:
        v.pump()
        time.sleep(0.01)
    assert flight_messages(s) == []
    assert streams and not any(p.withheld for p in streams)


def _flown_in_guided(vehicle):
    """An agent the bridge has put in GUIDED, armed: from here on a takeover is possible."""
    v, s = vehicle(flown=True)
    v.commander.set_mode("GUIDED")
    s.heartbeat(custom_mode=GUIDED, armed=True)
    pump(v, lambda: v.state.armed)
    return v, s


def test_the_newest_commands_mode_narrows_what_the_vehicle_may_show(vehicle):
    """A heartbeat still on its way from before a command is no takeover; once the vehicle shows
    the newest command's mode, the older ones no longer explain a mode change."""
    v, s = _flown_in_guided(vehicle)
    v.flight.land()
    s.heartbeat(custom_mode=GUIDED, armed=True)  # sent before LAND arrived
    pump(v, lambda: v.state.heartbeats >= 3)
    assert not v.taken_over
    s.heartbeat(custom_mode=LAND, armed=True)
    pump(v, lambda: v.state.mode == "LAND")
    assert not v.taken_over
    s.heartbeat(custom_mode=GUIDED, armed=True)  # the pilot stops the landing: GUIDED is no longer the bridge's
    pump(v, lambda: v.state.mode == "GUIDED")
    assert v.taken_over


def test_a_vehicle_down_where_the_bridge_landed_it_is_released(vehicle):
    """PX4 shows LOITER once disarmed after LAND or RTL: on the ground that is nobody's takeover."""
    v, s = _flown_in_guided(vehicle)
    v.flight.rtl()
    s.heartbeat(custom_mode=RTL, armed=True)
    pump(v, lambda: v.state.mode == "RTL")
    s.heartbeat(custom_mode=LOITER, armed=False)  # landed, disarmed, and in another mode at once
    pump(v, lambda: not v.state.armed)
    assert not v.taken_over and v.authority.released


@pytest.mark.parametrize("how", ["disarm_in_the_air", "emergency"])
def test_a_disarm_in_the_air_or_an_emergency_hands_the_vehicle_over(vehicle, how):
    v, s = _flown_in_guided(vehicle)
    s.at(10.0, alt_m=25.0)
    pump(v, lambda: (v.state.rel_alt_m or 0) > 20)
    s.heartbeat(custom_mode=GUIDED, armed=True)
    pump(v, lambda: v.state.heartbeats >= 3)
    assert not v.taken_over
    if how == "emergency":
        s.heartbeat(custom_mode=GUIDED, armed=True, status=mav.MAV_STATE_EMERGENCY)
    else:
        s.heartbeat(custom_mode=GUIDED, armed=False)
    pump(v, lambda: v.taken_over)
    assert ("EMERGENCY" if how == "emergency" else "disarmed in the air") in v.authority.takeover.why


def test_a_vehicle_the_bridge_landed_is_released(vehicle):
    v, s = _flown_in_guided(vehicle)
    v.authority.release()
    s.heartbeat(custom_mode=LOITER, armed=False)  # the ground crew's business now
    pump(v, lambda: v.state.mode == "LOITER")
    assert not v.taken_over


def test_agents_on_one_launch_pad_share_a_landing_column(vehicle):
    agents = []
    for i, east in enumerate((0.0, 3.0, 20.0)):
        v, s = vehicle(f"uav_{i}", i + 1)
        lat, lon = map_to_geodetic(CFG.map.origin, 1200.0 + east, 1200.0)
        s.send(s.enc.home_position_encode(int(lat * 1e7), int(lon * 1e7), 30000, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0))
        pump(v, lambda: v.state.home is not None)
        agents.append(_Agent(v, CFG.survey_altitude_of(i)))
    groups = sorted(sorted(a.v.name for a in g) for g in _groups(agents))
    assert groups == [["uav_0", "uav_1"], ["uav_2"]]
    assert agents[0].v.state.home.amsl_m == 30.0
