"""Mission recordings for the rerun viewer, on a sim-time timeline.

One ``MissionRecorder`` per mission writes ``mission.rrd``: the map, users
coloured by the UAV that holds them, UAVs with trails, coverage circles sized by
resolution, failed UAVs, leader links, battery and support-rate plots, and the
action each agent took. ``read_recording`` reads a file back with rerun's own
reader (tests and tools use it).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import rerun as rr

from acr_flight.model import ACTION_NAMES, MdpParams, World

log = logging.getLogger(__name__)

#: One colour per UAV index (agents first); unheld users are grey, failed UAVs red.
PALETTE = np.array(
    [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [188, 189, 34],
        [23, 190, 207],
        [127, 127, 127],
        [90, 60, 200],
    ],
    dtype=np.uint8,
)
UNHELD = np.array([170, 170, 170], dtype=np.uint8)
FAILED = np.array([220, 20, 20], dtype=np.uint8)


def uav_colour(i: np.ndarray | int) -> np.ndarray:
    return PALETTE[np.asarray(i) % len(PALETTE)]


class MissionRecorder:
    """Writes one mission to an .rrd file; safe to ``close`` more than once (Ctrl-C paths)."""

    def __init__(self, path: str | Path, params: MdpParams, mission_id: str = "mission"):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.p = params
        self.rec = rr.RecordingStream("acr_flight", recording_id=mission_id)
        self.rec.save(str(self.path))
        log.debug("recording mission %s to %s", mission_id, self.path)
        self._trails: list[list[tuple[float, float]]] = [[] for _ in range(params.num_agents)]
        self._open = True
        w, h = params.width_m, params.height_m
        self.rec.log(
            "map/bounds",
            rr.LineStrips2D([[[0, 0], [w, 0], [w, h], [0, h], [0, 0]]], colors=[[80, 80, 80]]),
            static=True,
        )

    def log_step(
        self, t: int, world: World, support_rate: float, leader: int | None = None, actions: Iterable[int] | None = None
    ) -> None:
        """Log one decision step of a world of one (B = 1), as it ended."""
        rec, p = self.rec, self.p
        m = p.num_agents
        agent_xy, agent_alive, battery_wh = world.agent_xy[0], world.agent_alive[0], world.battery_wh[0]
        non_agent_xy, non_agent_alive = world.non_agent_xy[0], world.non_agent_alive[0]
        user_xy, holder = world.user_xy[0], world.holder[0]
        agent_radius_m = p.coverage_radius_m[world.res_idx[0]]
        rec.set_time("sim_time", duration=float(t) * p.step_s)
        rec.set_time("step", sequence=int(t))
        colours = np.where((holder >= 0)[:, None], uav_colour(np.maximum(holder, 0)), UNHELD)
        rec.log("map/users", rr.Points2D(user_xy, colors=colours, radii=12.0))
        ids = np.arange(m)
        agent_colours = np.where(agent_alive[:, None], uav_colour(ids), FAILED)
        rec.log(
            "map/agents",
            rr.Points2D(
                agent_xy,
                colors=agent_colours,
                radii=30.0,
                labels=[f"uav_{i}" + (" (leader)" if i == leader else "") for i in ids],
            ),
        )
        rec.log(
            "map/coverage/agents",
            rr.Ellipses2D(
                centers=agent_xy[agent_alive],
                half_sizes=np.repeat(agent_radius_m[agent_alive, None], 2, 1),
                colors=uav_colour(ids[agent_alive]),
            ),
        )
        if len(non_agent_xy):
            k_ids = np.arange(m, m + len(non_agent_xy))
            rec.log(
                "map/non_agents",
                rr.Points2D(
                    non_agent_xy,
                    radii=25.0,
                    labels=[f"non_agent_{k}" for k in range(len(non_agent_xy))],
                    colors=np.where(non_agent_alive[:, None], uav_colour(k_ids), FAILED),
                ),
            )
            rec.log(
                "map/coverage/non_agents",
                rr.Ellipses2D(
                    centers=non_agent_xy[non_agent_alive],
                    half_sizes=np.full((int(non_agent_alive.sum()), 2), p.non_agent_radius_m),
                    colors=uav_colour(k_ids[non_agent_alive]),
                ),
            )
        failed = np.concatenate([agent_xy[~agent_alive], non_agent_xy[~non_agent_alive]])
        rec.log("map/failed", rr.Points2D(failed, colors=FAILED, radii=45.0))
        for i in range(m):
            self._trails[i].append((float(agent_xy[i, 0]), float(agent_xy[i, 1])))
        rec.log("map/trails", rr.LineStrips2D([np.array(tr) for tr in self._trails], colors=uav_colour(ids)))
        if leader is not None and 0 <= leader < m:
            senders = [i for i in range(m) if i != leader and agent_alive[i]]
            rec.log(
                "map/leader_links",
                rr.Arrows2D(
                    origins=agent_xy[senders], vectors=agent_xy[leader] - agent_xy[senders], colors=uav_colour(leader)
                ),
            )
        else:
            rec.log("map/leader_links", rr.Clear(recursive=False))
        for i in range(m):
            rec.log(f"plots/battery_wh/uav_{i}", rr.Scalars(float(battery_wh[i])))
        rec.log("plots/support_rate", rr.Scalars(float(support_rate)))
        if actions is not None:
            for i, a in enumerate(actions):
                rec.log(f"actions/uav_{i}", rr.TextLog(ACTION_NAMES[int(a)]))

    def log_event(self, t: float, text: str) -> None:
        self.rec.set_time("sim_time", duration=float(t) * self.p.step_s)
        self.rec.log("events", rr.TextLog(text, level=rr.TextLogLevel.WARN))

    def close(self) -> None:
        if self._open:
            self._open = False
            self.rec.flush()
            self.rec.disconnect()


def read_recording(path: str | Path) -> dict[str, list[dict]]:
    """Entity path -> rows (one dict of column -> Python value per logged row)."""
    from rerun.chunk import RrdReader

    out: dict[str, list[dict]] = {}
    for chunk in RrdReader(str(path)).stream():
        batch = chunk.to_record_batch()
        cols = {n: batch.column(n) for n in batch.schema.names if n not in ("log_time", "rerun.controls.RowId")}
        for row in range(batch.num_rows):
            entry = {}
            for name, col in cols.items():
                v = col[row]
                entry[name] = v.value if hasattr(v, "value") and name in ("sim_time",) else v.as_py()
            out.setdefault(chunk.entity_path, []).append(entry)
    return out
