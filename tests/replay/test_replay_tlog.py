"""Flights read back from real MAVLink telemetry logs, and the recordings made from them."""

from __future__ import annotations

import numpy as np
import pytest

from acr_flight.replay.recording import read_recording
from acr_flight.replay.tlog import TlogError, mission_tlogs, read_flight, read_mission_flight
from helpers import acr


def _positions(rows) -> list:
    return [r["Points2D:positions"][0] for r in rows if r.get("Points2D:positions")]


def test_a_flight_reads_back_at_the_rate_the_vehicles_sent(hand_flight):
    out, cfg, waypoints = hand_flight
    flight = read_flight(mission_tlogs(out), cfg)
    names = [v.name for v in flight.vehicles]
    assert names == ["uav_0", "uav_1", "uav_2", "uav_3", "non_agent_0", "non_agent_1", "non_agent_2"]
    for v in flight.vehicles:
        assert np.median(np.diff(v.t_s)) == pytest.approx(0.1, abs=0.01), v.name  # 10 Hz, as sent
        assert np.all(np.diff(v.t_s) >= 0), v.name
        assert np.all((v.xy_m >= 0) & (v.xy_m <= 2400)), v.name
    by = {v.name: v for v in flight.vehicles}
    for i, legs in waypoints.items():
        v = by[f"uav_{i}"]
        assert v.waypoint_xy_m == pytest.approx(np.array(legs), abs=1.0)  # what the ground station sent
        assert v.alt_m.max() == pytest.approx(cfg.survey_altitude_of(i), abs=0.5)
        assert [m for _, _, m in v.modes][:3] == ["LOITER", "TAKEOFF", "LOITER"]
        assert any(text == "armed" for _, _, _, text in v.texts)
        first = np.linalg.norm(v.xy_m[0] - legs[0])
        assert np.linalg.norm(v.xy_m[-1] - legs[-1]) < first  # it flew towards its waypoints
    assert by["uav_2"].alt_m.max() == 0.0 and not len(by["uav_2"].waypoint_t_s)  # left on the ground
    assert all(v.failure is None for v in flight.vehicles)


def test_acr_replay_saves_the_layout_from_tlogs(hand_flight, tmp_path):
    out, cfg, waypoints = hand_flight
    saved = tmp_path / "flight.rrd"
    proc = acr("replay", *mission_tlogs(out), "--config", out / "mission.yaml", "--save", saved)
    assert proc.returncode == 0, proc.stderr
    assert str(saved) in proc.stdout
    rec = read_recording(saved)
    flight = read_flight(mission_tlogs(out), cfg)
    for v in flight.vehicles:
        positions = _positions(rec[f"/map/geo/uav/{v.name}"])
        assert len(positions) == len(v.t_s), v.name  # every fix, none interpolated
        assert positions[-1] == pytest.approx(v.xy_m[-1], abs=0.01)
    boxes = [r["Boxes2D:centers"] for r in rec["/map/geo/waypoint/uav_0"] if r.get("Boxes2D:centers")]
    assert np.array([b[0] for b in boxes]) == pytest.approx(np.array(waypoints[0]), abs=1.0)
    assert "TAKEOFF" in [r["StateChange:state"][0] for r in rec["/modes/uav_1"] if r.get("StateChange:state")]
    for entity in ("/world/scene/uav/uav_0", "/plots/altitude/uav_0", "/plots/battery_pct/uav_0", "/events/vehicles"):
        assert entity in rec, entity


def test_acr_replay_of_tlogs_without_a_config_takes_the_area_flown(hand_flight, tmp_path):
    out, _, _ = hand_flight
    saved = tmp_path / "two.rrd"
    proc = acr("replay", out / "uav_0.tlog", out / "uav_1.tlog", "--save", saved)
    assert proc.returncode == 0, proc.stderr
    rec = read_recording(saved)
    assert set(e.split("/")[-1] for e in rec if e.startswith("/map/geo/uav/")) == {"uav_0", "uav_1"}
    xy = np.array(_positions(rec["/map/geo/uav/uav_0"]) + _positions(rec["/map/geo/uav/uav_1"]))
    assert xy.min() == pytest.approx(100.0, abs=1.0)  # the flown area's south-west corner, 100 m in


def test_a_file_that_is_not_a_tlog_is_refused_in_one_line(tmp_path):
    junk = tmp_path / "notes.tlog"
    junk.write_bytes(b"not a telemetry log\n" * 20)
    with pytest.raises(TlogError):
        read_flight([junk])
    proc = acr("replay", junk, "--save", tmp_path / "x.rrd")
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "notes.tlog" in proc.stderr


