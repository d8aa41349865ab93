"""One MAVLink link: a URL, a socket, MAVLink 2 framing and signing, a heartbeat, a .tlog.

Everything above this module sees parsed messages and a pymavlink ``MAVLink`` object to send
with. URLs come in pymavlink's spelling (``udpin:0.0.0.0:14540``, ``tcp:127.0.0.1:5760``,
``/dev/ttyUSB0,57600``) or MAVSDK's (``udpin://0.0.0.0:14540``, ``tcpout://127.0.0.1:5760``,
``serial:///dev/ttyUSB0:57600``); both name the same link. ``URL#SYSID`` picks the vehicle of system
id SYSID out of several on one link: the entries of one URL share one socket (``LinkPool``), which
hands each vehicle the frames its system sends and sends its replies to the address that system
speaks from.

On UDP a datagram boundary is a frame boundary, so each datagram is parsed by a fresh parser:
a truncated or garbled datagram can never swallow the frames of the next one. Byte streams
(TCP, serial) keep one parser, since frames straddle reads there.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from pymavlink import mavutil

from acr_flight import dialect
from acr_flight.bridge.tlog import Tlog
from acr_flight.config import ConfigError
from acr_flight.mavlink import frames, signing

log = logging.getLogger(__name__)
mav = dialect.mavlink_module()

#: The bridge's MAVLink identity: a companion computer on system 245.
BRIDGE_SYSID = 245
BRIDGE_COMPID = mav.MAV_COMP_ID_ONBOARD_COMPUTER
#: HEARTBEATs per wall second on every link. PX4 sends STATUSTEXT only to links that hear a
#: MAV_TYPE_GCS heartbeat, and its "connected" time-out runs in sim time: at 4x a 2 Hz
#: heartbeat still lost texts on a loaded host, 5 Hz did not (docs/autopilots.md 3.4).
HEARTBEAT_HZ = 5.0


class LinkError(RuntimeError):
    """A vehicle that does not answer, refuses a command, or cannot be reached."""


class Refusal(LinkError):
    """The bridge will not fly this: nothing was armed (a one-line error, exit 2)."""


class UrlError(ConfigError):
    """A MAVLink URL that names no link (a one-line error, exit 2)."""


_UDP_SCHEMES = {"udpin": "udpin", "udp": "udpin", "udpout": "udpout"}
_TCP_SCHEMES = {"tcp": "tcp", "tcpout": "tcp", "tcpin": "tcpin"}


def split_sysid(url: str) -> tuple[str, int | None]:
    """``URL#SYSID`` -> (URL, SYSID); a URL without ``#`` -> (URL, None). UrlError for a bad SYSID."""
    link, sep, sysid = url.strip().rpartition("#")
    if not sep:
        return url.strip(), None
    if not sysid.isdigit() or not 1 <= int(sysid) <= 255:
        raise UrlError(f"{url!r}: the system id after '#' must be a number in 1..255, not {sysid!r}")
    return link, int(sysid)


def normalise_url(url: str) -> str:
    """The pymavlink spelling of a MAVLink URL given in pymavlink's or MAVSDK's, with its ``#SYSID``
    if it has one; raises UrlError."""
    link, sysid = split_sysid(url)
    return _normalise_link(link, url) + (f"#{sysid}" if sysid is not None else "")


def check_endpoints(urls: list[str]) -> None:
    """One mission's vehicle URLs: a link is named once without ``#``, or by every entry on it
    with a system id of its own; UrlError otherwise."""
    seen: dict[str, list[int | None]] = {}
    for url in urls:
        link, sysid = split_sysid(normalise_url(url))
        seen.setdefault(link, []).append(sysid)
    for link, sysids in seen.items():
        if len(sysids) > 1 and None in sysids:
            raise UrlError(
                f"{link} is given {len(sysids)} times: give each entry its vehicle's system id, {link}#SYSID"
            )
        pinned = [i for i in sysids if i is not None]
        twice = sorted({i for i in pinned if pinned.count(i) > 1})
        if twice:
            raise UrlError(f"{link}#{twice[0]} is given more than once: one entry per vehicle")


