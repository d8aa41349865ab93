"""acr evaluate: results.json in docs/interfaces.md's form, the report, the figures, exit codes."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from acr_flight import model
from acr_flight.actor import SCHEMES
from acr_flight.config import load_config
from acr_flight.evaluation.baselines import BASELINES
from acr_flight.evaluation.evaluate import evaluate
from acr_flight.learn.networks import build_nets
from acr_flight.learn.policy import save_policy

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "mission_configs" / "paper.yaml"
SHIPPED = ROOT / "policies"
FIGURES = ("users_per_uav.png", "resolution_support.png", "behaviour.png")


def untrained_policies(folder: Path, cfg) -> Path:
    p = model.MdpParams.from_config(cfg)
    folder.mkdir(parents=True, exist_ok=True)
    for scheme in SCHEMES:
        save_policy(folder / f"{scheme}.pt", scheme, build_nets(scheme, model.obs_dim(p)), p)
    return folder


def test_results_json_keys_and_shapes(tmp_path):
    cfg = load_config(None, episode__num_steps=6)
    _, meta = evaluate(cfg, untrained_policies(tmp_path / "pol", cfg), episodes=2, out=tmp_path / "out", progress=False)
    data = json.loads((tmp_path / "out" / "results.json").read_text())
    for name in SCHEMES + BASELINES:
        r = data[name]
        assert len(r["support_rate"]) == len(r["mean_resolution"]) == 6
        assert np.asarray(r["users_per_uav"]).shape == (6, 7)
        assert all(0 <= v <= 1 for v in r["support_rate"])
        assert isinstance(r["fraction_of_planner"], float)
    assert data["planner"]["fraction_of_planner"] == pytest.approx(1.0)
    assert set(data) == set(SCHEMES + BASELINES)  # nothing but controller entries
    assert meta["skipped"] == [] and json.loads((tmp_path / "out" / "meta.json").read_text())["episodes"] == 2
    for f in FIGURES:
        assert (tmp_path / "out" / f).stat().st_size > 1000


def test_missing_policy_is_skipped_with_a_warning(tmp_path):
    cfg = load_config(None, episode__num_steps=3)
    pol = untrained_policies(tmp_path / "pol", cfg)
    (pol / "comp1.pt").unlink()
    evaluate(cfg, pol, episodes=1, out=tmp_path / "out", progress=False)
    data = json.loads((tmp_path / "out" / "results.json").read_text())
    assert "comp1" not in data and "proposed" in data
    assert "comp1: no" in (tmp_path / "out" / "report.md").read_text()


def acr(*args):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "acr_flight.cli", "evaluate", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=300,
    )


def test_two_episode_run_on_the_shipped_policies(tmp_path):
    shipped = [s for s in SCHEMES if (SHIPPED / f"{s}.pt").is_file()]
    if not shipped:
        pytest.skip(f"no shipped policies in {SHIPPED} yet")
    proc = acr(
        "--config", str(PAPER), "--policies", str(SHIPPED), "--episodes", "2", "--out", str(tmp_path), "--no-progress"
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "results.json").read_text())
    assert set(data) == set(shipped) | set(BASELINES)
    assert "Ours beside the paper" in (tmp_path / "report.md").read_text()
    for f in FIGURES:
        assert (tmp_path / f).is_file()


def test_bad_policies_dir_exits_2(tmp_path):
    proc = acr(
        "--config",
        str(PAPER),
        "--policies",
        str(tmp_path / "nowhere"),
        "--episodes",
        "1",
        "--out",
        str(tmp_path / "out"),
    )
    assert proc.returncode == 2
    assert "--policies" in proc.stderr and "not a directory" in proc.stderr


def test_corrupt_policy_file_exits_2(tmp_path):
    (tmp_path / "proposed.pt").write_bytes(b"not a policy")
    proc = acr("--config", str(PAPER), "--policies", str(tmp_path), "--episodes", "1", "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "proposed.pt" in proc.stderr


def test_training_runs_give_the_training_figure(tmp_path):
    """Training curves come through acr_flight.plots from `acr train` run folders (metrics.csv)."""
    run = tmp_path / "run_comp2"
    run.mkdir()
    header = [
        "iteration",
        "episode_reward_total",
        "episode_reward_agent0",
        "episode_reward_agent1",
        "episode_reward_agent2",
        "episode_reward_agent3",
        "critic_loss",
        "actor_loss",
        "epsilon",
        "support_rate",
        "episodes",
    ]
    rows = [",".join(str(v) for v in (i, 10 * i, i, i, i, i, 1.0 / (i + 1), 0.0, 0.3, 0.5, 2)) for i in range(20)]
    (run / "metrics.csv").write_text(",".join(header) + "\n" + "\n".join(rows) + "\n")
    (run / "policy.json").write_text('{"scheme": "comp2"}')
    cfg = load_config(None, episode__num_steps=2)
    evaluate(cfg, tmp_path, episodes=1, out=tmp_path / "out", training_runs=[run], progress=False)
    report = (tmp_path / "out" / "report.md").read_text()
    for png in ("reward_total.png", "loss.png", "reward_per_agent.png"):
        assert (tmp_path / "out" / png).is_file() and png in report


def test_out_pointing_at_a_file_is_one_line_and_exit_2(tmp_path, capsys):
    from acr_flight.cli import main

    (tmp_path / "taken").write_text("")
    assert main(["evaluate", "--episodes", "1", "--out", str(tmp_path / "taken"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err == f"acr: --out {tmp_path / 'taken'}: a file is in the way (expected a folder)\n"
