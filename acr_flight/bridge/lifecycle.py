"""One mission's lifecycle, the same for every command that flies one (``acr deploy``, ``acr mission
run``, ``acr evaluate --through-mavlink``: a ``Mission``; ``acr agent``: an onboard agent):
connect and preflight, arm and take off, the decision loop, then home and down.

There is one safety path, taken on every exit once anything is armed: an exception (a bug
included), Ctrl-C or SIGTERM (the commands turn it into Ctrl-C) hold every agent the bridge
still commands and bring it home (``emergency``). A lost link is the homecoming's (RTL
until it answers); a vehicle the pilot in command has taken is never commanded on any of these
paths (``authority``). Before arming, any problem refuses with nothing armed.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from acr_flight.actor import Scheme
from acr_flight.bridge.actions import move_speed_mps
from acr_flight.bridge.events import EventLog
from acr_flight.bridge.fleet import Fleet
from acr_flight.bridge.record import MissionResult
from acr_flight.bridge.vehicle import Vehicle
from acr_flight.bridge.waits import CONNECT_TIMEOUT_S
from acr_flight.bridge.wire import LinkError
from acr_flight.config import MissionConfig
from acr_flight.model import MdpParams

log = logging.getLogger(__name__)

#: Exit codes: flown and every agent the bridge still commands landed; failed mid-mission (the
#: fleet was held and sent home); refused before arming anything; flown, but an agent is
#: unaccounted for (not seen landed); stopped by Ctrl-C or SIGTERM (held, then brought home).
EXIT_FLOWN, EXIT_FAILED, EXIT_REFUSED, EXIT_UNACCOUNTED, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


class Flown(Protocol):
    """What the lifecycle flies: the central ``Mission`` (every agent from this process) and an
    ``onboard.OnboardAgent`` (one agent, its companion computer), which differ only in where the
    decision is made and how the leader's message travels."""

    p: MdpParams
    scheme: Scheme
    cfg: MissionConfig
    events: EventLog
    result: MissionResult
    unaccounted: list[str]

    @property
    def agents(self) -> list[Vehicle]: ...

    @property
    def fleet(self) -> Fleet | None: ...

    def prepare(self, connect_timeout_s: float, briefing: list | None = None, dry_run: bool = False) -> None: ...

    def take_off(self) -> None: ...

    def fly(self) -> MissionResult: ...

    def come_home(self) -> list[str]: ...

    def dry_run(self) -> list[str]: ...

    def pump(self) -> None: ...


@dataclass(frozen=True)
class Outcome:
    """How a mission ended, as the exit code and the keys summary.json records it by."""

    exit_code: int
    error: str | None = None
    refused: bool = False
    interrupted: bool = False
    wall_time_s: float = 0.0
    would_send: list[str] = field(default_factory=list)  # a dry run's commands, none sent

    def record(self) -> dict:
        out: dict = {"wall_time_s": round(self.wall_time_s, 2)}
        if self.error is not None:
            out["error"] = self.error
        if self.refused:
            out["refused"] = True
        if self.interrupted:
            out["interrupted"] = True
        if self.would_send:
            out["would_send"] = self.would_send
        return out


def fly(
    mission: Flown,
    *,
    briefing: list | None = None,
    connect_timeout_s: float = CONNECT_TIMEOUT_S,
    dry_run: bool = False,
    land: bool = True,
    say: Callable[[str], None] = lambda text: None,
) -> Outcome:
    """Fly ``mission`` from connecting to landing; ``say`` hears the lines a command prints.
    ``land``: come home at the end (an evaluation episode ends in the air, its simulator stopped)."""
    t0 = time.monotonic()

    def outcome(code: int, **kw) -> Outcome:
        return Outcome(code, wall_time_s=time.monotonic() - t0, **kw)

    try:
        mission.prepare(connect_timeout_s, briefing, dry_run=dry_run)
    except LinkError as e:
        say(f"refused, nothing armed: {e}")
        return outcome(EXIT_REFUSED, error=str(e), refused=True)
    except KeyboardInterrupt:
        say("interrupted before arming: nothing armed")
        return outcome(EXIT_INTERRUPTED, interrupted=True)
    if dry_run:
        would = mission.dry_run()
        for line in would:
            say(f"dry run, would send: {line}")
        return outcome(EXIT_FLOWN, would_send=would)
    try:
        mission.take_off()
        flown = ", ".join(sorted({v.autopilot_name or "?" for v in mission.agents}))
        say(f"airborne, flying {mission.p.num_steps} steps ({mission.scheme}, {flown})")
        mission.fly()
        if land:
            mission.come_home()
    except KeyboardInterrupt:
        say("interrupted by the operator: every vehicle it still commands holds, then comes home")
        emergency(mission, "interrupted by the operator")
        return outcome(EXIT_INTERRUPTED, interrupted=True)
    except Exception as e:  # after arming every failure, a bug included, brings the fleet home
        if not isinstance(e, LinkError):
            log.exception("internal error after arming")
        say(f"failed: {e}; every vehicle it still commands holds, then comes home")
        emergency(mission, f"failure: {e}")
        return outcome(EXIT_FAILED, error=str(e))
    if mission.unaccounted:
        return outcome(EXIT_UNACCOUNTED, error=f"unaccounted for: {', '.join(mission.unaccounted)}")
    return outcome(EXIT_FLOWN)


def emergency(mission: Flown, why: str) -> list[str]:
    """After an exception with agents armed: hold every heard armed agent the bridge still commands
    where it is, then bring the fleet home; returns those unaccounted for. A second Ctrl-C stops
    watching (the vehicles fly on by themselves); links that fail leave each agent its own RTL."""
    mission.events.add("emergency", f"{why}: hold, then home", mission.result.steps)
    speed = move_speed_mps(mission.cfg)
    fleet = mission.fleet
    assert fleet is not None  # made with the links, before anything can be armed
    try:
        holds = [
            v.flight.hold(speed) for v in mission.agents if v.state.armed and not fleet.lost(v) and not v.taken_over
        ]
        fleet.settle(holds)
        return mission.come_home()
    except KeyboardInterrupt:
        mission.events.add("emergency", "stopped watching the return home")
    except LinkError as e:
        mission.events.add("emergency", f"return home not watched ({e}): RTL sent to every agent it still commands")
        for v in mission.agents:
            v.flight.rtl()  # withheld by the commander for a vehicle the pilot in command has
        mission.pump()
    mission.unaccounted = [v.name for v in mission.agents if (v.state.armed or fleet.lost(v)) and not v.taken_over]
    return mission.unaccounted


class MissionFailed(LinkError):
    """A mission that was refused or failed (``Outcome.error`` says why)."""


def run(mission: Flown, land: bool = True) -> MissionResult:
    """``fly`` for library callers (evaluation episodes, benchmarks, tests): the result of a mission
    flown, or ``MissionFailed`` (``KeyboardInterrupt`` for Ctrl-C) once the fleet is safe."""
    outcome = fly(mission, land=land)
    if outcome.interrupted:
        raise KeyboardInterrupt
    if outcome.exit_code not in (EXIT_FLOWN, EXIT_UNACCOUNTED):
        raise MissionFailed(outcome.error or f"exit {outcome.exit_code}")
    return mission.result