def _normalise_link(text: str, url: str) -> str:
    """``normalise_url`` of a URL without ``#`` (``url``: as given, for the errors)."""
    text = text.strip()
    if not text:
        raise UrlError("empty MAVLink URL")
    if text.startswith("/") or text.startswith("serial:"):
        return _serial(text, url)
    scheme, sep, rest = text.partition(":")
    if not sep:
        raise UrlError(f"{url!r}: not a MAVLink URL (use e.g. udpin:0.0.0.0:14540 or tcp:127.0.0.1:5760)")
    scheme = scheme.lower()
    if rest.startswith("//"):
        parts = urlsplit(text)
        host, port_text = parts.hostname or "", parts.netloc.rpartition(":")[2] if ":" in parts.netloc else ""
    else:
        host, _, port_text = rest.rpartition(":")
    if scheme in _UDP_SCHEMES:
        scheme = _UDP_SCHEMES[scheme]
        host = host or "0.0.0.0"
    elif scheme in _TCP_SCHEMES:
        scheme = _TCP_SCHEMES[scheme]
        if not host:
            raise UrlError(f"{url!r}: a TCP URL needs a host (e.g. tcp:127.0.0.1:5760)")
    else:
        raise UrlError(f"{url!r}: unknown link type {scheme!r} (udpin, udpout, tcp, tcpin or a serial device)")
    if scheme == "udpout" and host in ("", "0.0.0.0"):
        raise UrlError(f"{url!r}: udpout needs the address to send to (e.g. udpout:127.0.0.1:14580)")
    try:
        port = int(port_text)
    except ValueError:
        raise UrlError(f"{url!r}: the port {port_text!r} is not a number") from None
    if not 0 < port < 65536:
        raise UrlError(f"{url!r}: port {port} is outside 1..65535")
    return f"{scheme}:{host}:{port}"


def _serial(text: str, url: str) -> str:
    """``serial:///dev/ttyUSB0:57600`` (MAVSDK) or ``/dev/ttyUSB0[,57600]`` (pymavlink)."""
    path = text[len("serial://") :] if text.startswith("serial://") else text.removeprefix("serial:")
    device, sep, baud = path.replace(",", ":").rpartition(":")
    if not sep:
        device, baud = path, "57600"
    if not device.startswith("/") or not baud.isdigit():
        raise UrlError(f"{url!r}: a serial URL is /dev/DEVICE,BAUD or serial:///dev/DEVICE:BAUD")
    return f"{device},{baud}"


class Endpoint:
    """What each end the bridge speaks from does: a HEARTBEAT every 1 / HEARTBEAT_HZ s (``heartbeat_type``:
    MAV_TYPE_GCS towards autopilots, see HEARTBEAT_HZ; MAV_TYPE_ONBOARD_CONTROLLER on the radio mesh;
    None: none), and, with a ``tlog``, every frame in both directions written there."""

    mav: Any  # the encoder frames are sent with (pymavlink's MAVLink)
    url: str
    #: autopilots heard on a shared link that no entry names (none on a link of one vehicle)
    unclaimed_systems: frozenset[int] | set[int] = frozenset()

    def _start(self, tlog: Path | None, heartbeat_type: int | None) -> None:
        self.tlog = Tlog(tlog) if tlog is not None else None
        if self.tlog is not None:
            self.mav.set_send_callback(lambda msg: self.tlog.write(msg.get_msgbuf()))
        self.heartbeat_type = heartbeat_type
        self._next_heartbeat = 0.0

    def _beat_if_due(self) -> None:
        if self.heartbeat_type is not None and time.monotonic() >= self._next_heartbeat:
            self.heartbeat()

    def _logged(self, msgs: list) -> list:
        if self.tlog is not None:
            for msg in msgs:
                self.tlog.write(msg.get_msgbuf())
        return msgs

    def heartbeat(self) -> None:
        self._next_heartbeat = time.monotonic() + 1.0 / HEARTBEAT_HZ
        try:
            self.mav.heartbeat_send(self.heartbeat_type, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE)
        except OSError as e:  # a udpin link before any peer spoke, or a dropped TCP link
            log.debug("%s: heartbeat not sent (%s)", self.url, e)


