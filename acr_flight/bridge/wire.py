"""One MAVLink link: a URL, a socket, MAVLink 2 framing and signing, a heartbeat, a .tlog.

Everything above this module sees parsed messages and a pymavlink ``MAVLink`` object to send
with. URLs come in pymavlink's spelling (``udpin:0.0.0.0:14540``, ``tcp:127.0.0.1:5760``,
``/dev/ttyUSB0,57600``) or MAVSDK's (``udpin://0.0.0.0:14540``, ``tcpout://127.0.0.1:5760``,
``serial:///dev/ttyUSB0:57600``); both name the same link.

On UDP a datagram boundary is a frame boundary, so each datagram is parsed by a fresh parser:
a truncated or garbled datagram can never swallow the frames of the next one. Byte streams
(TCP, serial) keep one parser, since frames straddle reads there.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from urllib.parse import urlsplit

from pymavlink import mavutil

from acr_flight import dialect
from acr_flight.bridge.tlog import Tlog
from acr_flight.config import ConfigError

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


def normalise_url(url: str) -> str:
    """The pymavlink spelling of a MAVLink URL given in pymavlink's or MAVSDK's; raises UrlError."""
    text = url.strip()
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


class MavlinkConnection:
    """A pymavlink link that reads every waiting message without blocking.

    ``heartbeat_type`` is what the bridge says it is: MAV_TYPE_GCS towards autopilots (see
    HEARTBEAT_HZ), MAV_TYPE_ONBOARD_CONTROLLER on the radio mesh. With ``tlog`` every frame
    in both directions is written there as a MAVLink telemetry log.
    """

    def __init__(
        self,
        url: str,
        *,
        source_system: int = BRIDGE_SYSID,
        source_component: int = BRIDGE_COMPID,
        signing_key: bytes | None = None,
        link_id: int = 0,
        tlog: Path | None = None,
        heartbeat_type: int = mav.MAV_TYPE_GCS,
    ):
        self.url = normalise_url(url)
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
        if signing_key is not None:
            # link_id apart per link: each (system, component, link) stream's timestamps must rise.
            self.conn.setup_signing(signing_key, sign_outgoing=True, allow_unsigned_callback=None, link_id=link_id)
        self.tlog = Tlog(tlog) if tlog is not None else None
        if self.tlog is not None:
            self.mav.set_send_callback(lambda msg: self.tlog.write(msg.get_msgbuf()))
        self.heartbeat_type = heartbeat_type
        self._next_heartbeat = 0.0
        self.rejected_signature = 0  # frames dropped for a missing, wrong or replayed signature
        self.rejected_malformed = 0  # datagrams the parser could not make sense of

    def receive(self) -> list:
        """Every message waiting on the link (BAD_DATA dropped and counted); sends a heartbeat when due."""
        if time.monotonic() >= self._next_heartbeat:
            self.heartbeat()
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
                if self.tlog is not None:
                    self.tlog.write(msg.get_msgbuf())
                out.append(msg)
        return out

    def _read_datagram(self) -> list | None:
        try:
            data = self.conn.recv()
        except OSError:
            return None
        if not data:
            return None
        rx = mav.MAVLink(None)
        rx.robust_parsing = True  # garbage and bad signatures come back as BAD_DATA, not exceptions
        rx.signing = self.mav.signing  # shared: its per-stream timestamps catch replays across datagrams
        try:
            return rx.parse_buffer(data) or []
        except Exception:  # pymavlink raises more than MAVError on some garbage (struct, index errors)
            self.rejected_malformed += 1
            return []

    def _read_stream(self) -> list | None:
        try:
            msg = self.conn.recv_msg()
        except (OSError, ValueError):
            return None
        return None if msg is None else [msg]

    def heartbeat(self) -> None:
        self._next_heartbeat = time.monotonic() + 1.0 / HEARTBEAT_HZ
        try:
            self.mav.heartbeat_send(self.heartbeat_type, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE)
        except OSError as e:  # a udpin link before any peer spoke, or a dropped TCP link
            log.debug("%s: heartbeat not sent (%s)", self.url, e)

    def close(self) -> None:
        try:
            self.conn.close()
        except OSError:
            pass
        if self.tlog is not None:
            self.tlog.close()
