"""``acr mission run --distributed`` writes what the central run writes: the same files, summary keys
and events (each fleet-wide one once, at the step it happened), the non-agents' tracks in the
recording; and Ctrl-C leaves the summary and the recording, as the central run's does."""

from __future__ import annotations

import json
import signal
from collections import Counter
from pathlib import Path

import pytest
import yaml

from acr_flight import model
from acr_flight.bridge.onboard import merge_reports
from acr_flight.config import load_config
from acr_flight.replay.recording import MissionRecorder, read_recording
from helpers import AcrRun, acr, assert_left_nothing, tlog_messages

#: Only the distributed run writes these: each agent's report and log.
AGENT_FILES = ("agent_*.jsonl", "agent_*.log")
#: Events that depend on the host's load, not on the mission (the central loop's late arrivals,
#: what a vehicle says of itself, a dropped command).
TIMING_KINDS = {"late", "vehicle_says", "failsafe_warning", "command"}


def _row(
    t: int,
    uav: int,
    wall_s: float,
    *,
    action: int | None,
    leader: int,
    alive=True,
    ended_alive=True,
    non_agent_alive=True,
):
    """One step of an agent's report as ``OnboardAgent.step`` writes it (two users, one non-agent)."""
    return {
        "t": t,
        "uav": uav,
        "wall_s": wall_s,
        "x_m": 1200.0 + 100 * uav,
        "y_m": 1200.0,
        "res_idx": 0,
        "battery_wh": 50.0,
        "consumed_wh": 10.0 * t,
        "alive": alive,
        "ended_alive": ended_alive,
        "e_b_wh": 1.0,
        "e_c_wh": 0.1,
        "leader": leader,
        "peers_heard": [0, 1],
        "non_agent_xy": [[300.0, 300.0]],
        "non_agent_alive": [non_agent_alive],
        "non_agent_known": [0],
        "user_xy": [[1200.0, 1210.0], [1300.0, 1190.0]],
        "action": action,
    }


def _end(uav: int, wall_s: float, events: list[dict], setpoint_wall_s: float) -> dict:
    """An agent's closing record as ``OnboardAgent.close`` writes it, landed."""
    name = f"uav_{uav}"
    return {
        "t": "end",
        "uav": uav,
        "wall_s": wall_s,
        "events": events,
        "leader_link": {"sent_chunks": 2, "received": 1, "partial_mean_steps": []},
        "tolerances": None,
        "taken_over": [],
        "setpoints": [dict(uav=uav, x_m=1.0, y_m=2.0, alt_m=50.0, via="goto", wall_s=setpoint_wall_s, clamped=False)],
        "links": {
            "battery": {"mapping": "as read", "source": {name: "battery_remaining"}, "capacity_mah": {name: 5000}},
            "camera": {name: "MAVLink camera, component 100"},
            "autopilots": {name: "px4"},
            "tlogs": [f"{name}.tlog"],
            "rejected_signature": 0,
        },
        "airborne_wall_s": 5.0 + uav,
        "came_home": True,
        "unaccounted": [],
    }


def _event(kind: str, step: int | None, uav: str | None, text: str, wall_s: float) -> dict:
    return {"kind": kind, "step": step, "uav": uav, "text": text, "wall_s": wall_s}


