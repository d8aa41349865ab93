"""A companion computer's install: the core and the ``onboard`` extra in a fresh virtual environment,
without torch, flying the ONNX export of the shipped proposed policy against ``acr sim``."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
import yaml

from acr_flight.bridge.onboard import merge_reports
from acr_flight.config import load_config
from acr_flight.launch import free_base_port, sim_mesh_url, stop_process
from acr_flight.learn.export import export_onnx
from acr_flight.resources import shipped_policy
from helpers import ROOT

#: What a wheel of the project is built from.
SOURCES = ("pyproject.toml", "README.md", "acr_flight", "sim", "mission_configs", "policies")


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_onboard_install_flies_a_mission_without_torch(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(ROOT / name, src / name)
    venv = tmp_path / "onboard"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    py, acr = venv / "bin" / "python", venv / "bin" / "acr"
    install = subprocess.run(
        [py, "-m", "pip", "install", "-q", f"{src}[onboard]"], capture_output=True, text=True, timeout=1200
    )
    assert install.returncode == 0, install.stderr
    for package in ("torch", "gymnasium", "rerun", "onnx"):
        probe = f"import importlib.util, sys; sys.exit(importlib.util.find_spec({package!r}) is not None)"
        assert subprocess.run([py, "-c", probe]).returncode == 0, f"{package} was installed"

    cfg = load_config(episode__num_steps=4)
    config = tmp_path / "mission.yaml"
    config.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
    listed = subprocess.run([acr, "--help"], capture_output=True, text=True, timeout=120)
    assert listed.returncode == 0 and "train" in listed.stdout and "agent" in listed.stdout
    refused = subprocess.run(
        [acr, "train", "--scheme", "comp2", "--config", config, "--out", tmp_path / "t"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert refused.returncode == 2 and "pip install 'acr-flight[train]'" in refused.stderr
    assert refused.stderr.strip().count("\n") == 0

    export_onnx(shipped_policy("proposed"), tmp_path / "onnx")
    m, k = cfg.fleet.num_agents, cfg.fleet.num_non_agents
    base, leader = free_base_port(m + k), int(np.random.default_rng(0).integers(m))
    reports = [tmp_path / f"agent_{i}.jsonl" for i in range(m)]
    with (tmp_path / "sim.log").open("w") as log:
        sim = subprocess.Popen(
            [acr, "sim", "--config", config, "--speedup", "10", "--base-port", str(base)], stdout=log, stderr=log
        )
    agents = []
    try:
        for i in range(m):
            agents.append(
                subprocess.Popen(
                    [acr, "agent", "--uav", str(i), "--endpoint", f"udpin:127.0.0.1:{base + i}"]
                    + ["--mesh", sim_mesh_url(base)]  # the leader link and the briefings
                    + ["--policy", tmp_path / "onnx", "--config", config, "--leader", str(leader)]
                    + ["--report", reports[i]],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.PIPE,
                    text=True,
                )
            )
        for i, agent in enumerate(agents):
            _, err = agent.communicate(timeout=400)
            assert agent.returncode == 0, f"uav_{i}: {err}"
    finally:
        for proc in [*agents, sim]:
            if proc.poll() is None:
                stop_process(proc)
    for report in reports:
        rows = [json.loads(line) for line in report.read_text().splitlines()]
        assert [r["t"] for r in rows] == [1, 2, 3, 4, 5, "end"]
        assert all(isinstance(r["action"], int) for r in rows[:4] if r["alive"])
    assert merge_reports(cfg, reports).result.steps == 4
