"""One vehicle's UDP link: MAVLink 2 framing and signing (``acr_flight.mavlink``), loss, latency, a cut.

Every component on the vehicle (the autopilot, its camera) sends through the link with its own
encoder (``encoder(compid)``: its own sequence numbers and signing timestamps). Datagrams are
parsed as the bridge parses them (``frames.parse_datagram``); with a signing key pymavlink drops
unsigned frames, wrong signatures and replays (counted here as ``rejected_unsigned`` and
``rejected_signature``).
"""

from __future__ import annotations

import heapq
import logging
import random
import socket
from collections import Counter
from collections.abc import Iterator

from acr_flight.mavlink import frames, hub, signing

mav = frames.mav
log = logging.getLogger(__name__)

_MAX_PEERS = 8
#: Frames queued in one tick travel together in datagrams up to this size, as PX4 does.
_DATAGRAM_BYTES = 1400


class SimError(RuntimeError):
    """A simulator set-up problem with a message fit for one line on the console."""


def bind_udp(port: int) -> socket.socket:
    """A non-blocking UDP socket on 127.0.0.1:port with room for a fleet's bursts, or a SimError
    that names the port."""
    try:
        sock = hub.bind_udp("127.0.0.1", port)
    except OSError as e:
        raise SimError(f"{e} (port in use?)") from None
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    return sock


class Link:
    """A MAVLink endpoint: sends to 127.0.0.1:remote_port and to whoever talked to it."""

    def __init__(
        self,
        sysid: int,
        local_port: int,
        remote_port: int,
        signing_key: bytes | None,
        fault_rng: random.Random,
        packet_loss_pct: float = 0.0,
        latency_s: float = 0.0,
        cut_at_s: float | None = None,
    ):
        self.sock = bind_udp(local_port)
        self.local_port = local_port
        self.sysid = sysid
        self.peers: list[tuple[str, int]] = [("127.0.0.1", remote_port)]
        self.key = signing_key
        self.mav = self.encoder(1)  # the autopilot's
        self._rx_signing = mav.MAVLinkSigning()
        signing.verify_incoming(self._rx_signing, signing_key)
        self.rng = fault_rng
        self.loss = packet_loss_pct / 100.0
        self.latency_s = latency_s
        self.cut_at_s = cut_at_s
        self.now_s = 0.0
        self._delayed: list[tuple[float, int, bytes, bytes]] = []  # (due, seq, "tx"/"rx", data)
        self._seq = 0
        self._out: list[bytes] = []
        self._out_len = 0
        self.stats: Counter[str] = Counter()
        #: world time of the last GCS heartbeat heard here (PX4 sends STATUSTEXT only then)
        self.gcs_heard_s: float | None = None
        self.asked_sim_time = False  # a client here sent ACR_SIM_CONTROL

    def encoder(self, compid: int):
        return frames.encoder(self.sysid, compid, self.key)

    # ------------------------------------------------------------ faults

    def _cut(self) -> bool:
        return self.cut_at_s is not None and self.now_s >= self.cut_at_s

    def _lost(self) -> bool:
        return self._cut() or (self.loss > 0 and self.rng.random() < self.loss)

    # ------------------------------------------------------------ sending

    def send(self, msg, enc=None) -> None:
        """Pack ``msg`` with ``enc`` (a component's encoder; default the autopilot's) and send it."""
        self.send_bytes(frames.pack(msg, enc or self.mav))

    def send_bytes(self, data: bytes) -> None:
        if self._lost():
            self.stats["tx_dropped"] += 1
            return
        if self.latency_s > 0:
            self._push(b"tx", data)
            return
        self._transmit(data)

    def _transmit(self, data: bytes) -> None:
        if self._out_len + len(data) > _DATAGRAM_BYTES:
            self.flush()
        self._out.append(data)
        self._out_len += len(data)
        self.stats["tx_frames"] += 1

    def flush(self) -> None:
        """Send the queued frames, several per datagram, to every peer."""
        if not self._out:
            return
        data = b"".join(self._out)
        self._out.clear()
        self._out_len = 0
        for addr in self.peers:
            try:
                self.sock.sendto(data, addr)
            except OSError:
                self.stats["tx_errors"] += 1

    def _push(self, kind: bytes, data: bytes) -> None:
        self._seq += 1
        heapq.heappush(self._delayed, (self.now_s + self.latency_s, self._seq, kind, data))

    def flush_delayed(self) -> list[bytes]:
        """Send delayed frames that are due; return delayed incoming datagrams that are due."""
        incoming = []
        while self._delayed and self._delayed[0][0] <= self.now_s:
            _, _, kind, data = heapq.heappop(self._delayed)
            if kind == b"tx":
                self._transmit(data)
            else:
                incoming.append(data)
        return incoming

    def close(self) -> None:
        self.sock.close()

    # ------------------------------------------------------------ receiving

    def receive(self) -> Iterator[object]:
        """Read every waiting datagram and yield the accepted messages."""
        for data, addr in hub.waiting_datagrams(self.sock, self.stats):
            if self._lost():
                self.stats["rx_dropped"] += 1
                continue
            if addr not in self.peers and len(self.peers) < _MAX_PEERS:
                self.peers.append(addr)
            if self.latency_s > 0:
                self._push(b"rx", data)
                continue
            yield from self.decode(data)

    def decode(self, data: bytes) -> Iterator[object]:
        """Parse one datagram; never raises."""
        parsed = frames.parse_datagram(data, self._rx_signing)
        self.stats["rx_frames"] += len(parsed.messages)
        if parsed.rejected:  # rare: keep the common datagram's path to one count
            self.stats["rx_bad"] += parsed.rejected["malformed"]
            self.stats["rejected_signature"] += parsed.rejected["signature"]
            self.stats["rejected_unsigned"] += parsed.rejected["unsigned"]
        yield from parsed.messages
