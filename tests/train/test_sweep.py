"""``acr sweep`` on a real local Ray instance (2 CPUs): a run whose worker is killed is reported,
the other finishes, and ``--resume`` completes the killed one exactly as if it had never died."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from helpers import PAPER, ROOT, acr

#: Two tiny comp2 runs of Algorithm 1: 300 iterations, a row every 50, a checkpoint every 50.
TINY = [
    "--schemes",
    "comp2",
    "--seeds",
    "0,1",
    "--algorithms",
    "paper",
    "--iterations",
    "300",
    "--num-cpus",
    "2",
    "--no-progress",
]
SETTINGS = dict(
    learning_starts=50,
    log_every=50,
    eval_every=150,
    validation_episodes=2,
    checkpoint_every=50,
    num_envs=2,
    buffer_size=4000,
    batch_size=16,
)
SETS = [a for k, v in SETTINGS.items() for a in ("--set", f"{k}={v}")]


def _session_processes(sid: int) -> list[int]:
    """Processes still alive in the sweep's session (the driver, Ray's services and workers)."""
    left = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = open(f"/proc/{entry}/stat").read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(stat[3]) == sid and stat[0] != "Z":
                left.append(int(entry))
    return left


def _iterations(run_dir):
    lines = (run_dir / "metrics.csv").read_text().splitlines()[1:]
    return [int(line.split(",", 1)[0]) for line in lines]


def _wait_for(predicate, seconds, what):
    deadline = time.monotonic() + seconds
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"waited {seconds} s for {what}")
        time.sleep(0.2)


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_killed_run_is_reported_and_resume_completes_it_exactly(tmp_path):
    out = tmp_path / "sweep"
    victim = out / "comp2_s1"
    cmd = [sys.executable, "-m", "acr_flight.cli", "sweep", "--out", str(out), *TINY, *SETS]
    driver = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    try:

        def ready_to_kill():
            if not ((victim / "checkpoint.pt").is_file() and (victim / "worker.json").is_file()):
                return False
            return (victim / "metrics.csv").is_file() and max(_iterations(victim), default=0) >= 100

        _wait_for(ready_to_kill, 600, "comp2_s1 to checkpoint")
        pid = json.loads((victim / "worker.json").read_text())["pid"]
        assert pid in _session_processes(driver.pid)  # the worker is the sweep's own, in its session
        os.kill(pid, signal.SIGKILL)  # what the OOM killer or a lost node does to a run
        stdout, stderr = driver.communicate(timeout=600)
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
            driver.wait()
    assert driver.returncode == 1, stderr
    assert "comp2_s1 failed" in stderr and f"acr sweep --resume {out}" in stderr
    runs = json.loads((out / "sweep.json").read_text())["runs"]
    assert runs["comp2_s0"]["status"] == "done" and (out / "comp2_s0/policy.pt").is_file()
    assert runs["comp2_s1"]["status"] == "failed"
    assert runs["comp2_s1"]["errors"][0]["type"] == "WorkerCrashedError"
    assert runs["comp2_s1"]["errors"][0]["at_iteration"] >= 100
    _wait_for(lambda: not _session_processes(driver.pid), 30, "the sweep's Ray processes to exit")

    r = acr("sweep", "--resume", out, "--no-progress", timeout=600)
    assert r.returncode == 0, r.stderr
    runs = json.loads((out / "sweep.json").read_text())["runs"]
    assert runs["comp2_s1"]["status"] == "done" and runs["comp2_s1"]["attempts"] == 2
    assert runs["comp2_s1"]["result"]["resumed"] is True
    assert runs["comp2_s0"]["attempts"] == 1  # a done run is not run again
    assert _iterations(victim) == list(range(50, 301, 50))
    assert list(victim.glob("events.out.tfevents.*")) and (victim / "policy.json").is_file()

    _check_evaluate_sweep(out, tmp_path / "evaluation")

    # The same run straight through, outside Ray: the resumed one must match it row for row.
    from acr_flight.learn.args import TrainArgs
    from acr_flight.learn.run import train

    straight = tmp_path / "straight"
    train(TrainArgs(scheme="comp2", seed=1, iterations=300, **SETTINGS), PAPER, straight, progress=False)
    assert (straight / "metrics.csv").read_text() == (victim / "metrics.csv").read_text()

    # More seeds later: only the new seed's run trains.
    r = acr("sweep", "--resume", out, "--seeds", "1-2", "--no-progress", timeout=600)
    assert r.returncode == 0, r.stderr
    assert "1 runs added: comp2_s2" in r.stdout
    manifest = json.loads((out / "sweep.json").read_text())
    assert manifest["spec"]["seeds"] == [0, 1, 2]
    assert {k: v["attempts"] for k, v in manifest["runs"].items()} == {"comp2_s0": 1, "comp2_s1": 2, "comp2_s2": 1}
    assert manifest["runs"]["comp2_s2"]["status"] == "done" and _iterations(out / "comp2_s2") == list(
        range(50, 301, 50)
    )


def _check_evaluate_sweep(sweep_dir, out):
    """``acr evaluate --sweep`` on the tiny sweep: one variant of two seeds, with bands and the report."""
    r = acr("evaluate", "--sweep", sweep_dir, "--episodes", "3", "--out", out, "--no-progress", timeout=600)
    assert r.returncode == 0, r.stderr
    results = json.loads((out / "results.json").read_text())
    comp2 = results["comp2"]
    assert comp2["seeds"] == [0, 1] and set(comp2["per_seed"]) == {"0", "1"}
    assert {"random", "hover", "greedy", "oracle"} <= set(results)
    lo, hi = comp2["interval"]["support_rate"]
    assert len(lo) == len(hi) == len(comp2["support_rate"]) == 40
    assert all(a <= m <= b for a, m, b in zip(lo, comp2["support_rate"], hi))
    mean, low, high = comp2["summary_interval"]["users_surveilled_mean"]
    assert low <= mean <= high and mean == pytest.approx(comp2["summary"]["users_surveilled_mean"])
    assert 0 <= comp2["summary"]["leader_share"] <= 1
    assert comp2["summary"]["users_surveilled_by_agents_mean"] <= comp2["summary"]["users_surveilled_mean"]
    for name in ("reward_total", "loss", "reward_per_agent", "users_per_uav", "resolution_support", "behaviour"):
        assert (out / f"{name}.png").stat().st_size > 10_000, name
    assert (out / "leader_members.png").is_file()
    report = (out / "report.md").read_text()
    for heading in ("Users surveilled", "Reward", "Resolution", "The leader's share", "FLOPs (Table III)"):
        assert f"### {heading}" in report or f"## {heading}" in report, heading
    assert "| comp2 | " in report and "agents only" in report and "per agent" in report
    network = "D = 138 inputs, 64 units per hidden layer, 6 Linear layers, L = 1"
    assert f"the network the evaluated policies have: {network}" in report
    assert "| comp2 | 209,568 | 725,476 |" in report  # 4 DNNs at D = 138 (docs/model.md)


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_ctrl_c_checkpoints_every_running_run_and_leaves_no_process(tmp_path):
    """Ctrl-C in a terminal reaches the whole process group: the driver and Ray's workers."""
    out = tmp_path / "sweep"
    endless = [*SETS, "--set", "checkpoint_every=1000000"]  # so the only checkpoint is Ctrl-C's
    cmd = [sys.executable, "-m", "acr_flight.cli", "sweep", "--out", str(out), *TINY, *endless]
    cmd[cmd.index("300")] = "1000000"
    driver = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        runs = [out / "comp2_s0", out / "comp2_s1"]
        _wait_for(lambda: all((d / "metrics.csv").is_file() and _iterations(d) for d in runs), 600, "both runs")
        os.killpg(driver.pid, signal.SIGINT)
        _, stderr = driver.communicate(timeout=300)
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
            driver.wait()
    assert driver.returncode == 130, stderr
    assert f"acr sweep --resume {out}" in stderr
    manifest = json.loads((out / "sweep.json").read_text())
    assert {r["status"] for r in manifest["runs"].values()} == {"interrupted"}
    assert all((d / "checkpoint.pt").is_file() and not (d / "checkpoint.tmp").exists() for d in runs)
    _wait_for(lambda: not _session_processes(driver.pid), 30, "the sweep's Ray processes to exit")


def test_bad_sweep_input_is_reported_without_traceback_and_exit_2(tmp_path):
    (tmp_path / "done").mkdir()
    (tmp_path / "done/sweep.json").write_text(json.dumps({"format": "acr-sweep/1", "runs": {}, "sessions": []}))
    cases = [
        ("--out", tmp_path / "a", "--schemes", "comp9"),
        ("--out", tmp_path / "a", "--seeds", "x"),
        ("--out", tmp_path / "a", "--set", "nope=1"),
        ("--out", tmp_path / "a", "--set", "lr=fast"),
        ("--out", tmp_path / "a", "--set", "users.num_users=-3"),
        ("--out", tmp_path / "a", "--algorithms", "ppo"),
        ("--out", tmp_path / "done"),
        ("--resume", tmp_path / "missing"),
        ("--resume", tmp_path / "missing", "--seeds", "5"),
        ("--resume", tmp_path / "done", "--seeds", "x"),
        ("--resume", tmp_path / "a", "--out", tmp_path / "b"),
    ]
    for case in cases:
        r = acr("sweep", *case)
        assert r.returncode == 2, (case, r.stderr)
        assert r.stderr.startswith("acr: ") and "Traceback" not in r.stderr, (case, r.stderr)
