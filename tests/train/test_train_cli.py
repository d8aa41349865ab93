"""``acr train`` end to end in a subprocess: outputs, resume, reproducibility, Ctrl-C."""

import csv
import json
import signal
import subprocess
import sys
import time

import pytest
import torch

from helpers import ROOT, acr

SMALL = ["--num-envs", "2", "--batch-size", "16", "--buffer-size", "4000", "--learning-starts", "50", "--no-progress"]


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def _train(out, scheme, iterations, *extra):
    return acr(
        "train",
        "--scheme",
        scheme,
        "--config",
        ROOT / "mission_configs/paper.yaml",
        "--out",
        out,
        "--iterations",
        iterations,
        "--seed",
        "3",
        *SMALL,
        *extra,
    )


@pytest.mark.slow
def test_short_run_writes_everything_and_resume_reproduces_a_straight_run(tmp_path):
    straight, split = tmp_path / "straight", tmp_path / "split"
    r = _train(straight, "proposed", 300)
    assert r.returncode == 0, r.stderr
    for name in (
        "metrics.csv",
        "reward_total.png",
        "loss.png",
        "reward_per_agent.png",
        "policy.pt",
        "policy.json",
        "checkpoint.pt",
    ):
        assert (straight / name).stat().st_size > 0, name
    rows = _rows(straight / "metrics.csv")
    assert [int(r["iteration"]) for r in rows] == [100, 200, 300]
    assert {
        "episode_reward_total",
        "episode_reward_agent3",
        "critic_loss",
        "actor_loss",
        "epsilon",
        "support_rate",
    } <= set(rows[0])
    card = json.loads((straight / "policy.json").read_text())
    assert card["scheme"] == "proposed" and card["iterations"] == 300 and card["seed"] == 3
    assert card["obs_dim"] == 138 and card["num_agents"] == 4 and len(card["config_digest"]) == 16
    assert len(card["test_protocol"]["support_rate"]) == 40
    heldout = card["heldout_validation_support_rate_mean_t20_40"]
    assert heldout["seed"] == 20_003 and 0 <= heldout["value"] <= 1
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    if head.returncode == 0:  # a git checkout (CI's is one): the card names its commit
        assert card["trained_at_commit"].split("+")[0] == head.stdout.strip()
    else:
        assert card["trained_at_commit"] is None

    assert _train(split, "proposed", 150).returncode == 0
    r = _train(split, "proposed", 300, "--resume")
    assert r.returncode == 0, r.stderr
    assert _rows(split / "metrics.csv") == rows  # same seed, killed and resumed: the same run

    older = torch.load(split / "checkpoint.pt", weights_only=False)
    torch.save(older | {"checkpoint_format": 1}, split / "checkpoint.pt")
    r = _train(split, "proposed", 400, "--resume")
    assert r.returncode == 2 and "checkpoint format 1" in r.stderr and "Traceback" not in r.stderr

    torch.save(older | {"obs_layout_version": 3}, split / "checkpoint.pt")  # before layout 4 sorted the users
    r = _train(split, "proposed", 400, "--resume")
    assert r.returncode == 2 and "observation layout 3" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_mappo_run_ships_a_card_that_names_it_and_resume_reproduces_a_straight_run(tmp_path):
    straight, split = tmp_path / "straight", tmp_path / "split"
    mappo = ["--algorithm", "mappo", "--rollout-steps", "10", "--log-every", "20", "--eval-every", "40"]
    r = _train(straight, "comp1", 80, *mappo)
    assert r.returncode == 0, r.stderr
    rows = _rows(straight / "metrics.csv")
    assert [int(r["iteration"]) for r in rows] == [20, 40, 60, 80]
    assert all(float(r["epsilon"]) == 0 and float(r["critic_loss"]) > 0 for r in rows)
    card = json.loads((straight / "policy.json").read_text())
    assert card["algorithm"] == "mappo" and "MAPPO" in card["trained_by"] and "target_update" not in card
    assert _train(split, "comp1", 35, *mappo).returncode == 0  # stopped inside a rollout
    r = _train(split, "comp1", 80, *mappo, "--resume")
    assert r.returncode == 0, r.stderr
    assert _rows(split / "metrics.csv") == rows
    r = _train(split, "comp1", 90, "--resume")  # the paper's trainer cannot take MAPPO's checkpoint
    assert r.returncode == 2 and "checkpoint is for mappo" in r.stderr