class MavlinkConnection(Endpoint):
    """A pymavlink link that reads every waiting message without blocking. ``addresses``: on UDP,
    where each system id last spoke from (where a ``SystemLink`` sends to that system)."""

    def __init__(
        self,
        url: str,
        *,
        source_system: int = BRIDGE_SYSID,
        source_component: int = BRIDGE_COMPID,
        signing_key: bytes | None = None,
        link_id: int = 0,
        tlog: Path | None = None,
        heartbeat_type: int | None = mav.MAV_TYPE_GCS,
    ):
        self.url = normalise_url(url)
        if "#" in self.url:
            raise UrlError(f"{url!r}: one vehicle of a shared link is opened through a LinkPool")
        self.given_url = url
        try:
            self.conn = dialect.connect(
                self.url,
                source_system=source_system,
                source_component=source_component,
                autoreconnect=self.url.startswith("tcp"),
            )
        except OSError as e:
            raise LinkError(f"{url}: cannot open the link ({e.strerror or e})") from None
        self.mav = self.conn.mav
        self.datagrams = isinstance(self.conn, mavutil.mavudp)
        self.listens = self.datagrams and self.conn.udp_server  # udpin: it answers whoever spoke
        # link_id apart per link: each (system, component, link) stream's timestamps must rise.
        signing.sign_outgoing(self.mav.signing, signing_key, link_id)
        self._start(tlog, heartbeat_type)
        self.addresses: dict[int, tuple[str, int]] = {}
        self.rejected_signature = 0  # frames dropped for a missing, wrong or replayed signature
        self.rejected_malformed = 0  # datagrams the parser could not make sense of

    def receive(self) -> list:
        """Every message waiting on the link (BAD_DATA dropped and counted); sends a heartbeat when due."""
        self._beat_if_due()
        out = []
        while True:
            batch = self._read_datagram() if self.datagrams else self._read_stream()
            if batch is None:
                break
            for msg in batch:
                if msg.get_type() == "BAD_DATA":
                    if getattr(msg, "reason", "") == "Invalid signature":
                        self.rejected_signature += 1
                    continue
                out.append(msg)
        return self._logged(out)

    def _read_datagram(self) -> list | None:
        try:
            data, address = self.conn.port.recvfrom(mavutil.UDP_MAX_PACKET_LEN)
        except OSError:  # nothing waiting (EAGAIN), or an ICMP error of an earlier send
            return None
        if not data:
            return None
        if self.listens:  # pymavlink's own record of its peers, where its write() sends
            self.conn.clients.add(address)
            self.conn.clients_last_alive[address] = time.time()
        parsed = frames.parse_datagram(data, self.mav.signing)  # one signing state: replays across datagrams
        self.rejected_signature += parsed.rejected["signature"] + parsed.rejected["unsigned"]
        self.rejected_malformed += parsed.rejected["malformed"]
        for msg in parsed.messages:
            self.addresses[msg.get_srcSystem()] = address
        return parsed.messages

    def _read_stream(self) -> list | None:
        try:
            msg = self.conn.recv_msg()
        except (OSError, ValueError):
            return None
        return None if msg is None else [msg]

    def send_to_system(self, sysid: int, frame: bytes) -> None:
        """A frame for system ``sysid`` alone: to the address it speaks from on a udpin link (nowhere
        before it has spoken), to the one peer of any other link."""
        if not self.listens:
            self.conn.write(frame)
            return
        address = self.addresses.get(sysid)
        if address is not None:
            try:
                self.conn.port.sendto(frame, address)
            except OSError as e:
                log.debug("%s: frame for system %d not sent (%s)", self.url, sysid, e)

    def close(self) -> None:
        try:
            self.conn.close()
        except OSError:
            pass
        if self.tlog is not None:
            self.tlog.close()


class _ToSystem:
    """The 'file' a ``SystemLink``'s encoder writes to: its system's address on the shared link."""

    def __init__(self, link: MavlinkConnection, sysid: int):
        self.link, self.sysid = link, sysid

    def write(self, frame: bytes) -> None:
        self.link.send_to_system(self.sysid, frame)


