"""The paper's test protocol flown through MAVLink: each episode a fresh simulator, the bridge, a policy.

``acr evaluate --through-mavlink`` holds these figures beside the env's, so the
report shows what the wire costs: position fixes, the leader link, take-off
energy, the simulator's own malfunction draws. ``--autopilot`` picks the flavour: the
simulator speaks it and the bridge flies it with that stack's backend (the bridge refuses a
vehicle whose HEARTBEAT names another autopilot, so an episode flown is one of that flavour).
"""

from __future__ import annotations

import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import yaml

from acr_flight.bridge import lifecycle
from acr_flight.bridge.mission import Endpoints, Mission
from acr_flight.config import MissionConfig
from acr_flight.launch import ProcessOwner, free_base_port, sim_mesh_url, start_simulator
from acr_flight.learn.policy import Policy


def fly_episode(cfg: MissionConfig, policy: Policy, seed: int, autopilot: str = "px4", tlog_dir: Path | None = None):
    """One mission on a new lockstep simulator of the ``autopilot`` flavour, seeded ``seed``;
    returns its MissionResult. ``tlog_dir``: where each vehicle link's .tlog goes (None: none)."""
    m, k = cfg.fleet.num_agents, cfg.fleet.num_non_agents
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "mission.yaml"
        path.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
        base = free_base_port(m + k)
        endpoints = Endpoints(
            [f"udpin:127.0.0.1:{base + i}" for i in range(m)],
            [f"udpin:127.0.0.1:{base + m + j}" for j in range(k)],
            sim_mesh_url(base),  # the simulator's ground station briefs the users there
            lockstep=True,
            autopilot=autopilot,
            tlog_dir=tlog_dir,
        )
        mission = Mission(cfg, policy, endpoints, seed=seed)  # listening before the simulator runs
        try:
            with ProcessOwner() as owner:
                sim = owner.own(start_simulator(str(path), base, seed, autopilot))
                sim.wait_ready()
                return lifecycle.run(mission, land=False)
        finally:
            mission.close()


@dataclass(frozen=True)
class WireRollout:
    """The protocol's figures flown through MAVLink, per t averaged over episodes, in the form of
    ``protocol.rollout``'s (``support_rate``, ``mean_resolution``, ``users_per_uav``), on the
    ``autopilot`` flavour; ``events`` holds each episode's mission events. ``record()`` is what
    results.json holds under a scheme's ``through_mavlink``."""

    autopilot: str
    support_rate: list[float]
    mean_resolution: list[float]
    users_per_uav: list[list[float]]
    events: list[list[dict]]

    def difference(self, env_support_rate) -> list[float]:
        """Support through the wire less the env's, per t: what the wire costs."""
        return (np.asarray(self.support_rate) - np.asarray(env_support_rate)).tolist()

    def record(self) -> dict:
        return asdict(self)


def rollout_through_mavlink(
    cfg: MissionConfig, policy: Policy, episodes: int, seed: int = 0, on_episode=None, autopilot: str = "px4"
) -> WireRollout:
    """The test protocol's episodes, each a mission on a fresh simulator of the ``autopilot``
    flavour. A step an episode did not reach (every agent home on its reserve) counts as zero
    support."""
    t_max, u = cfg.episode.num_steps, cfg.num_uavs
    support = np.zeros((episodes, t_max))
    resolution = np.full((episodes, t_max), np.nan)
    users = np.zeros((episodes, t_max, u))
    events = []
    for e in range(episodes):
        r = fly_episode(cfg, policy, seed + e, autopilot)
        n = r.steps
        support[e, :n] = r.support_rate
        resolution[e, :n] = r.mean_resolution
        users[e, :n] = r.users_per_uav
        events.append(r.events)
        if on_episode is not None:
            on_episode()
    return WireRollout(
        autopilot=autopilot,
        support_rate=support.mean(0).tolist(),
        mean_resolution=np.nan_to_num(np.nanmean(resolution, 0)).tolist(),
        users_per_uav=users.mean(0).tolist(),
        events=events,
    )
