"""Mission events as structured records: ``{"kind", "step", "uav", "text"}`` in summary.json
(docs/interfaces.md: records with a ``text`` field) and in the recording.

``kind`` is a short fixed word ("lost", "failsafe", "vehicle_says", "leader", ...), so tests and
tools select events by what happened, not by searching their wording; ``once`` keeps one record
per (kind, uav) for conditions that persist. Each event keeps the wall time it happened at, which
places it on the vehicles' clock in the recording (an onboard agent's events reach the recording
only when its report is merged).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Event:
    kind: str
    step: int | None
    uav: str | None
    text: str
    wall_s: float = field(default_factory=time.time, compare=False)  # Unix seconds, as .tlog stamps are

    def record(self) -> dict:
        """The event as summary.json holds it (its wall time is the recording's)."""
        return {"kind": self.kind, "step": self.step, "uav": self.uav, "text": self.text}


class EventLog:
    """``records``: the events as summary.json holds them (a list a ``MissionResult`` may share)."""

    def __init__(self, recorder=None, records: list[dict] | None = None):
        self.recorder = recorder
        self.events: list[Event] = []
        self.records: list[dict] = records if records is not None else []
        self._once: set[tuple[str, str | None]] = set()
        self._listeners: list[Callable[[Event], None]] = []

    def subscribe(self, listener: Callable[[Event], None]) -> None:
        """``listener`` hears every event from now on, as it happens (the CLI prints some)."""
        self._listeners.append(listener)

    def add(
        self,
        kind: str,
        text: str,
        step: int | None = None,
        uav: str | None = None,
        once: bool = False,
        wall_s: float | None = None,
    ) -> None:
        """``wall_s``: when it happened, where that was before now (a merged report's events)."""
        if once:
            if (kind, uav) in self._once:
                return
            self._once.add((kind, uav))
        event = Event(kind, step, uav, text) if wall_s is None else Event(kind, step, uav, text, wall_s)
        self.events.append(event)
        self.records.append(event.record())
        log.info("%s%s%s", f"step {step}: " if step is not None else "", f"{uav}: " if uav else "", text)
        if self.recorder is not None:
            self.recorder.log_event(step or 0, f"{uav + ': ' if uav else ''}{text}", event.wall_s)
        for listener in self._listeners:
            listener(event)
