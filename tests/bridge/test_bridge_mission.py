"""`acr mission run` end to end, its recording read back with rerun's reader, and a lost leader."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from acr_flight import dialect, model
from acr_flight.bridge import lifecycle
from acr_flight.bridge.mission import Endpoints, Mission
from acr_flight.config import load_config
from acr_flight.launch import free_base_port, sim_mesh_url, start_simulator, stop_process
from acr_flight.learn.export import export_onnx
from acr_flight.learn.networks import build_nets
from acr_flight.learn.policy import save_policy
from acr_flight.replay.recording import read_recording
from acr_flight.resources import shipped_policy
from helpers import tlog_messages

#: Holds a sitecustomize that has a process write the packages it imported as it exits.
MODULES_PROBE = Path(__file__).parent / "modules_probe"


def _policy(tmp_path, scheme: str, cfg) -> str:
    """A policy file for the config (untrained weights: the wiring is what is tested here)."""
    p = model.MdpParams.from_config(cfg)
    path = tmp_path / f"{scheme}.pt"
    save_policy(path, scheme, build_nets(scheme, model.obs_dim(p)), p)
    return str(path)


@pytest.mark.slow
@pytest.mark.parametrize("scheme", ["proposed", "comp1"])
def test_mission_run_writes_summary_and_recording(tmp_path, scheme):
    cfg = load_config(episode__num_steps=5, sim__gps_noise_sigma_m=1.0)
    config = tmp_path / "mission.yaml"
    config.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
    out = tmp_path / "run"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "acr_flight.cli",
            "mission",
            "run",
            str(config),
            "--scheme",
            scheme,
            "--policy",
            _policy(tmp_path, scheme, cfg),
            "--out",
            str(out),
            "--seed",
            "4",
        ],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 5
    assert (out / "mission.png").stat().st_size > 10_000
    assert len(summary["agent_xy"]) == 5 and len(summary["agent_xy"][0]) == 4
    for key in ("support_rate", "mean_resolution", "users_per_agent", "leader"):
        assert len(summary[key]) == 5, key
    assert len(summary["energy_wh"]) == 4 and all(e > 0 for e in summary["energy_wh"])
    assert summary["events"] and all({"kind", "step", "uav", "text"} <= set(e) for e in summary["events"])
    assert any(e["kind"] == "landed" for e in summary["events"]) and summary["unaccounted"] == []
    assert len(set(summary["leader"])) == 1 and 0 <= summary["leader"][0] < 4
    link = summary["leader_link"]  # the three members' embeddings every step: each arrived or counted missing
    assert link["received"] + link["missing_at_deadline"] == 3 * 5 and link["received"] > 0
    assert link["partial_means"] == len(link["partial_mean_steps"]) <= 5
    assert len(summary["energy_measured_wh"]) == 5 and all(len(s) == 4 for s in summary["energy_measured_wh"])
    # each agent's tolerances, from the 1 m GPS noise the simulator reports as h_acc / v_acc
    assert summary["tolerances"] == {
        f"uav_{i}": {
            "arrival_m": 3.0,
            "altitude_m": 2.5,  # 3 m, capped at half the 5 m vertical separation
            "fence_margin_m": 3.0,
            "source": "h_acc/v_acc",
            "horizontal_sigma_m": 1.0,
            "vertical_sigma_m": 1.0,
        }
        for i in range(4)
    }
    for i in range(4):  # every vehicle link's telemetry log, readable by pymavlink
        tlog = dialect.connect(str(out / f"uav_{i}.tlog"))
        kinds = {m.get_type() for m in iter(lambda: tlog.recv_match(), None)}
        assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "COMMAND_LONG", "COMMAND_ACK"} <= kinds, kinds
    rec = read_recording(out / "mission.rrd")
    for entity in (
        "/map/geo/bounds",
        "/map/geo/users",
        "/map/geo/uav/uav_0",
        "/map/geo/uav/non_agent_2",
        "/map/geo/coverage",
        "/map/geo/trail/uav_3",
        "/map/geo/leader_link",
        "/plots/support_rate",
        "/plots/battery",
        "/actions/uav_3",
    ):
        assert entity in rec, entity
    logged = [row["Scalars:scalars"][0] for row in rec["/plots/support_rate"] if "Scalars:scalars" in row]
    assert logged == pytest.approx(summary["support_rate"])
    agents = [[r for r in rec[f"/map/geo/uav/uav_{i}"] if r.get("Points2D:positions")][-1] for i in range(4)]
    agents = [row["Points2D:positions"][0] for row in agents]
    assert len(agents) == 4 and all(0 <= x <= 2400 and 0 <= y <= 2400 for x, y in agents)


def test_mission_refuses_a_policy_for_another_fleet(tmp_path):
    small = load_config(fleet__num_agents=2)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "acr_flight.cli",
            "mission",
            "run",
            "--scheme",
            "comp2",
            "--policy",
            _policy(tmp_path, "comp2", small),
            "--out",
            str(tmp_path / "x"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "num_agents=2" in proc.stderr and "num_agents=4" in proc.stderr


@pytest.mark.slow
def test_leader_lost_mid_mission_is_replaced_within_a_step(sim_world, tmp_path):
    seed = 6
    leader = int(np.random.default_rng(seed).integers(4))  # the mission draws its leader first
    cfg, _, agents, watch, mesh = sim_world(
        seed=1, sim_args=("--link-cut", f"{leader}:200"), episode__num_steps=6, fleet__non_agent_failure_prob=0.0
    )
    from acr_flight.learn.policy import load_policy

    policy = load_policy(_policy(tmp_path, "proposed", cfg), cfg)
    mission = Mission(cfg, policy, Endpoints(agents, watch, mesh, lockstep=True), seed=seed)
    try:
        result = lifecycle.run(mission, land=False)
    finally:
        mission.close()
    assert result.steps == 6
    assert result.leader[0] == leader
    cut_step = next(t for t, lead in enumerate(result.leader) if lead != leader)
    assert all(lead != leader for lead in result.leader[cut_step:])
    assert any(e["kind"] == "lost" and e["uav"] == f"uav_{leader}" for e in result.events), result.events
    assert any("takes over as leader" in e["text"] for e in result.events)
    assert all(counts[leader] == 0 for counts in result.users_per_agent[cut_step:])


def _probed(env: dict, modules_dir: Path) -> dict:
    """``env`` for processes that write, as they exit, the packages they imported to ``modules_dir``."""
    modules_dir.mkdir()
    path = os.pathsep.join([str(MODULES_PROBE), *filter(None, [env.get("PYTHONPATH")])])
    return {**env, "PYTHONPATH": path, "ACR_MODULES_DIR": str(modules_dir)}


def _agent_packages(modules_dir: Path) -> list[set[str]]:
    """The packages each ``acr agent`` process had imported when it exited."""
    dumps = [json.loads(f.read_text()) for f in modules_dir.glob("*.json")]
    return [set(d["packages"]) for d in dumps if d["argv"][1:2] == ["agent"]]


#: What an agent on onnxruntime must never import.
NOT_ONBOARD = {"torch", "gymnasium", "pettingzoo", "rerun", "onnx"}


def test_agent_refuses_a_vehicle_whose_heartbeat_contradicts_its_autopilot_in_one_line(tmp_path, capsys):
    """`acr agent --autopilot px4` on an ArduPilot vehicle: exit 2, one line naming the vehicle, its
    URL and what its HEARTBEAT says; it never armed."""
    from acr_flight import cli

    cfg = load_config(fleet__num_agents=1)
    config = tmp_path / "mission.yaml"
    config.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
    base = free_base_port(1 + cfg.fleet.num_non_agents)
    sim = start_simulator(str(config), base, 0, "ardupilot", speedup=5)
    url = f"udpin:127.0.0.1:{base}"
    try:
        rc = cli.main(
            ["agent", "--uav", "0", "--endpoint", url, "--mesh", sim_mesh_url(base), "--autopilot", "px4"]
            + ["--policy", _policy(tmp_path, "proposed", cfg), "--config", str(config)]
            + ["--report", str(tmp_path / "a.jsonl"), "--tlog", str(tmp_path / "uav_0.tlog")]
        )
    finally:
        stop_process(sim)
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert err == (
        f"acr agent: refused, nothing armed: uav_0 ({url}): --autopilot px4 given, but its HEARTBEAT says "
        "MAV_AUTOPILOT_ARDUPILOTMEGA (ardupilot)"
    )
    rows = [json.loads(line) for line in (tmp_path / "a.jsonl").read_text().splitlines()]
    assert [r["t"] for r in rows] == ["end"] and rows[0]["airborne_wall_s"] is None  # not one step, never airborne
    sent = [m.get_type() for m in tlog_messages(tmp_path / "uav_0.tlog") if m.get_srcSystem() == 245]
    assert "COMMAND_LONG" not in sent, sent  # nothing asked of the vehicle, least of all to arm


@pytest.mark.slow
def test_onnx_agent_flies_without_importing_torch(tmp_path):
    """`acr agent --policy EXPORT_DIR` flies a two-step mission of one agent against `acr sim`; the
    packages its process had imported when it exited include onnxruntime and none of torch's world."""
    cfg = load_config(fleet__num_agents=1, episode__num_steps=2)
    config = tmp_path / "mission.yaml"
    config.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
    export_onnx(_policy(tmp_path, "proposed", cfg), tmp_path / "onnx")
    base = free_base_port(1 + cfg.fleet.num_non_agents)
    sim = start_simulator(str(config), base, 0, "px4", speedup=10)
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "acr_flight.cli", "agent", "--uav", "0", "--endpoint", f"udpin:127.0.0.1:{base}"]
            + ["--mesh", sim_mesh_url(base), "--autopilot", "px4"]
            + ["--policy", str(tmp_path / "onnx"), "--config", str(config), "--report", str(tmp_path / "a.jsonl")],
            capture_output=True,
            text=True,
            timeout=240,
            env=_probed(dict(os.environ), tmp_path / "modules"),
        )
    finally:
        stop_process(sim)
    assert proc.returncode == 0, proc.stderr
    rows = [json.loads(line) for line in (tmp_path / "a.jsonl").read_text().splitlines()]
    assert [r["t"] for r in rows] == [1, 2, 3, "end"] and all(isinstance(r["action"], int) for r in rows[:2])
    (packages,) = _agent_packages(tmp_path / "modules")
    assert "onnxruntime" in packages and not NOT_ONBOARD & packages


