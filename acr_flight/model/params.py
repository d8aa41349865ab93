"""The model's constants: the paper's numbers and docs/model.md's decisions, derived once from a config.

Every array in ``acr_flight.model`` has a leading batch axis B. Shapes: M agents,
K non-agent UAVs, U = M + K UAVs (agents first), N users, I resolutions.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from acr_flight.config import MissionConfig

NUM_ACTIONS = 10


#: Action ids in the paper's order (docs/model.md).
ACTION_NAMES = ("+x", "-x", "+y", "-y", "+x+y", "+x-y", "-x+y", "-x-y", "res-", "res+")


@dataclass(frozen=True)
class MdpParams:
    """Constants of the model, derived once from a mission config."""

    width_m: float
    height_m: float
    num_agents: int
    num_non_agents: int
    num_users: int
    num_steps: int
    step_s: float
    cruise_speed_mps: float
    resolutions_p: np.ndarray  # (I,)
    resolution_rank: np.ndarray  # (I,) rank of each among all the fleet's resolutions, from 1 (C2)
    non_agent_rank: int
    num_ranks: int  # distinct resolutions in the fleet, agents' and non-agents'
    coverage_radius_m: np.ndarray  # (I,) R(q)
    camera_power_w: np.ndarray  # (I,)
    hover_power_w: float
    cruise_power_w: float
    battery_wh: float
    non_agent_resolution_p: float
    non_agent_radius_m: float
    non_agent_distance_m: float
    non_agent_failure_prob: float
    rho_e1: float
    rho_e2: float
    rho_c: float
    rho_u: float
    overlap_threshold: float
    user_clusters: int  # 0: users uniform on the map; C: C tight groups (``sample_layout``)
    clustered_share: float  # the probability that a world's users are grouped: 1 clustered, in (0, 1) mixed
    cluster_sigma_m: float
    cluster_margin_m: float
    coverage_grid_cells: int  # G: the observation's G x G grid of Lambda_m; 0 = none
    move_m: np.ndarray = field(repr=False)  # (11, 2) displacement per action, then a dead agent's: none
    res_delta: np.ndarray = field(repr=False)  # (11,) resolution index change per action, then a dead agent's

    @classmethod
    def from_config(cls, cfg: MissionConfig) -> MdpParams:
        a, b = cfg.actions.alpha_m, cfg.actions.beta_m
        move = np.array(
            [[a, 0], [-a, 0], [0, a], [0, -a], [b, b], [b, -b], [-b, b], [-b, -b], [0, 0], [0, 0], [0, 0]],
            dtype=np.float64,
        )
        res_delta = np.array([0] * 8 + [-1, 1, 0], dtype=np.int64)
        q = np.asarray(cfg.camera.resolutions_p, dtype=np.float64)
        q0, r0 = q[0], cfg.camera.base_radius_m
        na_q = float(cfg.fleet.non_agent_resolution_p)
        levels = np.unique(np.append(q, na_q))
        return cls(
            width_m=cfg.map.width_m,
            height_m=cfg.map.height_m,
            num_agents=cfg.fleet.num_agents,
            num_non_agents=cfg.fleet.num_non_agents,
            num_users=cfg.users.num_users,
            num_steps=cfg.episode.num_steps,
            step_s=cfg.episode.step_s,
            cruise_speed_mps=cfg.fleet.cruise_speed_mps,
            resolutions_p=q,
            resolution_rank=np.searchsorted(levels, q) + 1,
            non_agent_rank=int(np.searchsorted(levels, na_q)) + 1,
            num_ranks=len(levels),
            coverage_radius_m=np.asarray(cfg.coverage_radius_m),
            camera_power_w=np.asarray(cfg.camera_power_w),
            hover_power_w=cfg.energy.hover_power_w,
            cruise_power_w=cfg.energy.cruise_power_w,
            battery_wh=cfg.energy.battery_wh,
            non_agent_resolution_p=na_q,
            non_agent_radius_m=float(r0 * np.sqrt(q0 / na_q)),
            non_agent_distance_m=cfg.fleet.non_agent_distance_m,
            non_agent_failure_prob=cfg.fleet.non_agent_failure_prob,
            rho_e1=cfg.reward.rho_e1,
            rho_e2=cfg.reward.rho_e2,
            rho_c=cfg.reward.rho_c,
            rho_u=cfg.reward.rho_u,
            overlap_threshold=cfg.reward.overlap_threshold,
            user_clusters=cfg.users.clusters.count if cfg.users.clustered_share else 0,
            clustered_share=cfg.users.clustered_share,
            cluster_sigma_m=cfg.users.clusters.sigma_m,
            cluster_margin_m=cfg.users.clusters.margin_m,
            coverage_grid_cells=cfg.observation.coverage_grid_cells,
            move_m=move,
            res_delta=res_delta,
        )

    @property
    def num_resolutions(self) -> int:
        return len(self.resolutions_p)

    @property
    def start_xy(self) -> np.ndarray:
        """Where every agent starts an episode, (2,): the map's centre (docs/model.md)."""
        return np.array([self.width_m, self.height_m]) / 2

    @property
    def max_step_energy_wh(self) -> float:
        """e^b of a full-speed step: the scale of the observation's energy term."""
        return max(self.hover_power_w, self.cruise_power_w) * self.step_s / 3600.0

    @cached_property
    def max_camera_energy_wh(self) -> float:
        return float(self.camera_power_w.max()) * self.step_s / 3600.0


def per_agent(x: np.ndarray, m: int) -> np.ndarray:
    """``x`` (...) repeated along a new last axis of the M agents, (..., M), contiguous. Broadcasting
    along so short an axis instead makes numpy run its loop once per world."""
    return np.repeat(x[..., None], m, axis=-1)


def row_sum(x: np.ndarray, dtype=None) -> np.ndarray:
    """``x.sum(-1)`` for arrays with a short last axis (agents, UAVs): numpy's reduction
    runs its loop once per row there, einsum's does not (4x faster for 4 agents)."""
    return np.einsum("...i->...", x, dtype=dtype)
