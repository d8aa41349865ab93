"""Real flights and their MAVLink telemetry logs: ``acr sim`` flown by the bridge, every link
recorded on the wire by ``MavlinkTap`` (what MAVProxy's ``--logfile`` does between an autopilot
and a ground station), one .tlog per vehicle in the .tlog format every ground station writes."""

from __future__ import annotations

import selectors
import socket
import struct
import subprocess
import threading
import time
from pathlib import Path

import pytest
import yaml

from acr_flight import dialect
from acr_flight.bridge.mission import Mission
from acr_flight.config import load_config
from acr_flight.launch import free_base_port, start_simulator, stop_process
from acr_flight.learn.policy import load_policy
from acr_flight.model import MdpParams
from acr_flight.replay.recording import MissionRecorder
from acr_flight.replay.tlog import read_mission_flight
from acr_flight.resources import shipped_policy


class MavlinkTap:
    """UDP between a simulator and a ground station, one pair of sockets per vehicle: datagrams
    the simulator sends to ``sim_port`` go on to ``127.0.0.1:gcs_port``, the replies back to the
    simulator; every frame, both ways, goes into that vehicle's .tlog (8-byte big-endian
    microseconds, then the frame as it was on the wire)."""

    def __init__(self, sim_ports: list[int], gcs_ports: list[int], tlogs: list[Path]):
        self._sel = selectors.DefaultSelector()
        self._socks: list[socket.socket] = []
        self._files = []
        mav = dialect.mavlink_module()
        for sim_port, gcs_port, path in zip(sim_ports, gcs_ports, tlogs):
            link = {"sim": None, "gcs": ("127.0.0.1", gcs_port), "file": path.open("wb")}
            self._files.append(link["file"])
            near, far = (
                socket.socket(socket.AF_INET, socket.SOCK_DGRAM),
                socket.socket(socket.AF_INET, socket.SOCK_DGRAM),
            )
            near.bind(("127.0.0.1", sim_port))
            far.bind(("127.0.0.1", 0))
            self._socks += [near, far]
            for sock, side in ((near, "from_sim"), (far, "from_gcs")):
                parser = mav.MAVLink(None)
                parser.robust_parsing = True
                self._sel.register(sock, selectors.EVENT_READ, (link, side, near, far, parser))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mavlink-tap", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            for key, _ in self._sel.select(0.1):
                link, side, near, far, parser = key.data
                try:
                    data, addr = key.fileobj.recvfrom(65536)
                except OSError:
                    continue
                if side == "from_sim":
                    link["sim"] = addr
                    far.sendto(data, link["gcs"])
                elif link["sim"] is not None:
                    near.sendto(data, link["sim"])
                stamp = struct.pack(">Q", int(time.time() * 1e6) & ~3)
                for msg in parser.parse_buffer(data) or []:
                    if msg.get_type() != "BAD_DATA":
                        link["file"].write(stamp + msg.get_msgbuf())

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        for s in self._socks:
            s.close()
        for f in self._files:
            f.close()


@pytest.fixture
def fly_tapped(tmp_path):
    """``fly(steps, seed=..., **config overrides)``: a lockstep mission of the shipped proposed
    policy on ``acr sim``, through ``MavlinkTap``; returns the folder (``uav_i.tlog``,
    ``non_agent_k.tlog``, ``mission.rrd`` with the flight layer, ``mission.yaml``), the config
    and the mission's result."""
    started: list[subprocess.Popen] = []

    def fly(steps: int, seed: int = 3, **overrides):
        cfg = load_config(episode__num_steps=steps, **overrides)
        out = tmp_path / f"run-{len(started)}"
        out.mkdir()
        config = out / "mission.yaml"
        config.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
        m, k = cfg.fleet.num_agents, cfg.fleet.num_non_agents
        names = [f"uav_{i}" for i in range(m)] + [f"non_agent_{j}" for j in range(k)]
        sim_base = free_base_port(m + k)
        gcs_base = free_base_port(m + k)
        while abs(gcs_base - sim_base) < 1000 + m + k:  # the simulator also holds sim_base + 1000 ...
            gcs_base = free_base_port(m + k)
        tap = MavlinkTap(
            [sim_base + i for i in range(m + k)],
            [gcs_base + i for i in range(m + k)],
            [out / f"{n}.tlog" for n in names],
        )
        started.append(start_simulator(str(config), sim_base, seed, "px4"))
        recorder = MissionRecorder(out / "mission.rrd", MdpParams.from_config(cfg), mission_id=f"test-{seed}")
        urls = [f"udpin:127.0.0.1:{gcs_base + i}" for i in range(m + k)]
        mission = Mission(
            cfg,
            load_policy(shipped_policy("proposed"), cfg),
            urls[:m],
            urls[m:],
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
            tap.close()
        recorder.close(read_mission_flight(out, cfg))
        return out, cfg, result

    yield fly
    for p in started:
        stop_process(p)
