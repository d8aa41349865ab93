"""Fixtures: a simulator Simulator in this process (so tests read its true state) on free ports,
and ``acr deploy`` run in-process against it."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import pytest
import yaml

from acr_flight import cli
from acr_flight.config import load_config
from acr_flight.launch import free_base_port
from acr_sim import Simulator


class SimFleet:
    """A Simulator, its config file and the URLs the bridge uses for it."""

    def __init__(
        self,
        tmp_path: Path,
        autopilot: str,
        seed: int,
        lockstep: bool,
        speedup: float,
        signing_key: bytes | None,
        one_port: bool = False,
        **overrides,
    ):
        """``one_port``: every vehicle sends to one port, and the bridge tells them apart by system id."""
        self.cfg = load_config(**overrides)
        self.config_path = tmp_path / f"mission-{autopilot}-{seed}.yaml"
        self.config_path.write_text(yaml.safe_dump(self.cfg.model_dump(mode="json")))
        m, k = self.cfg.fleet.num_agents, self.cfg.fleet.num_non_agents
        self.base = free_base_port(m + k)
        self.world = Simulator(
            self.cfg,
            autopilot=autopilot,
            base_port=self.base,
            lockstep=lockstep,
            speedup=speedup,
            seed=seed,
            signing_key=signing_key,
            one_port=one_port,
        ).start()
        if one_port:
            urls = [f"udpin:127.0.0.1:{self.base}#{i + 1}" for i in range(m + k)]
        else:
            urls = [f"udpin:127.0.0.1:{self.base + i}" for i in range(m + k)]
        self.agents, self.watch = urls[:m], urls[m:]
        self.autopilot, self.lockstep = autopilot, lockstep

    def deploy(
        self, out: Path, policy: Path, *extra: str, brief: bool = True, autopilot: str | None = "simulated"
    ) -> tuple[int, dict, list[dict]]:
        """``acr deploy`` in this process; returns (exit code, summary.json, setpoints.json).
        ``brief``: hand it the users' positions as an operator's briefing file. ``autopilot``: the
        ``--autopilot`` given ("simulated": the simulator's flavour; None: no ``--autopilot``)."""
        autopilot = self.autopilot if autopilot == "simulated" else autopilot
        briefing = out.parent / f"briefing-{self.base}.json"
        briefing.write_text(json.dumps({"users": self.world.users_xy.tolist()}))
        argv = [
            "deploy",
            *(["--briefing", str(briefing)] if brief else []),
            "--config",
            str(self.config_path),
            "--endpoints",
            ",".join(self.agents),
            "--watch",
            ",".join(self.watch),
            *(["--autopilot", autopilot] if autopilot else []),
            "--policy",
            str(policy),
            "--out",
            str(out),
            "--connect-timeout",
            "5",
            *(["--sim-lockstep"] if self.lockstep else []),
            *extra,
        ]
        before = signal.getsignal(signal.SIGTERM)
        try:
            rc = cli.main(argv)
        finally:
            signal.signal(signal.SIGTERM, before)
        summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
        setpoints = json.loads((out / "setpoints.json").read_text()) if (out / "setpoints.json").exists() else []
        return rc, summary, setpoints

    def vehicle_events(self) -> list[list[str]]:
        return self.world.call(lambda: [list(v.events) for v in self.world.vehicles])


@pytest.fixture
def sim_fleet(tmp_path):
    """``sim_fleet(autopilot, seed=0, lockstep=True, speedup=1, signing_key=None, **config overrides)``."""
    fleets: list[SimFleet] = []

    def start(
        autopilot: str = "ardupilot",
        seed: int = 0,
        lockstep: bool = True,
        speedup: float = 1.0,
        signing_key: bytes | None = None,
        one_port: bool = False,
        **overrides,
    ) -> SimFleet:
        overrides.setdefault("episode__num_steps", 4)
        fleets.append(SimFleet(tmp_path, autopilot, seed, lockstep, speedup, signing_key, one_port, **overrides))
        return fleets[-1]

    yield start
    for f in fleets:
        f.world.stop()
