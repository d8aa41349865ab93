"""The radio mesh between the agents' companion computers (and the ground station): the leader
link's embeddings, the agents' states and the briefings travel here, never through an autopilot
(ArduPilot drops unknown message ids between its ports, PX4 forwards nothing: docs/autopilots.md 2.7, 3.10).

``MeshHub`` runs the mesh's relay (``acr_flight.mavlink.hub``) where no simulator runs one (real
SITL, ``acr mesh``). ``MeshLink`` is one member: a MAVLink link to the hub with its own inbox.
"""

from __future__ import annotations

import logging
import random
import selectors
import threading
from collections import Counter
from pathlib import Path

from acr_flight.bridge.estimation import UserMap
from acr_flight.bridge.inbox import AcrInbox
from acr_flight.bridge.wire import MavlinkConnection, mav
from acr_flight.mavlink import hub
from acr_flight.mavlink.hub import MeshRelay

log = logging.getLogger(__name__)


class MeshHub:
    """The mesh's relay (``mavlink.hub.MeshRelay``) on a socket of its own, run by a thread: where
    no simulator runs one (real SITL, ``acr mesh``)."""

    def __init__(self, port: int = 0, loss_pct: float = 0.0, seed: int = 0, host: str = "127.0.0.1"):
        try:
            sock = hub.bind_udp(host, port)
        except OSError as e:
            raise OSError(f"mesh hub: {e}") from None
        self.relay = MeshRelay(sock, random.Random(seed), loss_pct)
        self.host, self.port = host, self.relay.port
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        """What a member connects with."""
        return f"udpout:{self.host}:{self.port}"

    @property
    def members(self) -> dict[tuple[str, int], float]:
        return self.relay.members

    @property
    def stats(self) -> Counter[str]:
        return self.relay.stats

    def start(self) -> MeshHub:
        self._thread = threading.Thread(target=self._run, name="acr-mesh-hub", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.relay.sock, selectors.EVENT_READ)
        try:
            while not self._stop.is_set():
                if sel.select(0.05):
                    self.relay.receive()
        finally:
            sel.close()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
            self._thread = None
        self.relay.close()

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
