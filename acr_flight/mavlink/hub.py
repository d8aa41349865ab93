"""The radio mesh between the companion computers and the ground station, apart from the autopilots.

Autopilots do not relay the project's messages between vehicles (ArduPilot drops unknown ids
between its ports, PX4 forwards nothing: docs/autopilots.md), so the leader link and the briefings
travel on a network of their own. ``MeshRelay`` is that network: every datagram from one member
goes to every other member, a member being any address that has sent it something; ``loss_pct``
drops copies at random, each on its own, and ``latency_s`` holds them back (in the caller's time).
It reads nothing of what it carries: signatures are the endpoints' business.

The simulator drives a relay from its own socket loop, on its own clock; the bridge runs one in a
thread of its own where no simulator runs one (real SITL, ``acr mesh``: ``bridge.mesh.MeshHub``).
"""

from __future__ import annotations

import heapq
import logging
import random
import socket
import time
from collections import Counter
from collections.abc import Iterator

log = logging.getLogger(__name__)

#: A member that has said nothing for this long (wall) stops getting copies.
MEMBER_TIMEOUT_S = 30.0
#: The most members a relay keeps: a fleet's companions and its ground stations.
MAX_MEMBERS = 256


def bind_udp(host: str, port: int) -> socket.socket:
    """A non-blocking UDP socket bound to host:port (0: a free port), or an OSError naming it."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((host, port))
    except OSError as e:
        sock.close()
        raise OSError(f"cannot bind UDP {host}:{port}: {e.strerror}") from None
    sock.setblocking(False)
    return sock


def waiting_datagrams(sock: socket.socket, stats: Counter[str]) -> Iterator[tuple[bytes, tuple[str, int]]]:
    """Every datagram waiting on a non-blocking socket, with its sender; a socket error (an ICMP
    reply to an earlier send) ends the read and counts as ``rx_errors``."""
    while True:
        try:
            yield sock.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            stats["rx_errors"] += 1
            return


class MeshRelay:
    """The relay on one bound socket; ``receive`` relays what is waiting, ``flush(now_s)`` sends
    the delayed copies that are due."""

    def __init__(self, sock: socket.socket, rng: random.Random, loss_pct: float = 0.0, latency_s: float = 0.0):
        self.sock = sock
        self.port = sock.getsockname()[1]
        self.rng = rng
        self.loss = loss_pct / 100.0
        self.latency_s = latency_s
        self.members: dict[tuple[str, int], float] = {}  # address -> wall time last heard
        self.now_s = 0.0  # the caller's clock, for the latency
        self._delayed: list[tuple[float, int, tuple[str, int], bytes]] = []
        self._seq = 0
        self.stats: Counter[str] = Counter()

    def receive(self) -> None:
        """Relay every waiting datagram to the other members."""
        for data, addr in waiting_datagrams(self.sock, self.stats):
            now = time.monotonic()
            if addr not in self.members:
                if len(self.members) >= MAX_MEMBERS:
                    self.stats["members_refused"] += 1
                    continue
                log.debug("mesh member %s:%d joined", *addr)
            self.members[addr] = now
            self.stats["received"] += 1
            for member, heard in list(self.members.items()):
                if now - heard > MEMBER_TIMEOUT_S:
                    del self.members[member]
                elif member != addr:
                    self._forward(data, member)

    def broadcast(self, data: bytes) -> None:
        """A datagram from a member on the relay's own side (a simulator's ground station) to every member."""
        for member in self.members:
            self._forward(data, member)

    def _forward(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.loss > 0 and self.rng.random() < self.loss:
            self.stats["dropped"] += 1
        elif self.latency_s > 0:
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

    def flush(self, now_s: float) -> None:
        """Send the delayed copies due by ``now_s`` (the caller's clock)."""
        self.now_s = now_s
        while self._delayed and self._delayed[0][0] <= now_s:
            _, _, addr, data = heapq.heappop(self._delayed)
            self._send(addr, data)

    def close(self) -> None:
        self.sock.close()
