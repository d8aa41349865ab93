"""A core install, then a companion computer's: in a fresh virtual environment the project alone,
where every command that needs an extra says which in one line, then with the ``onboard`` extra,
without torch, flying the ONNX export of the shipped proposed policy against ``acr sim``."""

import json
import shutil
import struct
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from acr_flight import dialect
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
    cfg = load_config(episode__num_steps=4)
    config = tmp_path / "mission.yaml"
    config.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
    export_onnx(shipped_policy("proposed"), tmp_path / "onnx")
    for extras in ("", "[onboard]"):
        install = subprocess.run(
            [py, "-m", "pip", "install", "-q", f"{src}{extras}"], capture_output=True, text=True, timeout=1200
        )
        assert install.returncode == 0, install.stderr
        for package in ("torch", "gymnasium", "rerun", "onnx", *(() if extras else ("onnxruntime",))):
            probe = f"import importlib.util, sys; sys.exit(importlib.util.find_spec({package!r}) is not None)"
            assert subprocess.run([py, "-c", probe]).returncode == 0, f"{package} was installed"
        listed = subprocess.run([acr, "--help"], capture_output=True, text=True, timeout=120)
        assert listed.returncode == 0 and "train" in listed.stdout and "agent" in listed.stdout
        for args, extra in _needs_an_extra(tmp_path, config, onboard=bool(extras)):
            refused = subprocess.run([acr, *map(str, args)], capture_output=True, text=True, timeout=120)
            said = refused.stderr.strip()
            assert refused.returncode == 2 and f"pip install 'acr-flight[{extra}]'" in said, (args, said)
            assert "\n" not in said and "Traceback" not in said, (args, said)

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


def _needs_an_extra(tmp_path, config, onboard: bool) -> list[tuple[list, str]]:
    """Every command run without the extra it needs, and that extra: what an install without it
    must answer in one line (the commands that need none, ``acr sim`` and ``acr mesh``, are flown above)."""
    out, policy = tmp_path / "refused", shipped_policy("proposed")
    tlog = tmp_path / "uav_0.tlog"  # a one-frame telemetry log: replaying it needs the recording's extra
    enc = dialect.mavlink_module().MAVLink(None, srcSystem=1, srcComponent=1)
    tlog.write_bytes(struct.pack(">Q", int(time.time() * 1e6)) + enc.heartbeat_encode(2, 12, 0, 0, 4).pack(enc))
    urls = ",".join(f"udpin:127.0.0.1:{port}" for port in range(9, 13))
    cases = [
        (["train", "--scheme", "comp2", "--config", config, "--out", out / "t"], "train"),
        (["evaluate", "--config", config, "--episodes", "1", "--out", out / "e"], "train"),
        (["flops"], "train"),
        (["sweep", "--out", out / "s"], "sweep"),
        (["export", policy, "--onnx", out / "x"], "export"),
        (["replay", tlog, "--save", out / "r.rrd"], "viz"),
        (["mission", "run", config, "--out", out / "m"], "viz"),
        (["deploy", "--config", config, "--endpoints", urls, "--policy", policy, "--out", out / "d"], "viz"),
    ]
    if not onboard:
        agent = ["agent", "--uav", "0", "--endpoint", "udpin:127.0.0.1:9", "--mesh", "udpout:127.0.0.1:10"]
        cases.append(
            ([*agent, "--policy", tmp_path / "onnx", "--config", config, "--report", out / "a.jsonl"], "onboard")
        )
    return cases
