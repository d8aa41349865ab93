"""Real flights and their MAVLink telemetry logs: ``acr sim`` flown by the bridge (which writes
its links' .tlogs itself), and flown by hand by a pymavlink ground station, every link recorded
on the wire by ``MavlinkTap`` (what MAVProxy's ``--logfile`` does between an autopilot and a
ground station), one .tlog per vehicle in the .tlog format every ground station writes."""

from __future__ import annotations

import math
import selectors
import socket
import struct
import threading
import time
from pathlib import Path

import pytest
import yaml

from acr_flight import geo
from acr_flight.bridge.mission import Endpoints, Mission
from acr_flight.config import load_config
from acr_flight.dialect import connect, mavlink_module
from acr_flight.launch import free_base_port, sim_mesh_url, start_simulator, stop_process
from acr_flight.learn.policy import load_policy
from acr_flight.model import MdpParams
from acr_flight.replay.recording import MissionRecorder
from acr_flight.replay.tlog import read_mission_flight
from acr_flight.resources import shipped_policy

mav = mavlink_module()


def _frames(datagram: bytes):
    """The MAVLink frames in one datagram, by their headers' lengths (v2 with its signature, v1)."""
    i = 0
    while i + 8 <= len(datagram):
        magic, length = datagram[i], datagram[i + 1]
        if magic == 0xFD:
            end = i + 12 + length + (13 if datagram[i + 2] & 1 else 0)
        elif magic == 0xFE:
            end = i + 8 + length
        else:
            return
        yield datagram[i:end]
        i = end


class MavlinkTap:
    """UDP between a simulator and a ground station, one pair of sockets per vehicle: datagrams
    the simulator sends to ``sim_port`` go on to ``127.0.0.1:gcs_port``, the replies back to the
    simulator; every frame, both ways, goes into that vehicle's .tlog (8-byte big-endian
    microseconds, then the frame as it was on the wire)."""

    def __init__(self, sim_ports: list[int], gcs_ports: list[int], tlogs: list[Path]):
        self._sel = selectors.DefaultSelector()
        self._socks: list[socket.socket] = []
        self._files = []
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
                self._sel.register(sock, selectors.EVENT_READ, (link, side, near, far))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mavlink-tap", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            for key, _ in self._sel.select(0.1):
                link, side, near, far = key.data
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
                link["file"].write(b"".join(stamp + frame for frame in _frames(data)))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        for s in self._socks:
            s.close()
        for f in self._files:
            f.close()


def fly_mission(out: Path, steps: int, seed: int = 3, **overrides):
    """A mission of the shipped proposed policy on ``acr sim`` in lockstep, flown by the bridge
    as ``acr mission run`` flies it: ``out`` gets the links' ``uav_i.tlog`` / ``non_agent_k.tlog``
    / ``mesh_uav_i.tlog``, ``mission.rrd`` (with the flight layer) and ``mission.yaml``; returns
    the config and the mission's result."""
    cfg = load_config(episode__num_steps=steps, **overrides)
    out.mkdir(parents=True, exist_ok=True)
    config = out / "mission.yaml"
    config.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
    m, k = cfg.fleet.num_agents, cfg.fleet.num_non_agents
    base = free_base_port(m + k)
    sim = start_simulator(str(config), base, seed, "px4")
    recorder = MissionRecorder(out / "mission.rrd", MdpParams.from_config(cfg), mission_id=f"test-{seed}")
    urls = [f"udpin:127.0.0.1:{base + i}" for i in range(m + k)]
    mission = None
    try:
        endpoints = Endpoints(urls[:m], urls[m:], sim_mesh_url(base), lockstep=True, tlog_dir=out)
        mission = Mission(cfg, load_policy(shipped_policy("proposed"), cfg), endpoints, seed=seed, recorder=recorder)
        mission.prepare(connect_timeout_s=120.0)  # a simulator just started takes a while on a loaded host
        mission.take_off()
        mission.fly()
        mission.come_home()
        result = mission.result
    finally:
        if mission is not None:
            mission.close()
        stop_process(sim)
    recorder.close(read_mission_flight(out, cfg))
    return cfg, result


