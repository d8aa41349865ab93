"""One vehicle as the bridge sees it, split as MAVSDK splits a System into plugins: the link
(``wire``), its telemetry (``telemetry``: state and decoder), the project's messages heard on it
(``inbox``), commands (``commander``), parameters (``params``), its camera (``camera``), its
battery mapped onto the MDP's budget (``battery``), and the way it flies (``backends``, chosen
from the autopilot its HEARTBEAT names, ``choose_flight``; None for a watched non-agent, which is
never commanded).

``pump`` reads the link and moves every command and parameter request on; nothing here blocks.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from acr_flight.bridge.authority import Authority
from acr_flight.bridge.backends import (
    AUTOPILOT_BY_NAME,
    AUTOPILOT_NAMES,
    BACKENDS,
    FlightBackend,
    Orders,
    describe_autopilot,
)
from acr_flight.bridge.battery import BatteryGauge, consumed_wh
from acr_flight.bridge.camera import Camera
from acr_flight.bridge.commander import MAX_TRIES, Commander, Pending
from acr_flight.bridge.estimation import UserMap
from acr_flight.bridge.inbox import AcrInbox
from acr_flight.bridge.params import ParamRequest
from acr_flight.bridge.telemetry import TelemetryDecoder, VehicleState
from acr_flight.bridge.wire import LinkError, LinkPool, Refusal, mav, split_sysid
from acr_flight.config import MissionConfig

log = logging.getLogger(__name__)

#: What the bridge reads, and how often (Hz of the vehicle's time). HEARTBEAT, STATUSTEXT and
#: COMMAND_ACK come unasked. ArduPilot sends none of these until asked (docs/autopilots.md 1.2).
STREAMS_HZ = {
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    mav.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    mav.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    mav.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mav.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
}
ARDUPILOT_STREAMS_HZ = {mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 2.0}
#: The lockstep simulator's clock report (the project's own message, on request like any other).
LOCKSTEP_STREAMS_HZ = {mav.MAVLINK_MSG_ID_ACR_SIM_TIME: 1.0}
#: Where SET_MESSAGE_INTERVAL is refused: the REQUEST_DATA_STREAM group that carries the message.
DATA_STREAM_OF = {
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: mav.MAV_DATA_STREAM_POSITION,
    mav.MAVLINK_MSG_ID_GPS_RAW_INT: mav.MAV_DATA_STREAM_EXTENDED_STATUS,
    mav.MAVLINK_MSG_ID_SYS_STATUS: mav.MAV_DATA_STREAM_EXTENDED_STATUS,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS: mav.MAV_DATA_STREAM_EXTRA3,
    mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT: mav.MAV_DATA_STREAM_EXTRA3,
    mav.MAVLINK_MSG_ID_SYSTEM_TIME: mav.MAV_DATA_STREAM_EXTRA3,
}
#: PX4's onboard link streams ~1500 messages/s of wall time at 4x, which swamps a Python
#: bridge; those of these it sends are turned off first (docs/autopilots.md 3.2).
PX4_UNNEEDED_STREAMS = (30, 31, 105, 331, 32, 141, 83, 132, 85, 36, 74, 111, 230, 12901, 12904, 8, 380, 62, 87)
#: The capacity parameter of the first battery, in mAh.
CAPACITY_PARAM = {mav.MAV_AUTOPILOT_ARDUPILOTMEGA: "BATT_CAPACITY", mav.MAV_AUTOPILOT_PX4: "BAT1_CAPACITY"}


class Vehicle:
    """``name``: how events and errors call it (``uav_0``, ``non_agent_2``). ``orders``: what an
    agent's vehicle is flown under, None for a watched vehicle (never commanded).
    ``autopilot``: the operator's ``--autopilot``, an override checked against the HEARTBEAT (None:
    fly what the HEARTBEAT says). ``links``: the mission's ``LinkPool``, where entries of one URL
    (``URL#SYSID``) share a socket (None: a pool of its own)."""

    def __init__(
        self,
        name: str,
        url: str,
        cfg: MissionConfig,
        *,
        users: UserMap | None,
        orders: Orders | None = None,
        autopilot: str | None = None,
        signing_key: bytes | None = None,
        link_id: int = 0,
        tlog: Path | None = None,
        lockstep: bool = False,
        links: LinkPool | None = None,
    ):
        self.name, self.cfg, self.lockstep = name, cfg, lockstep
        self.link = (links or LinkPool()).open(url, signing_key=signing_key, link_id=link_id, tlog=tlog)
        self.pinned_sysid = split_sysid(url)[1]
        self.state = VehicleState()
        self.inbox = AcrInbox(users, cfg.episode.step_s)
        self.authority = Authority(name, self.state, self._modes_after)
        self.commander = Commander(self.link, self.state, name, self.authority)
        self.decoder = TelemetryDecoder(
            self.state,
            cfg.map.origin,
            cfg.sim.gps_noise_sigma_m,
            self.commander.on_ack,
            self.inbox.handlers(),
            on_reboot=self.request_streams,
            label=name,
            sysid=self.pinned_sysid,
        )
        self.camera = Camera(self.commander, self.state, len(cfg.camera.resolutions_p))
        self.gauge = BatteryGauge.from_config(cfg)
        self.requests: list[ParamRequest] = []
        self.stream_requests: dict[int, Pending] = {}  # message id -> its SET_MESSAGE_INTERVAL
        if autopilot is not None and autopilot not in AUTOPILOT_BY_NAME:
            raise ValueError(f"unknown autopilot {autopilot!r}: {' or '.join(AUTOPILOT_BY_NAME)}")
        self.expected_autopilot, self.orders = autopilot, orders
        self.flight: Any = None  # a FlightBackend once ``choose_flight`` has heard the autopilot

    @property
    def url(self) -> str:
        return self.link.given_url

    @property
    def sysid(self) -> int:
        """Its autopilot's system id, known from the first HEARTBEAT (which ``connect`` waits for)."""
        if self.state.sysid is None:
            raise LinkError(f"{self.name}: nothing heard yet, so no system id")
        return self.state.sysid

    @property
    def autopilot_name(self) -> str | None:
        return AUTOPILOT_NAMES.get(self.state.autopilot) if self.state.autopilot is not None else None

    def unheard(self) -> str:
        """``name (url)`` of a vehicle not heard, with the other systems that did answer there."""
        others = sorted(self.state.other_systems | self.link.unclaimed_systems)
        heard = f", where system ids {', '.join(map(str, others))} answer" if others else ""
        return f"{self.name} ({self.url}{heard})"

    def link_problems(self) -> list[str]:
        """A URL without ``#SYSID`` means the one vehicle that answers there: several autopilots
        heard on it is a refusal that names them."""
        if self.pinned_sysid is not None or not self.state.other_systems or self.state.sysid is None:
            return []
        ids = sorted({self.state.sysid, *self.state.other_systems})
        return [
            f"{self.name} ({self.url}): system ids {', '.join(map(str, ids))} answer there; "
            f"pick one with {self.url}#SYSID, e.g. {self.url}#{ids[0]}"
        ]

    def refuse_shared_link(self) -> None:
        """``Refusal`` (nothing armed) with ``link_problems``, if any."""
        problems = self.link_problems()
        if problems:
            raise Refusal("; ".join(problems))

    def choose_flight(self) -> FlightBackend:
        """The backend of the autopilot its HEARTBEAT names (``backends.BACKENDS``); ``Refusal``
        (nothing armed) when the bridge flies no such autopilot or the operator's ``--autopilot``
        says otherwise. An agent's backend is known only once the vehicle is heard."""
        heard, where = self.state.autopilot, f"{self.name} ({self.url})"
        if self.expected_autopilot is not None and AUTOPILOT_BY_NAME[self.expected_autopilot] != heard:
            raise Refusal(
                f"{where}: --autopilot {self.expected_autopilot} given, but its HEARTBEAT says "
                f"{describe_autopilot(heard)}"
            )
        backend = BACKENDS.get(heard) if heard is not None else None
        if backend is None:
            flown = " and ".join(describe_autopilot(a) for a in BACKENDS)
            raise Refusal(f"{where}: its HEARTBEAT says {describe_autopilot(heard)}; the bridge flies {flown} only")
        if self.orders is None:
            raise ValueError(f"{self.name} is watched, not flown")
        if not isinstance(self.flight, backend):
            self.flight = backend(self, self.orders)
        return self.flight

    # ------------------------------------------------------------ the link

    def pump(self) -> int:
        """Handle every message waiting; move commands and parameter requests on."""
        msgs = self.link.receive()
        for msg in msgs:
            beats = self.state.heartbeats
            self.decoder.feed(msg)
            if self.state.heartbeats != beats:
                self.authority.observe()
        self.commander.service()
        if self.requests:
            for r in self.requests:
                r.service()
            self.requests = [r for r in self.requests if not r.done]
        return len(msgs)

    def _modes_after(self, command: int) -> frozenset[str]:
        return self.flight.modes_after.get(command, frozenset()) if self.flight is not None else frozenset()

    @property
    def taken_over(self) -> bool:
        """The pilot in command has it (``authority``): the bridge commands it no more."""
        return not self.authority.may_command

    def param(self, name: str, value: float | None = None, tries: int = MAX_TRIES) -> ParamRequest:
        """Read a parameter, and set it to ``value`` if given and different."""
        request = ParamRequest(self.link, self.state, name, value, tries)
        self.requests.append(request)
        return request

    def request_streams(self) -> list[Pending]:
        """Ask for every message the bridge reads at its rate, one SET_MESSAGE_INTERVAL per id
        (they queue: an ACK names only the command). Again after a reboot."""
        px4 = self.state.autopilot == mav.MAV_AUTOPILOT_PX4
        pendings = [self._interval(i, -1) for i in PX4_UNNEEDED_STREAMS if px4 and i in self.state.seen_ids]
        rates = dict(STREAMS_HZ)
        if self.state.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA:
            rates.update(ARDUPILOT_STREAMS_HZ)
        if self.lockstep:
            rates.update(LOCKSTEP_STREAMS_HZ)
        self.stream_requests = {msg_id: self._interval(msg_id, 1e6 / hz) for msg_id, hz in rates.items()}
        return pendings + list(self.stream_requests.values())

    def _interval(self, msg_id: int, interval_us: float) -> Pending:
        return self.commander.command_long(
            mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us, what=f"interval of message {msg_id}"
        )

    def fall_back_to_data_streams(self) -> list[str]:
        """For each message whose interval the vehicle refused, REQUEST_DATA_STREAM its group (at
        the rate asked); returns the refused messages' names."""
        refused: list[str] = []
        groups: dict[int, float] = {}
        for msg_id, p in self.stream_requests.items():
            if p.done and not p.accepted and msg_id in DATA_STREAM_OF:
                refused.append(mav.mavlink_map[msg_id].msgname)
                group = DATA_STREAM_OF[msg_id]
                groups[group] = max(groups.get(group, 0.0), STREAMS_HZ.get(msg_id, 1.0))
        for group, hz in groups.items():
            self.link.mav.request_data_stream_send(self.state.sysid or 0, 1, group, int(max(hz, 1)), 1)
        return refused

    # ------------------------------------------------------------ what the mission reads

    def position_xy(self):
        return self.state.position_xy()

    def battery_wh(self) -> float:
        """Usable energy above the reserve, on the MDP's budget (see ``battery``)."""
        return self.gauge.usable_wh(self.state.battery)

    def consumed_wh(self) -> float | None:
        return consumed_wh(self.state.battery)

    def learn_capacity(self, capacity_mah: float | None) -> None:
        """The pack's capacity parameter as read (ArduPilot defaults to 3300 mAh; PX4 SIH says -1)."""
        if capacity_mah is not None and capacity_mah > 0:
            self.gauge.capacity_mah = capacity_mah

    def ready_problems(self) -> list[str]:
        """What the vehicle still lacks to fly a position mode (docs/autopilots.md 1.4, 3.3)."""
        st = self.state
        out = []
        if not st.has_fix:
            out.append(f"no 3D GPS fix (fix_type {st.fix_type}, {st.satellites or 0} satellites)")
        if st.home is None:
            out.append("no home position")
        if st.ekf_ready is False:
            out.append(f"EKF has no absolute position (flags {st.ekf_flags:#x})")
        if st.autopilot == mav.MAV_AUTOPILOT_PX4 and st.prearm_ok is False:
            out.append("pre-arm checks failing")
        if st.track is None and st.has_fix:
            out.append("no position report")
        if not st.battery.reports:  # preflight must not take an unheard pack for a full one
            out.append("no battery report (BATTERY_STATUS)")
        return out

    def close(self) -> None:
        self.link.close()


def watched_vehicle(cfg: MissionConfig, k: int, url: str, tlog_dir: Path | None, **link: Any) -> Vehicle:
    """Non-agent UAV ``k``, heard read-only and never commanded (the central loop's ``--watch``, a
    distributed mission's ground side), its link's frames in ``tlog_dir/non_agent_K.tlog``
    (None: not written); ``link``: ``Vehicle``'s link arguments."""
    tlog = tlog_dir / f"non_agent_{k}.tlog" if tlog_dir else None
    return Vehicle(f"non_agent_{k}", url, cfg, users=None, tlog=tlog, **link)