@pytest.mark.slow
@pytest.mark.parametrize("runtime", ["torch", "onnxruntime"])
def test_distributed_agents_fly_as_separate_processes(tmp_path, runtime):
    """One `acr agent` process per UAV: embeddings cross process boundaries over the MAVLink mesh.

    With an `acr export --onnx` folder as the policy, each agent process runs onnxruntime and, as the
    packages it had imported when it exited show, never imports torch (nor gymnasium, rerun, onnx).
    """
    cfg = load_config(episode__num_steps=4)
    config = tmp_path / "mission.yaml"
    config.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
    out = tmp_path / "run"
    policy = _policy(tmp_path, "proposed", cfg)
    env = dict(os.environ)
    if runtime == "onnxruntime":
        export_onnx(policy, tmp_path / "onnx")
        policy = str(tmp_path / "onnx")
        env = _probed(env, tmp_path / "modules")
    proc = subprocess.Popen(
        [sys.executable, "-m", "acr_flight.cli", "mission", "run", str(config), "--scheme", "proposed"]
        + ["--policy", policy, "--out", str(out), "--distributed", "--speedup", "10"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        _, err = proc.communicate(timeout=240)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)  # Ctrl-C: acr stops its agents and its simulator
        _, err = proc.communicate(timeout=60)
        pytest.fail(f"the mission outlasted 240 s: {err[-2000:]}")
    assert proc.returncode == 0, err
    if runtime == "onnxruntime":
        agents = _agent_packages(tmp_path / "modules")
        assert len(agents) == 4
        assert all("onnxruntime" in packages and not NOT_ONBOARD & packages for packages in agents)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 4
    assert all(len(summary["users_per_agent"][t]) == 4 for t in range(4))
    assert sorted(summary["tolerances"]) == [f"uav_{i}" for i in range(4)]  # each agent's own, from its report
    assert {t["source"] for t in summary["tolerances"].values()} == {"h_acc/v_acc"}
    link = summary["leader_link"]  # every embedding arrived or was counted missing (the host is loaded)
    assert link["received"] + link["missing_at_deadline"] == 3 * 4 and link["received"] > 0
    for i in range(4):  # each agent process wrote its own report
        lines = (out / f"agent_{i}.jsonl").read_text().splitlines()
        assert len(lines) == 4 + 2  # four steps, the look after the last, the closing record
    assert "/plots/support_rate" in read_recording(out / "mission.rrd")


@pytest.mark.slow
def test_onnx_agents_fly_the_torch_actions_step_for_step_in_lockstep(tmp_path):
    """The shipped proposed policy and its ONNX export fly the same lockstep mission (same seed, same
    simulator world): the actions are equal at every step, the leader's CommNet on the members' messages
    as it crossed the MAVLink leader link included."""
    cfg = load_config(episode__num_steps=6)
    config = tmp_path / "mission.yaml"
    config.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
    export_onnx(shipped_policy("proposed"), tmp_path / "onnx")
    summaries = []
    for name, policy in (("torch", shipped_policy("proposed")), ("onnx", tmp_path / "onnx")):
        proc = subprocess.run(
            [sys.executable, "-m", "acr_flight.cli", "mission", "run", str(config), "--policy", str(policy)]
            + ["--out", str(tmp_path / name), "--seed", "3"],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert proc.returncode == 0, proc.stderr
        summaries.append(json.loads((tmp_path / name / "summary.json").read_text()))
    on_torch, on_onnx = summaries
    for summary in summaries:  # both flew the whole mission with every agent and every message
        assert summary["steps"] == 6 and summary["leader_link"]["missing_at_deadline"] == 0
        assert not [e for e in summary["events"] if "lost" in e], summary["events"]
    assert on_onnx["leader"] == on_torch["leader"]
    assert on_onnx["actions"] == on_torch["actions"]
    assert len({a for step in on_torch["actions"] for a in step}) > 1  # not one action everywhere
