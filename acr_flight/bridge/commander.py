"""Commands to one vehicle: COMMAND_LONG / COMMAND_INT answered by COMMAND_ACK, and flight modes.

Commands are pipelined: ``command_long``/``command_int`` send at once and return a ``Pending``; the mission sends
a whole step's commands to every vehicle, then pumps the links until every Pending has its ACK
(``Fleet.settle``). A COMMAND_ACK names only the command, so one command id to one component
is in flight at a time (later ones queue behind it); a command without an ACK is re-sent
every ``RESEND_S`` of wall time, with its confirmation field counting the tries, at most
``MAX_TRIES`` times. A loaded host delays real autopilots' ACKs by seconds (docs/autopilots.md 5), so
the wait is long and callers also take the vehicle's own state (armed, mode) as an answer.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable

from pymavlink import mavutil

from acr_flight.bridge.authority import FLIGHT_COMMANDS, Authority
from acr_flight.bridge.telemetry import VehicleState
from acr_flight.bridge.wire import LinkError, MavlinkConnection, mav

log = logging.getLogger(__name__)

RESEND_S = 2.0
MAX_TRIES = 6
ACCEPTED = (mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_IN_PROGRESS)
_RESULT_BY_VALUE = {k: v.name.removeprefix("MAV_RESULT_") for k, v in mav.enums["MAV_RESULT"].items()}


def result_name(result: int | None) -> str:
    return "no ACK" if result is None else _RESULT_BY_VALUE.get(result, str(result))


class Pending:
    """One command on its way: its ACK's MAV_RESULT once heard (``result``), or ``abandoned``
    after MAX_TRIES sends without one."""

    def __init__(self, what: str, command: int, component: int, send: Callable[[int], None]):
        self.what, self.command, self.component = what, command, component
        self._send = send
        self.tries = 0
        self.next_s = 0.0
        self.result: int | None = None
        self.abandoned = False
        self.cancelled = False
        self.withheld: str | None = None  # never sent, or no longer: the pilot in command has the vehicle

    @property
    def done(self) -> bool:
        return self.result is not None or self.abandoned or self.cancelled or self.withheld is not None

    @property
    def accepted(self) -> bool:
        return self.result in ACCEPTED

    def transmit(self) -> None:
        self._send(self.tries)
        self.tries += 1
        self.next_s = time.monotonic() + RESEND_S

    def outcome(self) -> str:
        if self.withheld is not None:
            return f"{self.what}: not sent, {self.withheld}"
        if self.cancelled:
            return f"{self.what}: not needed (the vehicle's state showed it)"
        if self.abandoned:
            return f"{self.what}: no COMMAND_ACK after {self.tries} tries"
        return f"{self.what}: {result_name(self.result)}"


class Commander:
    """Every command to one vehicle goes through here, so this is where the pilot in command's
    rule is kept: a flight command (``authority.FLIGHT_COMMANDS``) to a vehicle handed over is
    withheld, never sent."""

    def __init__(self, link: MavlinkConnection, state: VehicleState, label: str, authority: Authority):
        self.link, self.state, self.label, self.authority = link, state, label, authority
        self._queues: dict[tuple[int, int], deque[Pending]] = {}
        authority.on_takeover.append(lambda _: self.withhold_flight_commands())

    @property
    def target(self) -> int:
        if self.state.sysid is None:
            raise LinkError(f"{self.label}: no heartbeat heard yet")
        return self.state.sysid

    # ------------------------------------------------------------ sending

    def command_long(
        self,
        command: int,
        *params: float,
        component: int = 1,
        what: str | None = None,
        prelude: Callable[[], None] | None = None,
        modes: frozenset[str] | None = None,
    ) -> Pending:
        """``prelude`` is sent before each copy: a message that has no ACK of its own (a setpoint)
        and travels with this command, which the vehicle handles after it. ``modes``: the modes
        the command leaves the vehicle in, where it names them (default: the flight backend's)."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        target = self.target

        def send(attempt: int) -> None:
            if prelude is not None:
                prelude()
            self.link.mav.command_long_send(target, component, command, min(attempt, 255), *p)

        return self._submit(Pending(what or _command_name(command), command, component, send), modes)

    def command_int(
        self,
        command: int,
        frame: int,
        params: tuple[float, float, float, float],
        x: int,
        y: int,
        z: float,
        component: int = 1,
        what: str | None = None,
    ) -> Pending:
        """COMMAND_INT: positions as degE7 integers in a frame (it has no confirmation field)."""
        target = self.target

        def send(_: int) -> None:
            self.link.mav.command_int_send(target, component, frame, command, 0, 0, *params, x, y, float(z))

        return self._submit(Pending(what or _command_name(command), command, component, send))

    def _submit(self, pending: Pending, modes: frozenset[str] | None = None) -> Pending:
        if pending.command in FLIGHT_COMMANDS:
            if not self.authority.may_command:
                pending.withheld = f"the pilot in command has {self.label}"
                log.info("%s: %s", self.label, pending.outcome())
                return pending
            self.authority.expect(pending.command, modes)
        queue = self._queues.setdefault((pending.command, pending.component), deque())
        queue.append(pending)
        if len(queue) == 1:
            pending.transmit()
        return pending

    # ------------------------------------------------------------ answers

    def on_ack(self, msg) -> None:
        me = self.link.mav
        if msg.target_system not in (0, me.srcSystem) or msg.target_component not in (0, me.srcComponent):
            return  # another ground station's command (MAVSDK and QGroundControl share links)
        for key in ((msg.command, msg.get_srcComponent()), (msg.command, 0)):
            queue = self._queues.get(key)
            if queue:
                head = queue[0]
                head.result = msg.result
                log.debug("%s: %s", self.label, head.outcome())
                self._next(queue)
                return

    def service(self) -> None:
        """Re-send what waits too long for its ACK; give up after MAX_TRIES."""
        now = time.monotonic()
        for queue in self._queues.values():
            if queue and now >= queue[0].next_s:
                head = queue[0]
                if head.tries >= MAX_TRIES:
                    head.abandoned = True
                    log.warning("%s: %s", self.label, head.outcome())
                    self._next(queue)
                else:
                    head.transmit()

    def cancel(self, pending: Pending | None) -> None:
        """Stop re-sending a command whose effect the vehicle's state already shows (a copy sent
        late would undo what followed it: a second GUIDED re-centres a climbing ArduPilot's target)."""
        if pending is None or pending.done:
            return
        pending.cancelled = True
        queue = self._queues.get((pending.command, pending.component))
        if queue and queue[0] is pending:
            self._next(queue)
        elif queue:
            queue.remove(pending)

    def withhold_flight_commands(self) -> None:
        """Drop every flight command still waiting for its ACK: a re-sent copy would undo what the
        pilot just did."""
        for (command, _), queue in self._queues.items():
            if command in FLIGHT_COMMANDS:
                for pending in queue:
                    pending.withheld = f"the pilot in command took {self.label}"
                queue.clear()

    def _next(self, queue: deque[Pending]) -> None:
        queue.popleft()
        if queue:
            queue[0].transmit()

    @property
    def busy(self) -> bool:
        return any(self._queues.values())

    # ------------------------------------------------------------ modes

    def set_mode(self, name: str) -> Pending:
        return self.command_long(
            mav.MAV_CMD_DO_SET_MODE, *mode_params(self.state, name), what=f"mode {name}", modes=frozenset({name})
        )


def mode_params(state: VehicleState, name: str) -> tuple[float, ...]:
    """DO_SET_MODE parameters for a mode name in the vehicle's own flavour (pymavlink's tables:
    ArduPilot's per vehicle type, PX4's main and sub modes); raises LinkError if it has none."""
    if state.autopilot == mav.MAV_AUTOPILOT_PX4:
        value = mavutil.px4_map.get(name)
        if value is None:
            raise LinkError(f"PX4 has no mode {name!r} (has {sorted(mavutil.px4_map)})")
        return tuple(float(v) for v in value)
    mapping = mavutil.mode_mapping_byname(state.mav_type) if state.mav_type is not None else None
    if not mapping or name not in mapping:
        raise LinkError(f"the vehicle (type {state.mav_type}) has no mode {name!r}")
    return float(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(mapping[name])


def _command_name(command: int) -> str:
    entry = mav.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else f"command {command}"
