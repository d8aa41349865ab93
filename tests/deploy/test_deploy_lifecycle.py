"""``acr deploy``'s lifecycle against the simulator's true state: SIGTERM mid-mission sends every
vehicle home and leaves a readable recording; --dry-run never arms or moves anything; each
preflight refusal exits 2 with nothing armed; leader-link loss slows the CommNet, not the mission."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest
import yaml

from acr_flight.bridge.mesh import MeshHub
from acr_flight.config import load_config
from acr_flight.launch import free_base_port
from acr_flight.replay.recording import read_recording
from helpers import QUICK_WARMUP, ROOT, tlog_systems, write_policy


def _armed_or_moved(fleet) -> list[str]:
    """Agents whose true state is anything but on the ground, disarmed, at home."""
    out = []
    for i in range(fleet.cfg.fleet.num_agents):
        s = fleet.world.snapshot(i)
        home = fleet.world.vehicles[i].home
        if s["armed"] or s["alt_m"] > 0.01 or abs(s["x_m"] - home[0]) > 0.01 or abs(s["y_m"] - home[1]) > 0.01:
            out.append(f"uav_{i}: {s}")
    return out


def test_sigterm_mid_mission_holds_then_rtls_every_vehicle_and_closes_the_recording(sim_fleet, tmp_path):
    fleet = sim_fleet("ardupilot", seed=1, episode__num_steps=30, fleet__non_agent_failure_prob=0.0)
    policy = write_policy(tmp_path / "proposed.pt", "proposed", fleet.cfg)
    out = tmp_path / "out"
    briefing = tmp_path / "briefing.json"
    briefing.write_text(json.dumps({"users": fleet.world.users_xy.tolist()}))
    cmd = [
        sys.executable,
        "-m",
        "acr_flight.cli",
        "deploy",
        "--config",
        str(fleet.config_path),
        "--endpoints",
        ",".join(fleet.agents),
        "--watch",
        ",".join(fleet.watch),
        "--autopilot",
        "ardupilot",
        "--policy",
        str(policy),
        "--briefing",
        str(briefing),
        "--out",
        str(out),
        "--sim-lockstep",
        "--connect-timeout",
        "5",
    ]
    proc = subprocess.Popen(
        cmd,
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
        cwd=ROOT,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    lines: list[str] = []
    airborne = threading.Event()

    def read():
        for line in proc.stderr:
            lines.append(line)
            if "airborne" in line:
                airborne.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert airborne.wait(60), "".join(lines)
        time.sleep(0.2)  # into the first decision step (a lockstep step takes well under a second)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(90) == 130, "".join(lines)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    reader.join(5)
    assert json.loads((out / "summary.json").read_text())["steps"] < 30
    joined = "\n".join(t for row in read_recording(out / "mission.rrd")["/events"] for t in row["TextLog:text"])
    assert "interrupted by the operator: hold, then home" in joined, joined
    assert "all agents landed" in joined, joined
    for i, vehicle_events in enumerate(fleet.vehicle_events()[: fleet.cfg.fleet.num_agents]):
        assert any(e.endswith("-> LAND") for e in vehicle_events), (i, vehicle_events)
        assert "landed" in vehicle_events and not fleet.world.snapshot(i)["armed"], (i, vehicle_events)


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_dry_run_never_arms_or_moves_a_vehicle(sim_fleet, tmp_path, autopilot):
    fleet = sim_fleet(autopilot, seed=2)
    policy = write_policy(tmp_path / "proposed.pt", "proposed", fleet.cfg)
    rc, summary, setpoints = fleet.deploy(tmp_path / "out", policy, "--dry-run")
    assert rc == 0, summary.get("error")
    assert summary["dry_run"] and summary["setpoints_sent"] == 0 and summary["steps"] == 0
    assert not (tmp_path / "out" / "mission.png").exists()  # nothing flown, nothing drawn
    assert len(summary["would_send"]) == 2 * fleet.cfg.fleet.num_agents
    assert not [e for e in summary["events"] if e["kind"] in ("lost", "masked")], summary["events"]
    planned = [s for s in setpoints if s["via"] == "dry-run"]  # real moves alpha or beta from the centre
    assert all(abs(s["x_m"] - 1200) + abs(s["y_m"] - 1200) > 200 for s in planned), planned
    assert {s["via"] for s in setpoints} <= {"dry-run"}
    assert _armed_or_moved(fleet) == []
    assert all("armed" not in ev for ev in fleet.vehicle_events())


@pytest.mark.parametrize("scheme", ["proposed", "comp1"])
def test_a_dry_run_on_the_onnx_export_would_send_what_its_torch_policy_would(sim_fleet, tmp_path, scheme):
    """The dry run asks the actor protocol only, so an onnxruntime actor (a companion computer's)
    plans it too, and the same first moves as the torch policy it was exported from."""
    pytest.importorskip("onnxruntime")
    from acr_flight.learn.export import export_onnx

    fleet = sim_fleet("px4", seed=2)
    policy = write_policy(tmp_path / f"{scheme}.pt", scheme, fleet.cfg)
    export_onnx(policy, tmp_path / "onnx")
    plans = {}
    for name, path in (("torch", policy), ("onnx", tmp_path / "onnx")):
        rc, summary, _ = fleet.deploy(tmp_path / f"out-{name}", path, "--dry-run")
        assert rc == 0, summary.get("error")
        plans[name] = summary["would_send"]
    assert plans["onnx"] == plans["torch"] and len(plans["torch"]) == 2 * fleet.cfg.fleet.num_agents


@pytest.mark.parametrize("autopilot, backend", [("ardupilot", "ArduPilotGuided"), ("px4", "Px4Reposition")])
def test_without_autopilot_each_vehicle_is_flown_as_its_heartbeat_says(sim_fleet, tmp_path, autopilot, backend):
    fleet = sim_fleet(autopilot, seed=2)
    policy = write_policy(tmp_path / "proposed.pt", "proposed", fleet.cfg)
    rc, summary, _ = fleet.deploy(tmp_path / "out", policy, "--dry-run", autopilot=None)
    assert rc == 0, summary.get("error")
    m, k = fleet.cfg.fleet.num_agents, fleet.cfg.fleet.num_non_agents
    names = [f"uav_{i}" for i in range(m)] + [f"non_agent_{j}" for j in range(k)]
    assert summary["autopilots"] == dict.fromkeys(names, autopilot) and summary["autopilot"] is None
    take_offs = [line for line in summary["would_send"] if "take off" in line]
    assert len(take_offs) == m and all(f"({backend})" in line for line in take_offs), take_offs


@pytest.mark.parametrize("command", ["deploy", "mission run"])
def test_an_autopilot_override_the_heartbeat_contradicts_is_one_line_exit_2_nothing_armed(
    sim_fleet, tmp_path, capsys, command
):
    from acr_flight import cli

    fleet = sim_fleet("ardupilot", seed=2)
    policy = write_policy(tmp_path / "proposed.pt", "proposed", fleet.cfg)
    if command == "deploy":
        rc, summary, _ = fleet.deploy(tmp_path / "out", policy, autopilot="px4")
        assert summary["refused"], summary
    else:
        argv = ["mission", "run", str(fleet.config_path), "--policy", str(policy), "--out", str(tmp_path / "out"),
                "--endpoints", ",".join(fleet.agents), "--autopilot", "px4"]  # fmt: skip
        rc = cli.main(argv)
    err = capsys.readouterr().err
    expected = (
        f"uav_0 ({fleet.agents[0]}): --autopilot px4 given, but its HEARTBEAT says "
        "MAV_AUTOPILOT_ARDUPILOTMEGA (ardupilot)"
    )
    assert rc == 2 and expected in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert _armed_or_moved(fleet) == []


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_every_vehicle_behind_one_port_flies_picked_by_its_system_id(sim_fleet, tmp_path, autopilot):
    """`acr sim --one-port`: all seven vehicles send to one port, the bridge's entries are PORT#SYSID on one
    socket. Every agent is armed, flies and lands by its own commands, and each .tlog holds its own system."""
    fleet = sim_fleet(autopilot, seed=2, one_port=True, fleet__non_agent_failure_prob=0.0)
    policy = write_policy(tmp_path / "proposed.pt", "proposed", fleet.cfg)
    rc, summary, setpoints = fleet.deploy(tmp_path / "out", policy)
    assert rc == 0, summary.get("error")
    m = fleet.cfg.fleet.num_agents
    assert summary["steps"] == 4 and summary["unaccounted"] == []
    assert not [e for e in summary["events"] if e["kind"] in ("lost", "non_agents")], summary["events"]
    assert (tmp_path / "out" / "mission.png").stat().st_size > 10_000  # the files `acr mission run` writes
    assert {s["uav"] for s in setpoints} == set(range(m))
    for i, events in enumerate(fleet.vehicle_events()[:m]):
        assert any("armed" in e for e in events), (i, events)
        assert fleet.world.snapshot(i)["alt_m"] < 0.5 and not fleet.world.snapshot(i)["armed"], i
    for i, url in enumerate(fleet.agents + fleet.watch):
        name = f"uav_{i}" if i < m else f"non_agent_{i - m}"
        assert tlog_systems(tmp_path / "out" / f"{name}.tlog") == {i + 1, 245}, (name, url)


def test_a_url_without_sysid_where_several_vehicles_answer_is_refused_naming_them(tmp_path, capsys):
    """`acr agent --endpoint udpin:127.0.0.1:P` where the four vehicles of `acr sim --one-port` answer:
    exit 2, one line naming their system ids and the URL#SYSID to give; nothing armed."""
    from acr_flight import cli
    from acr_sim import Simulator

    cfg = load_config(fleet__num_agents=1)
    config = tmp_path / "mission.yaml"
    config.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
    base = free_base_port(1 + cfg.fleet.num_non_agents)
    url = f"udpin:127.0.0.1:{base}"
    world = Simulator(cfg, autopilot="px4", base_port=base, speedup=4, one_port=True).start()
    try:
        rc = cli.main(
            ["agent", "--uav", "0", "--endpoint", url, "--mesh", f"udpout:127.0.0.1:{world.mesh_port}"]
            + ["--policy", str(write_policy(tmp_path / "p.pt", "proposed", cfg)), "--config", str(config)]
            + ["--report", str(tmp_path / "a.jsonl")]
        )
        armed = [world.snapshot(i)["armed"] for i in range(cfg.fleet.num_agents)]
    finally:
        world.stop()
        world.close()
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    why = f"system ids 1, 2, 3, 4 answer there; pick one with {url}#SYSID, e.g. {url}#1"
    assert err == f"acr agent: refused, nothing armed: uav_0 ({url}): {why}"
    assert armed == [False]


def _airborne_elsewhere(fleet) -> None:
    """uav_1 is already flying, in a mode another pilot chose."""
    v = fleet.world.vehicles[1]
    fleet.world.advance(QUICK_WARMUP["ekf_ready_after_s"] + 0.5)  # it arms once its EKF is ready
    fleet.world.call(lambda: (v.set_mode("GUIDED"), v.arm(), v.takeoff(10.0)))
    fleet.world.advance(8.0)


REFUSALS = {
    "vehicle_missing": ({}, None, "no heartbeat within 2 s from: uav_3"),
    "no_gps_fix": ({"sim__gps_fix_losses": [{"vehicle": 2, "at_s": 0.0}]}, None, "uav_2: no 3D GPS fix"),
    "battery_below_reserve": (
        {"sim__battery_faults": [{"vehicle": 0, "at_s": 0.0, "drop_wh": 100.0}]},
        None,
        "uav_0: no usable battery above",
    ),
    "flying_in_another_mode": ({}, _airborne_elsewhere, "uav_1: already armed"),
    # the simulator reports its GPS noise as h_acc / v_acc: 3 m vertical, over half the 5 m separation
    "vertical_accuracy_too_poor": (
        {"sim__gps_noise_sigma_m": 3.0},
        None,
        "uav_0: vertical accuracy 3.0 m (h_acc/v_acc), over half the agents' 5 m vertical separation",
    ),
    # 2 m makes a 6 m arrival radius, over a quarter of 20 m moves
    "horizontal_accuracy_too_poor": (
        {"sim__gps_noise_sigma_m": 2.0, "actions__alpha_m": 20.0, "actions__beta_m": 14.0},
        None,
        "uav_3: horizontal accuracy 2.0 m (h_acc/v_acc) makes an arrival radius of 6.0 m, over 0.25 of the 20 m move",
    ),
    "policy_does_not_fit": ({}, None, "acr:"),
}


@pytest.mark.parametrize("refusal", list(REFUSALS))
def test_preflight_refusal_exits_2_with_nothing_armed(sim_fleet, tmp_path, capsys, refusal):
    overrides, setup, expected = REFUSALS[refusal]
    # warmed up within --ready-timeout, so that each refusal is for its own reason
    warm = {f"sim__{k}": v for k, v in QUICK_WARMUP.items()}
    fleet = sim_fleet("ardupilot", seed=4, **warm, **overrides)
    if setup is not None:
        setup(fleet)
    if refusal == "policy_does_not_fit":
        policy = write_policy(tmp_path / "three.pt", "proposed", load_config(fleet__num_agents=3))
    else:
        policy = write_policy(tmp_path / "proposed.pt", "proposed", fleet.cfg)
    if refusal == "vehicle_missing":
        fleet.agents[3] = f"udpin:127.0.0.1:{free_base_port(1)}"  # nothing sends there
    rc, summary, _ = fleet.deploy(tmp_path / "out", policy, "--connect-timeout", "2", "--ready-timeout", "10")
    err = capsys.readouterr().err
    assert rc == 2, (summary, err)
    assert expected in err + summary.get("error", ""), (summary, err)
    flying = {1} if refusal == "flying_in_another_mode" else set()
    for i in range(fleet.cfg.fleet.num_agents):
        assert fleet.world.snapshot(i)["armed"] == (i in flying), (i, fleet.vehicle_events()[i])


@pytest.mark.slow
def test_leader_link_loss_levels_slow_the_commnet_not_the_mission(sim_fleet, tmp_path):
    """0 / 10 / 30 / 50 % loss on the agents' radio mesh (a hub given with --mesh): every mission
    flies all its steps, more chunks miss the leader's deadline as the loss grows, and each step
    the leader decided on a partial or empty mean is counted."""
    missing = {}
    for loss in (0.0, 10.0, 30.0, 50.0):
        fleet = sim_fleet("ardupilot", seed=5, episode__num_steps=3, fleet__non_agent_failure_prob=0.0)
        policy = write_policy(tmp_path / "proposed.pt", "proposed", fleet.cfg)
        with MeshHub(loss_pct=loss, seed=1) as hub:
            rc, summary, _ = fleet.deploy(tmp_path / f"out-{loss:g}", policy, "--mesh", hub.url)
        assert rc == 0 and summary["steps"] == 3, summary.get("error")
        link = summary["leader_link"]
        missing[loss] = link["missing_at_deadline"]
        assert (hub.stats["dropped"] > 0) == (loss > 0), (loss, dict(hub.stats))
        assert link["received"] + link["missing_at_deadline"] == 3 * 3
        short = set(link["partial_mean_steps"]) | set(link["empty_mean_steps"])
        assert (len(short) > 0) == (missing[loss] > 0) and len(short) <= 3, link
        fleet.world.stop()
    assert missing[0.0] == 0 and missing[50.0] > missing[10.0], missing


@pytest.mark.parametrize(
    "change, expected",
    [
        ({"--lost-grace": "-1"}, "acr deploy: error: argument --lost-grace: must be at least 0, got -1"),
        ({"--endpoints": "udpin:127.0.0.1:14540"}, "acr: the config has 4 agents but 1 endpoints were given"),
        ({"--out": "{file}"}, "a file is in the way"),
    ],
    ids=["negative_lost_grace", "too_few_endpoints", "out_is_a_file"],
)
def test_bad_deploy_input_is_one_line_and_exit_2(tmp_path, capsys, change, expected):
    """Refused before any link opens: nothing listens on the endpoints given."""
    from acr_flight import cli

    policy = write_policy(tmp_path / "proposed.pt", "proposed", load_config(None))
    (tmp_path / "file").write_text("")
    base = free_base_port(4)
    flags = {
        "--autopilot": "px4",
        "--policy": str(policy),
        "--endpoints": ",".join(f"udpin:127.0.0.1:{base + i}" for i in range(4)),
        "--out": str(tmp_path / "out"),
    }
    flags |= {k: v.replace("{file}", str(tmp_path / "file")) for k, v in change.items()}
    argv = ["deploy"] + [x for flag in flags.items() for x in flag]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert expected in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