class SystemLink(Endpoint):
    """One vehicle (``URL#SYSID``) of a link several share: the frames its system sends; an encoder
    of its own, signed with its own ``link_id``, whose frames go to that system alone; its own
    heartbeat and .tlog."""

    def __init__(
        self,
        shared: SharedLink,
        sysid: int,
        given_url: str,
        signing_key: bytes | None,
        link_id: int,
        tlog: Path | None,
    ):
        self.shared, self.sysid, self.given_url, self.url = shared, sysid, given_url, shared.link.url
        self.datagrams = shared.link.datagrams
        self.mav = mav.MAVLink(_ToSystem(shared.link, sysid), srcSystem=BRIDGE_SYSID, srcComponent=BRIDGE_COMPID)
        signing.sign_outgoing(self.mav.signing, signing_key, link_id, shared.link.mav.signing.timestamp)
        self._start(tlog, mav.MAV_TYPE_GCS)
        self.queue: list = []
        self.unclaimed_systems = shared.unclaimed

    @property
    def rejected_signature(self) -> int:
        """The shared socket's count, on its first vehicle only (a bad frame names no system for sure)."""
        return self.shared.link.rejected_signature if self.shared.first is self else 0

    def receive(self) -> list:
        self._beat_if_due()
        self.shared.pump()
        out, self.queue = self.queue, []
        return self._logged(out)

    def close(self) -> None:
        if self.tlog is not None:
            self.tlog.close()
        self.shared.release(self)


class SharedLink:
    """One socket for every ``URL#SYSID`` entry of one URL, demultiplexed by the sender's system id;
    frames of systems no entry names are dropped (their autopilots noted in ``unclaimed``)."""

    def __init__(self, url: str, signing_key: bytes | None, link_id: int, on_close):
        self.link = MavlinkConnection(url, signing_key=signing_key, link_id=link_id, heartbeat_type=None)
        self.views: dict[int, SystemLink] = {}
        self.first: SystemLink | None = None
        self.unclaimed: set[int] = set()
        self._on_close = on_close

    def open(self, sysid: int, given_url: str, signing_key: bytes | None, link_id: int, tlog: Path | None):
        view = SystemLink(self, sysid, given_url, signing_key, link_id, tlog)
        self.views[sysid] = view
        self.first = self.first or view
        return view

    def pump(self) -> None:
        for msg in self.link.receive():
            view = self.views.get(msg.get_srcSystem())
            if view is not None:
                view.queue.append(msg)
            elif msg.get_type() == "HEARTBEAT" and msg.autopilot != mav.MAV_AUTOPILOT_INVALID:
                self.unclaimed.add(msg.get_srcSystem())

    def release(self, view: SystemLink) -> None:
        self.views.pop(view.sysid, None)
        if not self.views:
            self.link.close()
            self._on_close(self)


class LinkPool:
    """The vehicle links of one mission: a URL without ``#`` is a link of its own, as it always was;
    the ``URL#SYSID`` entries of one URL share one socket (one ``SharedLink``)."""

    def __init__(self):
        self.shared: dict[str, SharedLink] = {}

    def open(
        self, url: str, *, signing_key: bytes | None = None, link_id: int = 0, tlog: Path | None = None
    ) -> MavlinkConnection | SystemLink:
        link_url, sysid = split_sysid(normalise_url(url))
        if sysid is None:
            if link_url in self.shared:
                raise UrlError(f"{url}: this link is shared; give the vehicle's system id, {link_url}#SYSID")
            return MavlinkConnection(url, signing_key=signing_key, link_id=link_id, tlog=tlog)
        shared = self.shared.get(link_url)
        if shared is None:
            shared = SharedLink(link_url, signing_key, link_id, lambda s: self.shared.pop(link_url, None))
            self.shared[link_url] = shared
        elif sysid in shared.views:
            raise UrlError(f"{link_url}#{sysid} is given more than once: one entry per vehicle")
        return shared.open(sysid, url, signing_key, link_id, tlog)
