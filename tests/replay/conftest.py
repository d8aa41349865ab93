"""A real mission flown against the simulator, each vehicle link written to a .tlog as it flies.

Until the bridge writes its own .tlogs (``acr mission run --out`` on the bridge branch), a small
wrapper records what crosses every ``VehicleLink``: each datagram's frames as they are parsed,
and each frame the bridge sends, with ``TlogWriter`` - the frames as they were on the wire.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
import yaml

from acr_flight.bridge import vehicle_link
from acr_flight.bridge.mission import Mission
from acr_flight.config import load_config
from acr_flight.launch import free_base_port, start_simulator, stop_process
from acr_flight.learn.policy import load_policy
from acr_flight.model import MdpParams
from acr_flight.replay.recording import MissionRecorder
from acr_flight.replay.tlog import TlogWriter, mission_tlogs, read_flight
from acr_flight.resources import shipped_policy


def record_links(monkeypatch, out: Path, num_agents: int) -> None:
    """Every VehicleLink made from now on writes ``uav_i.tlog`` / ``non_agent_k.tlog`` in ``out``."""
    init, parse, close = (
        vehicle_link.VehicleLink.__init__,
        vehicle_link.VehicleLink._parse_datagram,
        vehicle_link.VehicleLink.close,
    )

    def recorded_init(self, url, cfg, *args, link_id=0, **kw):
        init(self, url, cfg, *args, link_id=link_id, **kw)
        name = f"uav_{link_id}" if link_id < num_agents else f"non_agent_{link_id - num_agents}"
        tlog = self.tlog = TlogWriter(out / f"{name}.tlog")
        send = self.conn.mav.send

        def recorded_send(msg, *a, **k):
            send(msg, *a, **k)
            tlog.write(msg.get_msgbuf())

        self.conn.mav.send = recorded_send

    def recorded_parse(self, data):
        msgs = parse(self, data)
        for m in msgs:
            if m.get_type() != "BAD_DATA":
                self.tlog.write(m.get_msgbuf())
        return msgs

    def recorded_close(self):
        close(self)
        self.tlog.close()

    monkeypatch.setattr(vehicle_link.VehicleLink, "__init__", recorded_init)
    monkeypatch.setattr(vehicle_link.VehicleLink, "_parse_datagram", recorded_parse)
    monkeypatch.setattr(vehicle_link.VehicleLink, "close", recorded_close)


@pytest.fixture
def fly_recorded(tmp_path, monkeypatch):
    """``fly(steps, seed=..., **config overrides)``: a lockstep mission of the shipped proposed policy,
    its .tlogs and mission.rrd (with the flight layer) in the folder it returns, with the config."""
    procs: list[subprocess.Popen] = []

    def fly(steps: int, seed: int = 3, **overrides):
        cfg = load_config(episode__num_steps=steps, **overrides)
        out = tmp_path / f"run-{len(procs)}"
        out.mkdir()
        config = out / "mission.yaml"
        config.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
        m, k = cfg.fleet.num_agents, cfg.fleet.num_non_agents
        base = free_base_port(m + k)
        procs.append(start_simulator(str(config), base, seed, "px4"))
        record_links(monkeypatch, out, m)
        recorder = MissionRecorder(out / "mission.rrd", MdpParams.from_config(cfg), mission_id=f"test-{seed}")
        mission = Mission(
            cfg,
            load_policy(shipped_policy("proposed"), cfg),
            [f"udpin:127.0.0.1:{base + i}" for i in range(m)],
            [f"udpin:127.0.0.1:{base + m + j}" for j in range(k)],
            lockstep=True,
            seed=seed,
            recorder=recorder,
        )
        try:
            mission.connect(timeout_s=120.0)  # a simulator just started takes a while on a loaded host
            mission.preflight()
            mission.take_off()
            result = mission.fly()
            mission.land()
        finally:
            mission.close()
        recorder.close(flight=read_flight(mission_tlogs(out), cfg), leader_link=result.leader_link)
        return out, cfg, result

    yield fly
    for p in procs:
        stop_process(p)