def test_merged_reports_say_each_fleet_event_once_at_the_step_it_happened(tmp_path):
    """Two agents, two steps: the leader uav_0 goes home on its reserve as step 2 opens, and the
    agents log the handover at different steps; the non-agent fails during step 2. The merge says the handover once,
    at step 2, after the battery event, nothing at the look after the last step, and puts every
    step and event in the recording at the wall time it happened."""
    cfg = load_config(fleet__num_agents=2, fleet__num_non_agents=1, users__num_users=2, episode__num_steps=2)
    handover = "leader uav_0 out, uav_1 takes over as leader"
    reports = []
    for uav in (0, 1):
        rows = [
            _row(1, uav, 10.0 + uav / 10, action=1, leader=0),
            _row(2, uav, 20.0 + uav / 10, action=2 if uav else None, leader=1, alive=uav == 1),
            _row(
                3,
                uav,
                30.0 + uav / 10,
                action=None,
                leader=1,
                alive=uav == 1,
                ended_alive=uav == 1,
                non_agent_alive=False,
            ),
        ]
        camera = _event("camera", None, f"uav_{uav}", "camera: MAVLink camera, component 100", 1.0 + uav / 2)
        seen = (2, 20.0) if uav == 0 else (3, 30.1)  # uav_1 heard of it only at the look after the last step
        events = [camera, _event("leader", seen[0], None, handover, seen[1])]
        if uav == 0:
            events.insert(1, _event("battery", 2, "uav_0", "battery at reserve: RTL, masked", 20.0))
        path = tmp_path / f"agent_{uav}.jsonl"
        path.write_text("".join(json.dumps(r) + "\n" for r in [*rows, _end(uav, 40.0 + uav, events, 12.0 - uav)]))
        reports.append(path)
    recorder = MissionRecorder(tmp_path / "mission.rrd", model.MdpParams.from_config(cfg))
    watched = {
        "battery": {"mapping": "as read", "source": {}, "capacity_mah": {}},
        "camera": {},
        "autopilots": {"non_agent_0": "px4"},
        "tlogs": ["non_agent_0.tlog"],
        "rejected_signature": 0,
    }
    merged = merge_reports(cfg, reports, recorder, leader=0, links=[watched])
    summary = merged.summary()
    assert [(e["kind"], e["step"], e["uav"]) for e in summary["events"]] == [
        ("camera", None, "uav_0"),
        ("camera", None, "uav_1"),
        ("airborne", None, None),
        ("leader", 0, None),
        ("battery", 2, "uav_0"),
        ("leader", 2, None),
        ("non_agent_failed", 2, "non_agent_0"),
        ("landed", 2, None),
    ]
    assert [e["text"] for e in summary["events"] if e["kind"] == "leader"] == ["leader is uav_0", handover]
    assert summary["steps"] == 2 and summary["leader"] == [0, 1] and summary["unaccounted"] == []
    assert summary["agent_alive"] == [[True, True], [False, True]]
    assert summary["autopilots"] == {"uav_0": "px4", "uav_1": "px4", "non_agent_0": "px4"}
    assert summary["tlogs"] == ["non_agent_0.tlog", "uav_0.tlog", "uav_1.tlog"]
    assert summary["leader_link"] == {"sent_chunks": 4, "received": 2}
    assert [s.uav for s in merged.setpoints] == [1, 0]  # in the order sent
    assert [s.wall_s for s in recorder.steps] == [20.0, 30.0]  # each step where it ended
    assert [w for _, w, _ in recorder.events] == [1.0, 1.5, 6.0, 10.0, 20.0, 20.1, 30.0, 41.0]


def _config(tmp_path: Path, **overrides) -> Path:
    cfg = load_config(fleet__non_agent_failure_prob=0.0, **overrides)
    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
    return path


def _mission_run(config: Path, out: Path, *extra: str) -> list[str]:
    """``acr mission run``'s arguments for the shipped proposed policy on seed 3."""
    return ["mission", "run", str(config), "--scheme", "proposed", "--out", str(out), "--seed", "3", *extra]


def _files(out: Path) -> set[str]:
    agents = {p.name for pattern in AGENT_FILES for p in out.glob(pattern)}
    return {p.name for p in out.iterdir()} - agents


def _non_agent_tracks(rrd: Path, k: int) -> dict[str, int]:
    """Per non-agent, the fixes of its track in the recording's 3-D view (the flight layer: its .tlog)."""
    rec = read_recording(rrd)
    return {f"non_agent_{j}": len(rec.get(f"/world/scene/uav/non_agent_{j}", [])) for j in range(k)}


def _vehicle_frames_signed(tlog: Path) -> bool:
    """Whether every HEARTBEAT the autopilot (not the bridge) sent in a .tlog is signed, and there were some."""
    from acr_flight.mavlink.frames import mav

    flags = [
        m.get_msgbuf()[2] & mav.MAVLINK_IFLAG_SIGNED
        for m in tlog_messages(tlog)
        if m.get_type() == "HEARTBEAT" and m.autopilot != mav.MAV_AUTOPILOT_INVALID  # a ground station's is INVALID
    ]
    return bool(flags) and all(flags)


