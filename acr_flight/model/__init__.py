"""The ACR MDP of section III-B as pure array functions, and the environment that steps it.

This is the single home of the paper's model: moves and energy (eqs. 4-5,
``dynamics``), allocation (C1-C3, ``allocation``), overlap (eq. 11, ``overlap``),
rewards (eqs. 9-13, ``rewards``) and the observation s_m = {p_m, e_m, c_m}
(``observation``), over the state of B worlds (``World``). The vectorized env
(``env``) calls these on batches of simulated worlds; the MAVLink bridge calls the
very same functions on worlds of one, built from telemetry. Nothing here knows
where the arrays came from.
"""

from acr_flight.model.allocation import (
    FixedGeometry,
    UserGeometry,
    allocate,
    allocate_fleet,
    allocate_world,
    fixed_geometry,
    held_counts,
    uav_arrays,
    user_geometry,
)
from acr_flight.model.dynamics import apply_actions, draw_failures, flight_power_w, sample_layout, step_energy_wh
from acr_flight.model.geometry import pairwise_sq_dist
from acr_flight.model.observation import OBS_LAYOUT_VERSION, coverage_grid, obs_dim, obs_layout, obs_slices, observe
from acr_flight.model.overlap import overlap_fraction
from acr_flight.model.params import ACTION_NAMES, NUM_ACTIONS, MdpParams, per_agent, row_sum
from acr_flight.model.rewards import Rewards, StepOutcome, rewards, score_step
from acr_flight.model.world import Energy, World

__all__ = [
    "ACTION_NAMES",
    "NUM_ACTIONS",
    "OBS_LAYOUT_VERSION",
    "Energy",
    "FixedGeometry",
    "MdpParams",
    "Rewards",
    "StepOutcome",
    "UserGeometry",
    "World",
    "allocate",
    "allocate_fleet",
    "allocate_world",
    "coverage_grid",
    "apply_actions",
    "draw_failures",
    "fixed_geometry",
    "flight_power_w",
    "held_counts",
    "obs_dim",
    "obs_layout",
    "obs_slices",
    "observe",
    "overlap_fraction",
    "pairwise_sq_dist",
    "per_agent",
    "rewards",
    "row_sum",
    "sample_layout",
    "score_step",
    "step_energy_wh",
    "uav_arrays",
    "user_geometry",
]
