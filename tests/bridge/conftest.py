"""Fixtures that start the real simulator as its own process on free loopback ports."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
import yaml

from acr_flight.config import load_config
from acr_flight.launch import free_base_port, sim_mesh_url, start_simulator, stop_process


@pytest.fixture
def sim_world(tmp_path: Path):
    """Start ``acr sim --lockstep`` for a config; yields (cfg, config path, agent URLs, watch URLs,
    the URL of its mesh hub, where its ground station briefs)."""
    procs: list[subprocess.Popen] = []

    def start(seed: int = 0, autopilot: str = "px4", sim_args: tuple[str, ...] = (), **overrides):
        cfg = load_config(**overrides)
        path = tmp_path / f"mission-{len(procs)}.yaml"
        path.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
        m, k = cfg.fleet.num_agents, cfg.fleet.num_non_agents
        base = free_base_port(m + k)
        procs.append(start_simulator(str(path), base, seed, autopilot, sim_args))
        agents = [f"udpin:127.0.0.1:{base + i}" for i in range(m)]
        watch = [f"udpin:127.0.0.1:{base + m + i}" for i in range(k)]
        return cfg, path, agents, watch, sim_mesh_url(base)

    yield start
    for p in procs:
        stop_process(p)