@pytest.mark.slow
def test_the_distributed_run_writes_what_the_central_run_writes(tmp_path):
    """Both signed with a key file: the simulator and every agent they start sign with it, and the
    key shows in no file, no log and no command line of theirs."""
    steps = 3
    config = _config(tmp_path, episode__num_steps=steps)
    k = load_config(config).fleet.num_non_agents
    key = bytes(range(32))
    key_file = tmp_path / "mission.key"
    key_file.write_text(key.hex())
    central, distributed = tmp_path / "central", tmp_path / "distributed"
    signed = ("--signing-key-file", str(key_file))
    runs = {
        central: _mission_run(config, central, *signed),
        distributed: _mission_run(config, distributed, "--distributed", "--speedup", "10", *signed),
    }
    for out, cmd in runs.items():
        proc = acr(*cmd, timeout=400)
        assert proc.returncode == 0, f"{out.name}: {proc.stderr[-3000:]}"
        assert _vehicle_frames_signed(out / "uav_0.tlog"), out.name
        for f in [*out.iterdir(), "stdout", "stderr"]:
            data = f.read_bytes() if isinstance(f, Path) else getattr(proc, f).encode()
            assert key not in data and key.hex().encode() not in data, f
    assert _files(central) == _files(distributed)
    assert {f"agent_{i}.jsonl" for i in range(4)} <= {p.name for p in distributed.iterdir()}
    assert {"summary.json", "mission.rrd", "mission.png", "setpoints.json", "non_agent_0.tlog"} <= _files(central)
    summaries = {out: json.loads((out / "summary.json").read_text()) for out in runs}
    assert set(summaries[distributed]) == set(summaries[central]) | {"distributed"}
    assert summaries[distributed]["distributed"] is True
    for out, summary in summaries.items():
        assert summary["steps"] == steps, out.name
        said = Counter((e["kind"], e["step"], e["uav"]) for e in summary["events"])
        assert [e for e, n in said.items() if n > 1] == [], f"{out.name}: said more than once"
        assert all(e["step"] is None or 0 <= e["step"] <= steps for e in summary["events"]), summary["events"]
        assert {"camera", "airborne", "leader", "landed"} <= {e["kind"] for e in summary["events"]}, out.name
        names = [f"uav_{i}" for i in range(4)] + [f"non_agent_{j}" for j in range(k)]
        assert list(summary["autopilots"]) == names, out.name
        assert len(summary["tlogs"]) == 4 + k and summary["unaccounted"] == []
    kinds = [{e["kind"] for e in summaries[out]["events"]} - TIMING_KINDS for out in runs]
    assert kinds[0] == kinds[1]
    for out in runs:
        tracks = _non_agent_tracks(out / "mission.rrd", k)
        assert all(n > steps for n in tracks.values()), f"{out.name}: {tracks}"  # fixes at telemetry rate
        setpoints = json.loads((out / "setpoints.json").read_text())
        assert {s["uav"] for s in setpoints} == set(range(4)), out.name
        assert [s["wall_s"] for s in setpoints] == sorted(s["wall_s"] for s in setpoints)


@pytest.mark.slow
def test_ctrl_c_mid_distributed_run_brings_every_agent_home_and_writes_the_summary_and_the_recording(tmp_path):
    """Ctrl-C as the mission flies: exit 130 once every agent has come home, with summary.json
    (interrupted, the emergency said once), setpoints.json and mission.rrd written and no
    mission.png, as the central run on Ctrl-C; every agent process wrote its closing record."""
    config = _config(tmp_path, episode__num_steps=30)
    out = tmp_path / "run"
    run = AcrRun(*_mission_run(config, out, "--distributed", "--speedup", "10"))
    try:
        stepped = lambda _: any('"t": 1,' in p.read_text() for p in out.glob("agent_*.jsonl"))  # noqa: E731
        run.wait_until(stepped, 240, "an agent's first step")
        run.signal(signal.SIGINT)
        assert run.wait(240) == 130, run.stderr[-3000:]
        assert_left_nothing(run)
    finally:
        run.kill()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["distributed"] is True and summary["steps"] < 30
    emergencies = [e for e in summary["events"] if e["kind"] == "emergency"]
    assert [e["text"] for e in emergencies] == ["interrupted by the operator: hold, then home"], emergencies
    assert any(e["kind"] == "landed" for e in summary["events"]), summary["events"]
    assert (out / "setpoints.json").exists() and not (out / "mission.png").exists()
    assert "/plots/support_rate" in read_recording(out / "mission.rrd")
    for i in range(4):
        rows = [json.loads(line) for line in (out / f"agent_{i}.jsonl").read_text().splitlines()]
        assert rows[-1]["t"] == "end" and rows[-1]["came_home"], rows[-1]
