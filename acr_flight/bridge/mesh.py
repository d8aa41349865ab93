"""The radio mesh between the agents' companion computers (and the ground station): the leader
link's embeddings, the agents' states and the briefings travel here, never through an autopilot
(ArduPilot drops unknown message ids between its ports, PX4 forwards nothing: docs/autopilots.md 2.7, 3.10).

``MeshHub`` is a plain UDP relay standing in for the radios where no simulator runs one (real
SITL, ``acr mesh``): every datagram from one member goes to every other member, a member being
any address that has sent the hub something; ``loss_pct`` drops copies at random, each on its
own. ``MeshLink`` is one member: a MAVLink link to the hub with its own inbox.
"""

from __future__ import annotations

import logging
import random
import selectors
import socket
import threading
import time
from collections import Counter
from pathlib import Path

from acr_flight.bridge.estimation import UserMap
from acr_flight.bridge.inbox import AcrInbox
from acr_flight.bridge.wire import MavlinkConnection, mav

log = logging.getLogger(__name__)

#: A member that has said nothing for this long (wall) stops getting copies.
MEMBER_TIMEOUT_S = 30.0


class MeshHub:
    def __init__(self, port: int = 0, loss_pct: float = 0.0, seed: int = 0, host: str = "127.0.0.1"):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError as e:
            self.sock.close()
            raise OSError(f"mesh hub: cannot bind UDP {host}:{port} ({e.strerror})") from None
        self.sock.setblocking(False)
        self.host, self.port = host, self.sock.getsockname()[1]
        self.loss = loss_pct / 100.0
        self.rng = random.Random(seed)
        self.members: dict[tuple[str, int], float] = {}  # address -> wall time last heard
        self.stats: Counter[str] = Counter()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        """What a member connects with."""
        return f"udpout:{self.host}:{self.port}"

    def start(self) -> MeshHub:
        self._thread = threading.Thread(target=self._run, name="acr-mesh-hub", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.sock, selectors.EVENT_READ)
        try:
            while not self._stop.is_set():
                if sel.select(0.05):
                    self.relay_waiting()
        finally:
            sel.close()

    def relay_waiting(self) -> None:
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.stats["rx_errors"] += 1
                return
            now = time.monotonic()
            if addr not in self.members:
                log.info("mesh hub: member %s:%d joined", *addr)
            self.members[addr] = now
            self.stats["received"] += 1
            for member, heard in list(self.members.items()):
                if member == addr:
                    continue
                if now - heard > MEMBER_TIMEOUT_S:
                    del self.members[member]
                    continue
                if self.loss and self.rng.random() < self.loss:
                    self.stats["dropped"] += 1
                    continue
                try:
                    self.sock.sendto(data, member)
                    self.stats["relayed"] += 1
                except OSError:
                    self.stats["tx_errors"] += 1

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
            self._thread = None
        self.sock.close()

    def __enter__(self) -> MeshHub:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


class MeshLink:
    """One companion computer's link to the mesh: it speaks for vehicle ``sysid`` (as component
    MAV_COMP_ID_ONBOARD_COMPUTER) and keeps the frames addressed to that vehicle or to all."""

    def __init__(
        self,
        url: str,
        sysid: int,
        users: UserMap | None,
        step_s: float,
        signing_key: bytes | None = None,
        link_id: int = 0,
        tlog: Path | None = None,
    ):
        """``tlog``: where this link's frames go (``mesh_uav_I.tlog``: the leader link and the
        briefings as this agent heard them; None: not written)."""
        self.sysid = sysid
        self.link = MavlinkConnection(
            url,
            source_system=sysid,
            signing_key=signing_key,
            link_id=link_id,
            tlog=tlog,
            heartbeat_type=mav.MAV_TYPE_ONBOARD_CONTROLLER,
        )
        self.inbox = AcrInbox(users, step_s, my_sysid=lambda: self.sysid)
        self.handlers = self.inbox.handlers()
        self.link.heartbeat()  # a hub learns its members from what they send

    @property
    def mav(self):
        return self.link.mav

    def pump(self) -> int:
        msgs = self.link.receive()
        for msg in msgs:
            handler = self.handlers.get(msg.get_type())
            if handler is not None:
                handler(msg)
        return len(msgs)

    def close(self) -> None:
        self.link.close()