@pytest.mark.slow
def test_sigint_checkpoints_and_exits_130_then_resume_continues(tmp_path):
    out = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "acr_flight.cli",
        "train",
        "--scheme",
        "comp1",
        "--config",
        str(ROOT / "mission_configs/paper.yaml"),
        "--out",
        str(out),
        "--iterations",
        "1000000",
        "--checkpoint-every",
        "1000000",
        *SMALL,
    ]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 90
    while time.time() < deadline and not (out / "metrics.csv").exists():
        time.sleep(0.2)
    while time.time() < deadline and len(_rows(out / "metrics.csv")) < 2:
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    ck = torch.load(out / "checkpoint.pt", weights_only=False)
    done = ck["iteration"]
    assert done >= 200
    assert not (out / "checkpoint.tmp").exists()
    target = (done // 100 + 1) * 100
    r = acr(
        "train",
        "--scheme",
        "comp1",
        "--config",
        ROOT / "mission_configs/paper.yaml",
        "--out",
        out,
        "--iterations",
        target,
        "--resume",
        *SMALL,
    )
    assert r.returncode == 0, r.stderr
    its = [int(r["iteration"]) for r in _rows(out / "metrics.csv")]
    assert its == list(range(100, target + 1, 100))


def test_bad_input_is_one_line_and_exit_2(tmp_path):
    cases = [
        ("--scheme", "comp9", "--config", ROOT / "mission_configs/paper.yaml", "--out", tmp_path),
        ("--scheme", "comp1", "--config", tmp_path / "missing.yaml", "--out", tmp_path),
        ("--scheme", "comp1", "--config", ROOT / "mission_configs/paper.yaml", "--out", tmp_path / "x", "--resume"),
        ("--scheme", "comp1", "--config", ROOT / "mission_configs/paper.yaml", "--out", tmp_path, "--gamma", "1.5"),
    ]
    for case in cases:
        r = acr("train", *case)
        assert r.returncode == 2, (case, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and r.stderr.startswith("acr: ")


def test_every_training_flag_reaches_train_args_and_a_left_out_one_takes_its_default(monkeypatch, tmp_path):
    """The flags are built from TrainArgs' fields (one declaration): each, set to another value, arrives."""
    import argparse
    from types import SimpleNamespace

    import acr_flight.learn.run
    from acr_flight.commands import train as cmd
    from acr_flight.learn.args import TrainArgs, flag_fields

    seen = []

    def fake_train(targs, config_path, out, resume=False, progress=True, tensorboard=False):
        seen.append(targs)
        proto = SimpleNamespace(support_rate_mean_t20_40=0.0)  # the fields of a PolicyCard the command prints
        return SimpleNamespace(iterations=1, training_wall_time_s=0.0, test_protocol=proto)

    monkeypatch.setattr(acr_flight.learn.run, "train", fake_train)
    parser = argparse.ArgumentParser()
    cmd.register(parser.add_subparsers())
    base = [
        "train",
        "--scheme",
        "proposed",
        "--config",
        str(ROOT / "mission_configs/paper.yaml"),
        "--out",
        str(tmp_path),
    ]
    args = parser.parse_args(base)
    assert args.func(args) == 0 and seen[-1] == TrainArgs(scheme="proposed")
    fields = flag_fields()
    assert {"iterations", "seed", "num_envs", "gamma", "threads"} <= {f.name for f in fields}
    defaults = TrainArgs()
    for f in fields:
        high = f.metadata.get("maximum")
        flag = f"--{f.name.replace('_', '-')}"
        if f.metadata["type"] is bool:  # --name / --no-name
            other = not getattr(defaults, f.name)
            args = parser.parse_args([*base, flag if other else f"--no-{flag[2:]}"])
            assert args.func(args) == 0
            assert getattr(seen[-1], f.name) is other, f.name
            continue
        if f.name == "algorithm":
            other = "mappo"
        elif high is not None:  # another value inside the declared bounds
            other = (f.metadata["minimum"] + high) / 2
        else:
            other = getattr(defaults, f.name) + 3
        args = parser.parse_args([*base, flag, str(other)])
        assert args.func(args) == 0
        assert getattr(seen[-1], f.name) == other, f.name


def test_out_pointing_at_a_file_is_one_line_and_exit_2(tmp_path, capsys):
    from acr_flight.cli import main

    (tmp_path / "taken").write_text("")
    assert main(["train", "--scheme", "comp1", "--out", str(tmp_path / "taken"), "--iterations", "1"]) == 2
    err = capsys.readouterr().err
    assert err == f"acr: --out {tmp_path / 'taken'}: a file is in the way (expected a folder)\n"


@pytest.mark.slow
def test_a_run_shorter_than_one_metrics_row_still_logs_and_plots_it_quietly(tmp_path):
    r = acr("train", "--scheme", "comp2", "--iterations", "20", "--out", tmp_path / "run")
    assert r.returncode == 0, r.stderr
    rows = _rows(tmp_path / "run" / "metrics.csv")
    assert [int(row["iteration"]) for row in rows] == [20]  # paper default: a row every 100
    assert "Warning" not in r.stderr and "20/20" in r.stderr, r.stderr