class _Gcs:
    """A pymavlink ground station on every vehicle's link, stepping a lockstep simulator in
    ``tick_s`` slices, so each stream comes at its own rate (a lockstep advance sends each due
    stream once)."""

    def __init__(self, ports: list[int], tick_s: float = 0.1):
        self.conns = [connect(f"udpin:127.0.0.1:{p}", source_system=255, source_component=190) for p in ports]
        self.tick_s, self.now_s = tick_s, 0.0
        for c in self.conns:  # each link learns where the vehicle is, and the vehicle hears a GCS
            c.wait_heartbeat(timeout=120)
            c.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def step(self, seconds: float) -> None:
        end = self.now_s + seconds
        while self.now_s < end - 1e-9:
            self.now_s = min(end, self.now_s + self.tick_s)
            target_us = int(round(self.now_s * 1e6))
            self.conns[0].mav.acr_sim_control_send(target_us, 0, 0)
            deadline = time.monotonic() + 30
            while True:
                m = self.conns[0].recv_match(type="ACR_SIM_TIME", blocking=True, timeout=1)
                if m is not None and m.time_usec >= target_us:
                    break
                if time.monotonic() > deadline:
                    raise TimeoutError(f"sim time did not reach {self.now_s:.1f} s")

    def command(self, i: int, cmd: int, *params: float) -> None:
        p = [*params, *[0.0] * (7 - len(params))]
        self.conns[i].mav.command_long_send(i + 1, 1, cmd, 0, *p)

    def reposition(self, i: int, origin, x_m: float, y_m: float, alt_m: float) -> None:
        lat, lon = geo.map_to_geodetic(origin, x_m, y_m)
        self.conns[i].mav.command_int_send(
            i + 1, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_CMD_DO_REPOSITION, 0, 0,
            -1, mav.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, math.nan, int(lat * 1e7), int(lon * 1e7), alt_m,
        )  # fmt: skip

    def close(self) -> None:
        for c in self.conns:
            c.close()


def fly_gcs(out: Path, waypoints: dict[int, list[tuple[float, float]]], leg_s: float = 20.0, **overrides):
    """A ground station flying ``acr sim`` by hand, every link through ``MavlinkTap``: agents in
    ``waypoints`` arm, take off and fly to each waypoint in turn (``leg_s`` each) while the
    simulator steps in 0.1 s slices; ``out`` gets every vehicle's .tlog and ``mission.yaml``.
    Returns the config."""
    cfg = load_config(**overrides)
    out.mkdir(parents=True, exist_ok=True)
    config = out / "mission.yaml"
    config.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
    names = _names(cfg)
    sim_base, gcs_base = _bases(len(names))
    tap = MavlinkTap(
        [sim_base + i for i in range(len(names))],
        [gcs_base + i for i in range(len(names))],
        [out / f"{n}.tlog" for n in names],
    )
    sim = start_simulator(str(config), sim_base, 0, "px4")
    gcs = None
    try:
        gcs = _Gcs([gcs_base + i for i in range(len(names))])
        gcs.step(8.0)  # PX4 arms once its position estimate is good (5 s of its time)
        for i in waypoints:
            gcs.command(i, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            gcs.step(0.5)
            gcs.command(i, mav.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6, cfg.survey_altitude_of(i))
        gcs.step(25.0)
        for leg in range(max(len(w) for w in waypoints.values())):
            for i, w in waypoints.items():
                if leg < len(w):
                    gcs.reposition(i, cfg.map.origin, *w[leg], cfg.survey_altitude_of(i))
            gcs.step(leg_s)
    finally:
        if gcs is not None:
            gcs.close()
        tap.close()
        stop_process(sim)
    return cfg


def _names(cfg) -> list[str]:
    return [f"uav_{i}" for i in range(cfg.fleet.num_agents)] + [
        f"non_agent_{j}" for j in range(cfg.fleet.num_non_agents)
    ]


def _bases(count: int) -> tuple[int, int]:
    """Base ports for the simulator (which also holds base + 1000 ...) and the ground side."""
    sim_base = free_base_port(count)
    gcs_base = free_base_port(count)
    while abs(gcs_base - sim_base) < 1000 + count:
        gcs_base = free_base_port(count)
    return sim_base, gcs_base


#: Where ``hand_flight``'s ground station sends uav_0 and uav_1 (map metres).
HAND_WAYPOINTS = {0: [(600.0, 600.0), (600.0, 1800.0)], 1: [(1800.0, 1800.0)]}


@pytest.fixture(scope="session")
def hand_flight(tmp_path_factory):
    """``fly_gcs`` with ``HAND_WAYPOINTS``: (folder, config, the waypoints)."""
    out = tmp_path_factory.mktemp("gcs") / "flight"
    return out, fly_gcs(out, HAND_WAYPOINTS), HAND_WAYPOINTS


@pytest.fixture(scope="session")
def short_flight(tmp_path_factory):
    """One 3-step mission for the replay tests: (folder, config, result)."""
    out = tmp_path_factory.mktemp("flight") / "run"
    cfg, result = fly_mission(out, steps=3, seed=0)
    return out, cfg, result


@pytest.fixture
def malfunctioning_flight(tmp_path):
    """Five steps in a world where each non-agent UAV malfunctions with probability 0.5 per step:
    (folder, config, result)."""
    out = tmp_path / "run"
    cfg, result = fly_mission(out, steps=5, seed=1, fleet__non_agent_failure_prob=0.5)
    return out, cfg, result