def test_a_mission_recording_holds_the_steps_and_the_flight(short_flight):
    out, cfg, result = short_flight
    rec = read_recording(out / "mission.rrd")
    support = [r for r in rec["/plots/support_rate"] if r.get("Scalars:scalars")]
    assert [r["Scalars:scalars"][0] for r in support] == pytest.approx(result.support_rate)
    assert [r["step"] for r in support] == [1, 2, 3]
    flight = read_mission_flight(out, cfg)
    for v in flight.vehicles:
        rows = [r for r in rec[f"/map/geo/uav/{v.name}"] if r.get("Points2D:positions")]
        assert len(rows) == len(v.t_s), v.name  # the flight layer, fix by fix
        steps = [r["step"] for r in rows]
        assert steps == sorted(steps) and steps[0] == 0 and steps[-1] == 3, v.name  # on the step timeline too
    for i in range(cfg.fleet.num_agents):
        moves = sum(1 for a in result.actions if a[i] < 8)
        waypoints = [r for r in rec[f"/map/geo/waypoint/uav_{i}"] if r.get("Boxes2D:centers")]
        # the first flies it from its pad to the start point, one at step T sends it home
        decided = [w for w in waypoints[1:] if w["step"] < cfg.episode.num_steps]
        assert (moves > 0) <= len(decided) <= moves  # one DO_REPOSITION per move (retries folded)
    modes = [r["StateChange:state"][0] for r in rec["/modes/uav_0"] if r.get("StateChange:state")]
    assert "TAKEOFF" in modes and "LAND" in modes[modes.index("TAKEOFF") :]  # the bridge brings it home and down
    states = [r["StateChange:state"][0] for r in rec["/actions/uav_0"] if r.get("StateChange:state")]
    assert len(states) == 3
    link = [r["Scalars:scalars"][0] for r in rec["/plots/link/received"] if r.get("Scalars:scalars")]
    assert sum(link) > 0  # the leader link's embeddings, counted from the agents' mesh logs
    assert flight.users_xy is not None and len(flight.users_xy) == cfg.users.num_users  # the ground station's briefing


def test_a_non_agent_that_malfunctioned_in_the_air_is_a_failure_in_its_own_log(malfunctioning_flight):
    """Its motors stop and its last heartbeat says disarmed, as it falls: the log still tells the
    failure (the map's red cross, the replay's), not only the mission's event."""
    from acr_flight.replay.tlog import LOST_FOR_GOOD_S

    out, cfg, result = malfunctioning_flight
    flight = read_mission_flight(out, cfg)
    by = {v.name: v for v in flight.vehicles}
    early = cfg.episode.num_steps - LOST_FOR_GOOD_S / cfg.episode.step_s - 1
    failed = {e["uav"] for e in result.events if e["kind"] == "non_agent_failed" and e["step"] <= early}
    assert failed, "no non-agent failed early enough in this world: pick another seed"
    for name in failed:
        assert by[name].failure is not None, name


def test_the_vectorised_reader_decodes_what_pymavlink_reads(short_flight):
    """``read_frames`` is a numpy decoder of the frame layout, ~20 times faster than pymavlink's
    own tlog reader (bench/tlog_read.py); on a flown mission's logs both give the same frames, field
    by field, for every message a flight is read from."""
    from acr_flight import dialect
    from acr_flight.replay.tlog import MESSAGES, read_frames

    out, _, _ = short_flight
    for path in (out / "uav_0.tlog", out / "mesh_uav_1.tlog", out / "non_agent_0.tlog"):
        ours = read_frames(path)
        theirs: dict[str, list] = {name: [] for name in MESSAGES}
        log = dialect.connect(str(path), robust_parsing=True)
        try:
            while (msg := log.recv_match()) is not None:
                if msg.get_type() in theirs:
                    theirs[msg.get_type()].append(msg)
        finally:
            log.close()
        assert sum(map(len, theirs.values())) > 100, path
        for name in MESSAGES:
            frames, msgs = ours[name], theirs[name]
            assert len(frames) == len(msgs), (path.name, name)
            for field in msgs[0].get_fieldnames() if msgs else ():
                mine = frames[field]
                want = [getattr(m, field) for m in msgs]
                if mine.dtype.kind == "S" or isinstance(want[0], (str, bytes)):  # char[] fields: text
                    got = [bytes(x).split(b"\0")[0].decode(errors="replace") for x in mine]
                    assert got == [w if isinstance(w, str) else w.decode(errors="replace") for w in want]
                else:
                    assert np.array_equal(mine.reshape(len(msgs), -1), np.array(want).reshape(len(msgs), -1),
                                          equal_nan=mine.dtype.kind == "f"), (path.name, name, field)  # fmt: skip
            assert [m.get_srcSystem() for m in msgs] == frames.src_system.tolist(), (path.name, name)
            stamps = [m._timestamp for m in msgs]
            assert np.allclose(frames.wall_s, stamps, atol=1e-5), (path.name, name)
