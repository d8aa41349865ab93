"""A mission's record: each decision step as it ended (``MissionResult``, the central loop's and
the onboard agents' merged reports alike), and the files it is written to (summary.json,
setpoints.json; docs/interfaces.md gives summary.json's schema)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from acr_flight import model
from acr_flight.bridge import battery
from acr_flight.model import World

if TYPE_CHECKING:
    from acr_flight.replay.recording import MissionRecorder

#: summary.json's schema (docs/interfaces.md): 2 added ``taken_over`` and this field itself.
SUMMARY_SCHEMA_VERSION = 2


@dataclass
class MissionResult:
    steps: int = 0
    support_rate: list[float] = field(default_factory=list)
    mean_resolution: list[float] = field(default_factory=list)
    users_per_agent: list[list[int]] = field(default_factory=list)
    users_per_uav: list[list[int]] = field(default_factory=list)
    holder: list[list[int]] = field(default_factory=list)
    rewards: list[list[float]] = field(default_factory=list)
    actions: list[list[int]] = field(default_factory=list)
    energy_wh: list[float] = field(default_factory=list)  # per agent, the model's, whole mission
    energy_model_wh: list[list[float]] = field(default_factory=list)  # per step, per agent: e^b + e^c
    energy_measured_wh: list[list[float | None]] = field(default_factory=list)  # per step, per agent
    battery_wh: list[list[float]] = field(default_factory=list)
    agent_xy: list[list[list[float]]] = field(default_factory=list)  # per step, per agent, where it ended
    agent_alive: list[list[bool]] = field(default_factory=list)
    user_xy: list[list[float]] = field(default_factory=list)  # the users' last known positions
    leader: list[int | None] = field(default_factory=list)
    unaccounted: list[str] = field(default_factory=list)  # the agents not seen landed
    events: list[dict] = field(default_factory=list)  # records {kind, step, uav, text}
    taken_over: list[dict] = field(default_factory=list)  # authority.Takeover records: the pilot in command's
    decision_overhead_s: list[float] = field(default_factory=list)
    leader_link: dict = field(default_factory=dict)
    tolerances: dict = field(default_factory=dict)  # by agent name: tolerance.Tolerances.record()

    def record(
        self,
        world: World,
        out: model.StepOutcome,
        actions,
        leader: int | None,
        recorder: MissionRecorder | None = None,
        measured_wh: list[float | None] | None = None,
        wall_s: float | None = None,
    ) -> None:
        """Append decision step ``world.t`` as it ended (``world``, B = 1, holding ``out.holder``),
        at ``wall_s`` (Unix seconds; None: now)."""
        m, alive = len(actions), world.agent_alive[0]
        self.steps = int(world.t[0])
        self.support_rate.append(float(out.support_rate[0]))
        self.mean_resolution.append(float(out.resolution_p[0][alive].mean()) if alive.any() else 0.0)
        self.users_per_agent.append(out.users_per_uav[0, :m].tolist())
        self.users_per_uav.append(out.users_per_uav[0].tolist())
        self.holder.append(out.holder[0].tolist())
        self.rewards.append(out.rewards.total[0].tolist())
        self.actions.append([int(a) for a in actions])
        self.energy_model_wh.append((world.energy.flight_wh[0] + world.energy.camera_wh[0]).round(4).tolist())
        self.energy_measured_wh.append(measured_wh if measured_wh is not None else [None] * m)
        self.battery_wh.append(world.battery_wh[0].tolist())
        self.agent_xy.append(world.agent_xy[0].round(2).tolist())
        self.agent_alive.append(alive.tolist())
        self.user_xy = world.user_xy[0].round(2).tolist()
        self.leader.append(leader)
        if recorder is not None:
            recorder.log_step(self.steps, world, float(out.support_rate[0]), leader, actions, wall_s)

    def summary(self, links: dict | None = None) -> dict:
        """summary.json's mission figures, under its schema version (docs/interfaces.md), with
        ``links`` (``links_record``: what the vehicles behind the links said of themselves)."""
        fields = {k: getattr(self, k) for k in self.__dataclass_fields__}
        return {"schema_version": SUMMARY_SCHEMA_VERSION, **fields, **(links or {})}


def links_record(agents, links) -> dict:
    """summary.json's account of the vehicles (``vehicle.Vehicle``): how each agent's battery and
    camera were read, each vehicle's autopilot (``links``: agents and watched), the .tlogs and the
    frames dropped for their signature. ``merge_links_records`` joins those of several processes."""
    return {
        "battery": {
            "mapping": battery.MAPPING,
            "source": {v.name: v.gauge.source(v.state.battery) for v in agents},
            "capacity_mah": {v.name: v.gauge.capacity_mah for v in agents},
        },
        "camera": {v.name: v.camera.describe() for v in agents},
        "autopilots": {v.name: v.autopilot_name or v.state.autopilot for v in links},
        "tlogs": sorted(str(v.link.tlog.path) for v in links if v.link.tlog is not None),
        "rejected_signature": sum(v.link.rejected_signature for v in links),
    }


def merge_links_records(records: list[dict]) -> dict:
    """One ``links_record`` of the vehicles of every record (each process's own), in their order."""
    out = links_record([], [])
    for r in records:
        out["battery"]["source"] |= r["battery"]["source"]
        out["battery"]["capacity_mah"] |= r["battery"]["capacity_mah"]
        out["camera"] |= r["camera"]
        out["autopilots"] |= r["autopilots"]
        out["tlogs"] = sorted(out["tlogs"] + r["tlogs"])
        out["rejected_signature"] += r["rejected_signature"]
    return out


def energy_delta_wh(now: float | None, before: float | None) -> float | None:
    """A step's measured energy from the consumed energy at its ends (None where unknown)."""
    return None if now is None or before is None else round(now - before, 4)


def write_setpoints(fence_log, out_dir: Path) -> Path:
    """setpoints.json: every setpoint as the geofence passed it on, in the order sent."""
    path = out_dir / "setpoints.json"
    path.write_text(json.dumps([s.__dict__ for s in fence_log]))
    return path


def write_summary(summary: dict, out_dir: Path, extra: dict | None = None) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "summary.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({**summary, **(extra or {})}, indent=1))
    tmp.replace(path)
    return path
