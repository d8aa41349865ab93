"""Mission recordings (.rrd) for the rerun viewer, in the designed layout (``layout``).

``MissionRecorder`` keeps a mission's decision steps and the bridge's events as they happen
(microseconds per step) and writes ``mission.rrd`` when it is closed: the layout's blueprint,
the decision-step layer and, given the mission's own .tlogs (``tlog.read_flight``), the flight
layer at telemetry rate, every decision placed on the vehicles' clock at the moment the bridge
made it. ``write_flight_recording`` makes the same layout from .tlogs alone. ``read_recording``
reads a file back with rerun's own reader (tests and tools use it).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterable
from datetime import timedelta
from pathlib import Path

import numpy as np
import pyarrow as pa
import rerun as rr

from acr_flight.config import ConfigError
from acr_flight.model import MdpParams, World
from acr_flight.replay import layout as L
from acr_flight.replay.tlog import Flight

log = logging.getLogger(__name__)

#: Chunks gather for a minute (or 4 MiB) before they are written: the default 200 ms tick made
#: one chunk of ~1.7 kB overhead per row (1.18 MB for a 40-step mission).
BATCHER = rr.ChunkBatcherConfig(flush_tick=timedelta(seconds=60), flush_num_bytes=4 << 20)


class RecordingError(ConfigError):
    """The recording cannot be written where it was asked to go (``--out``, ``--save``): one line, exit 2."""


def _open(path: Path, recording_id: str, layout: L.Layout) -> rr.RecordingStream:
    """A stream saving to ``path`` with the layout's blueprint made active: the web viewer keeps
    a layout per application id, and a default-only blueprint would lose to one it kept."""
    rec = rr.RecordingStream("acr_flight", recording_id=recording_id, batcher_config=BATCHER)
    rec.set_log_time_enabled(False)  # written after the fact: the logging wall time means nothing
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        rec.save(str(path))
    except (OSError, RuntimeError) as e:  # rerun reports the file it cannot create as a RuntimeError
        raise RecordingError(f"{path}: cannot write the recording: {e}") from None
    rec.send_blueprint(layout.blueprint(), make_active=True, make_default=True)
    layout.log_static(rec)
    return rec


def _close(rec: rr.RecordingStream) -> None:
    rec.flush()
    rec.disconnect()


class MissionRecorder:
    """Writes one mission to an .rrd file when closed; safe to ``close`` more than once (Ctrl-C paths)."""

    def __init__(self, path: str | Path, params: MdpParams, mission_id: str = "mission"):
        self.path = Path(path)
        self.p = params
        self.mission_id = mission_id
        self.steps: list[L.StepRecord] = []
        self.events: list[tuple[int, float, str]] = []  # (steps done, wall time, text)
        self._open = True

    def log_step(
        self,
        t: int,
        world: World,
        support_rate: float,
        leader: int | None = None,
        actions: Iterable[int] | None = None,
        wall_s: float | None = None,
    ) -> None:
        """Keep decision step ``t`` of a world of one (B = 1), as it ended (at ``wall_s``, Unix
        seconds; None: now)."""
        self.steps.append(
            L.StepRecord(
                t=int(t),
                wall_s=time.time() if wall_s is None else wall_s,
                agent_xy=np.array(world.agent_xy[0], dtype=np.float64),
                res_idx=np.array(world.res_idx[0]),
                battery_wh=np.array(world.battery_wh[0], dtype=np.float64),
                agent_alive=np.array(world.agent_alive[0], dtype=bool),
                non_agent_xy=np.array(world.non_agent_xy[0], dtype=np.float64).reshape(-1, 2),
                non_agent_alive=np.array(world.non_agent_alive[0], dtype=bool),
                user_xy=np.array(world.user_xy[0], dtype=np.float64),
                holder=np.array(world.holder[0]),
                support_rate=float(support_rate),
                leader=None if leader is None else int(leader),
                actions=None if actions is None else np.array([int(a) for a in actions]),
            )
        )

    def log_event(self, t: float, text: str, wall_s: float | None = None) -> None:
        """An event of the bridge after ``t`` decision steps (at ``wall_s``; None: now)."""
        self.events.append((int(t), time.time() if wall_s is None else wall_s, text))

    def close(self, flight: Flight | None = None) -> None:
        """Write the recording: the decision steps and events, and ``flight`` (the mission's own
        .tlogs, ``tlog.read_mission_flight``) for the flight layer."""
        if not self._open:
            return
        self._open = False
        t0 = time.perf_counter()
        p = self.p
        names = L.uav_names(p.num_agents, p.num_non_agents)
        if flight is not None:
            names += [v.name for v in flight.vehicles if v.name not in names]
        layout = L.Layout(
            names,
            [not n.startswith("non_agent_") for n in names],
            p.width_m,
            p.height_m,
            has_steps=bool(self.steps),
            has_flight=flight is not None,
        )
        rec = _open(self.path, self.mission_id, layout)
        try:
            if flight is not None:
                step_end_s = flight.sim_time_at([s.wall_s for s in self.steps])
                event_s = [float(s) for s in flight.sim_time_at([w for _, w, _ in self.events])]
            else:
                step_end_s = np.array([s.t * p.step_s for s in self.steps], dtype=np.float64)
                event_s = [t * p.step_s for t, _, _ in self.events]
            L.log_steps(rec, layout, p, self.steps, step_end_s, flight)
            if flight is not None:
                L.log_flight(rec, layout, flight, step_end_s, p.step_s)
            wall = flight is not None
            events: list[tuple[float, int | None, float | None, str]] = [
                (s, t, w if wall else None, text) for s, (t, w, text) in zip(event_s, self.events)
            ]
            L.log_events(rec, events)
        finally:
            _close(rec)
        log.info("%s: %d steps written in %.2f s", self.path, len(self.steps), time.perf_counter() - t0)


def write_flight_recording(path: str | Path, flight: Flight, recording_id: str = "flight") -> Path:
    """The layout from .tlogs alone (``tlog.read_flight``): tracks, altitude, battery, modes, messages."""
    names = [v.name for v in flight.vehicles]
    layout = L.Layout(
        names,
        [not n.startswith("non_agent_") for n in names],
        flight.width_m,
        flight.height_m,
        has_steps=False,
        has_flight=True,
    )
    rec = _open(Path(path), recording_id, layout)
    try:
        L.log_flight(rec, layout, flight)
    finally:
        _close(rec)
    return Path(path)


def read_recording(path: str | Path) -> dict[str, list[dict]]:
    """Entity path -> rows (one dict of column -> Python value per logged row; times as integers:
    nanoseconds for durations and timestamps, the index for sequences)."""
    from rerun.chunk import RrdReader

    out: dict[str, list[dict]] = {}
    for chunk in RrdReader(str(path)).stream():
        batch = chunk.to_record_batch()
        cols = {n: batch.column(n) for n in batch.schema.names if n not in ("log_time", "rerun.controls.RowId")}
        temporal = {n for n, c in cols.items() if pa.types.is_temporal(c.type)}
        for row in range(batch.num_rows):
            entry = {}
            for name, col in cols.items():
                v = col[row]
                entry[name] = v.value if name in temporal else v.as_py()
            out.setdefault(chunk.entity_path, []).append(entry)
    return out
