"""The radio mesh between the companion computers and the ground station, apart from the autopilots.

Autopilots do not relay the project's messages between vehicles (ArduPilot drops unknown ids,
PX4 forwards nothing: docs/autopilots.md), so the leader link and the briefings travel on a
network of their own. ``MeshHub`` is that network: a UDP relay on 127.0.0.1 that forwards every
datagram it receives from one member to every other member that has sent it something, with its
own loss (``sim.mesh_loss_pct``, each copy on its own) and latency (``sim.latency_ms``, in sim
time). It reads nothing of what it carries: signatures are the endpoints' business. The ground
station is a member too: its briefings (``GroundStation``) go to every member.
"""

from __future__ import annotations

import heapq
import logging
import random
from collections import Counter

from acr_flight.dialect import mavlink_module

from .mavlink_link import bind_udp, encoder

mav = mavlink_module()
log = logging.getLogger(__name__)

GROUND_STATION_COMPID = mav.MAV_COMP_ID_MISSIONPLANNER
_MAX_MEMBERS = 64


class MeshHub:
    def __init__(self, port: int, rng: random.Random, loss_pct: float = 0.0, latency_s: float = 0.0):
        self.sock = bind_udp(port)
        self.port = port
        self.rng = rng
        self.loss = loss_pct / 100.0
        self.latency_s = latency_s
        self.members: list[tuple[str, int]] = []
        self.now_s = 0.0
        self._delayed: list[tuple[float, int, tuple[str, int], bytes]] = []
        self._seq = 0
        self.stats: Counter[str] = Counter()

    def receive(self) -> None:
        """Relay every waiting datagram to the other members."""
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.stats["rx_errors"] += 1
                return
            if addr not in self.members:
                if len(self.members) >= _MAX_MEMBERS:
                    self.stats["members_refused"] += 1
                    continue
                self.members.append(addr)
                log.debug("mesh member %s:%d joined", *addr)
            self.stats["rx_datagrams"] += 1
            self._forward(data, [m for m in self.members if m != addr])

    def broadcast(self, data: bytes) -> None:
        """A datagram from a member inside the simulator (the ground station) to every member."""
        self._forward(data, self.members)

    def _forward(self, data: bytes, to: list[tuple[str, int]]) -> None:
        for addr in to:
            if self.loss > 0 and self.rng.random() < self.loss:
                self.stats["dropped"] += 1
                continue
            if self.latency_s > 0:
                self._seq += 1
                heapq.heappush(self._delayed, (self.now_s + self.latency_s, self._seq, addr, data))
            else:
                self._send(addr, data)

    def _send(self, addr: tuple[str, int], data: bytes) -> None:
        try:
            self.sock.sendto(data, addr)
            self.stats["relayed"] += 1
        except OSError:
            self.stats["tx_errors"] += 1

    def flush_delayed(self) -> None:
        while self._delayed and self._delayed[0][0] <= self.now_s:
            _, _, addr, data = heapq.heappop(self._delayed)
            self._send(addr, data)

    def close(self) -> None:
        self.sock.close()


class GroundStation:
    """The ground station's radio (system id cfg.sim.ground_station_sysid, component 190) on the mesh:
    ACR_USER_BRIEFING with every user's last known position and ACR_UAV_BRIEFING with each non-agent
    UAV as it hears it (silent once it malfunctioned)."""

    def __init__(self, sysid: int, hub: MeshHub, signing_key: bytes | None):
        self.hub = hub
        self.enc = encoder(sysid, GROUND_STATION_COMPID, signing_key, link_id=1)
        self.sysid = sysid

    def brief(self, step_k: int, users_xy, non_agents) -> None:
        """``non_agents``: (x, y, alive) of each non-agent UAV."""
        if not self.hub.members:
            return
        enc, n, k = self.enc, len(users_xy), len(non_agents)
        frames = [
            enc.acr_user_briefing_encode(step_k, float(x), float(y), uid, n).pack(enc)
            for uid, (x, y) in enumerate(users_xy)
        ]
        frames += [
            enc.acr_uav_briefing_encode(step_k, float(x), float(y), j, int(alive), k).pack(enc)
            for j, (x, y, alive) in enumerate(non_agents)
        ]
        for data in frames:
            self.hub.broadcast(data)
