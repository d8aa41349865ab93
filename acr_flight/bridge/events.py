"""Mission events as structured records: ``{"kind", "step", "uav", "text"}`` in summary.json
(docs/interfaces.md: records with a ``text`` field) and in the recording.

``kind`` is a short fixed word ("lost", "failsafe", "vehicle_says", "leader", ...), so tests and
tools select events by what happened, not by searching their wording; ``once`` keeps one record
per (kind, uav) for conditions that persist.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import asdict, dataclass

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Event:
    kind: str
    step: int | None
    uav: str | None
    text: str

    def record(self) -> dict:
        return asdict(self)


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

    def add(self, kind: str, text: str, step: int | None = None, uav: str | None = None, once: bool = False) -> None:
        if once:
            if (kind, uav) in self._once:
                return
            self._once.add((kind, uav))
        event = Event(kind, step, uav, text)
        self.events.append(event)
        self.records.append(event.record())
        log.info("%s%s%s", f"step {step}: " if step is not None else "", f"{uav}: " if uav else "", text)
        if self.recorder is not None:
            self.recorder.log_event(step or 0, f"{uav + ': ' if uav else ''}{text}")
        for listener in self._listeners:
            listener(event)
