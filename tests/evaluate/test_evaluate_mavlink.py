"""`acr evaluate --through-mavlink`: the schemes' episodes flown through the simulator and the
bridge, on the autopilot flavour asked for (`--autopilot`)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from acr_flight import cli, dialect
from acr_flight.config import load_config
from acr_flight.evaluation.through_mavlink import fly_episode
from acr_flight.learn.policy import load_policy
from helpers import write_policy

POLICIES = Path(__file__).resolve().parents[2] / "policies"


@pytest.mark.slow
@pytest.mark.skipif(not (POLICIES / "proposed.pt").exists(), reason="no shipped policies")
def test_through_mavlink_reports_both(tmp_path):
    out = tmp_path / "eval"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "acr_flight.cli",
            "evaluate",
            "--config",
            "mission_configs/paper.yaml",
            "--policies",
            str(POLICIES),
            "--episodes",
            "1",
            "--out",
            str(out),
            "--through-mavlink",
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=POLICIES.parent,
    )
    assert proc.returncode == 0, proc.stderr
    results = json.loads((out / "results.json").read_text())
    wire = results["proposed"]["through_mavlink"]
    assert len(wire["support_rate"]) == 40 and len(wire["users_per_uav"][0]) == 7
    assert wire["support_rate_difference"] == pytest.approx(
        [w - e for w, e in zip(wire["support_rate"], results["proposed"]["support_rate"])]
    )
    assert any(s > 0 for s in wire["support_rate"])
    report = (out / "report.md").read_text()
    assert "## Through MAVLink" in report and (out / "through_mavlink.png").is_file()
    assert "through_mavlink" not in results["greedy"]  # baselines run in the env only


def _tlog_messages(path: Path) -> list:
    log = dialect.connect(str(path))
    return list(iter(lambda: log.recv_match(), None))


@pytest.mark.parametrize("autopilot,mav_autopilot", [("ardupilot", 3), ("px4", 12)])  # MAV_AUTOPILOT_*
def test_an_episode_flies_the_flavour_asked_for(tmp_path, autopilot, mav_autopilot):
    """The vehicle's own HEARTBEATs in the link's .tlog name the autopilot asked for, and the bridge
    flew it with that stack's backend: ArduPilot by GUIDED setpoints, PX4 by DO_REPOSITION."""
    cfg = load_config(episode__num_steps=2, protocol__fixed_layout=True)
    policy = load_policy(write_policy(tmp_path / "proposed.pt", "proposed", cfg), cfg)
    result = fly_episode(cfg, policy, seed=1, autopilot=autopilot, tlog_dir=tmp_path)
    assert result.steps == 2
    msgs = _tlog_messages(tmp_path / "uav_0.tlog")
    beats = {m.autopilot for m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1}
    assert beats - {8} == {mav_autopilot}, beats  # 8: MAV_AUTOPILOT_INVALID, the bridge's own
    guided = any(m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT" for m in msgs)
    reposition = any(m.get_type() == "COMMAND_INT" and m.command == 192 for m in msgs)  # MAV_CMD_DO_REPOSITION
    assert (guided, reposition) == (autopilot == "ardupilot", autopilot == "px4")


@pytest.mark.slow
@pytest.mark.skipif(not (POLICIES / "proposed.pt").exists(), reason="no shipped policies")
def test_autopilot_ardupilot_is_recorded_in_results_meta_and_report(tmp_path):
    config = tmp_path / "short.yaml"
    config.write_text(yaml.safe_dump(load_config(episode__num_steps=2).model_dump(mode="json")))
    out = tmp_path / "eval"
    argv = ["evaluate", "--config", str(config), "--policies", str(POLICIES), "--episodes", "1", "--out", str(out)]
    assert cli.main([*argv, "--through-mavlink", "--autopilot", "ardupilot", "--no-progress"]) == 0
    results = json.loads((out / "results.json").read_text())
    assert {results[s]["through_mavlink"]["autopilot"] for s in ("proposed", "comp1", "comp2")} == {"ardupilot"}
    assert json.loads((out / "meta.json").read_text())["through_mavlink_autopilot"] == "ardupilot"
    assert "on the simulator's ardupilot flavour" in (out / "report.md").read_text()


def test_autopilot_without_through_mavlink_is_one_line_and_exit_2(tmp_path, capsys):
    rc = cli.main(["evaluate", "--episodes", "1", "--out", str(tmp_path / "e"), "--autopilot", "ardupilot"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "--autopilot" in err, err
