"""The ACR MDP of section III-B as pure functions of plain arrays.

This is the single home of the paper's model: energy (eqs. 4-5), allocation
(C1-C3), overlap (eq. 11), rewards (eqs. 9, 10, 12, 13) and the observation
s_m = {p_m, e_m, c_m}. The vectorized env calls these on batches of simulated
state; the MAVLink bridge calls the very same functions on a batch of one
built from telemetry. Nothing here knows where the arrays came from.

Every array has a leading batch axis B. Shapes: M agents, K non-agent UAVs,
U = M + K UAVs (agents first), N users, I resolutions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from acr_flight.config import MissionConfig

#: Bump when the observation's content or order changes; policy files record it.
OBS_LAYOUT_VERSION = 1

NUM_ACTIONS = 10
#: Action ids in the paper's order (design.md section 2).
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
    move_m: np.ndarray = field(repr=False)  # (10, 2) displacement per action
    res_delta: np.ndarray = field(repr=False)  # (10,) resolution index change per action

    @classmethod
    def from_config(cls, cfg: MissionConfig) -> "MdpParams":
        a, b = cfg.actions.alpha_m, cfg.actions.beta_m
        move = np.array(
            [[a, 0], [-a, 0], [0, a], [0, -a], [b, b], [b, -b], [-b, b], [-b, -b], [0, 0], [0, 0]],
            dtype=np.float64,
        )
        res_delta = np.array([0] * 8 + [-1, 1], dtype=np.int64)
        q = np.asarray(cfg.camera.resolutions_p, dtype=np.float64)
        q0, r0 = q[0], cfg.camera.base_radius_m
        na_q = float(cfg.fleet.non_agent_resolution_p)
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
            move_m=move,
            res_delta=res_delta,
        )

    @property
    def num_resolutions(self) -> int:
        return len(self.resolutions_p)

    @property
    def max_step_energy_wh(self) -> float:
        """e^b of a full-speed step: the scale of the observation's energy term."""
        return max(self.hover_power_w, self.cruise_power_w) * self.step_s / 3600.0

    @property
    def max_camera_energy_wh(self) -> float:
        return float(self.camera_power_w.max()) * self.step_s / 3600.0


# ---------------------------------------------------------------- actions and energy


def apply_actions(
    p: MdpParams, agent_xy: np.ndarray, res_idx: np.ndarray, alive: np.ndarray, actions: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Move by alpha/beta or change resolution by one level; clipped to the map.

    Returns the new positions (B, M, 2), resolution indices (B, M) and the
    distance flown (B, M). Dead agents stay where they fell.
    """
    live = alive[..., None]
    target = agent_xy + np.where(live, p.move_m[actions], 0.0)
    np.clip(target[..., 0], 0.0, p.width_m, out=target[..., 0])
    np.clip(target[..., 1], 0.0, p.height_m, out=target[..., 1])
    new_res = np.clip(res_idx + np.where(alive, p.res_delta[actions], 0), 0, p.num_resolutions - 1)
    flown = np.sqrt(((target - agent_xy) ** 2).sum(-1))
    return target, new_res, flown


def flight_power_w(p: MdpParams, speed_mps: np.ndarray) -> np.ndarray:
    """Propulsion power (the e^b term of eq. 4): the table's hover power at rest, cruise
    power at the cruise speed, linear in between and flat above."""
    frac = np.clip(np.asarray(speed_mps) / p.cruise_speed_mps, 0.0, 1.0)
    return p.hover_power_w + (p.cruise_power_w - p.hover_power_w) * frac


def step_energy_wh(
    p: MdpParams, distance_m: np.ndarray, res_idx: np.ndarray, operating: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Energy of one decision step in Wh: (e^b, e^c), eqs. 4 and 5.

    The step lasts ``step_s`` whatever the distance, flown at distance / step_s.
    e^c = camera power of the current resolution, which scales with R(q).
    """
    hours = p.step_s / 3600.0
    e_b = np.where(operating, flight_power_w(p, distance_m / p.step_s) * hours, 0.0)
    e_c = np.where(operating, p.camera_power_w[res_idx] * hours, 0.0)
    return e_b, e_c


# ---------------------------------------------------------------- the world's layout


def sample_layout(p: MdpParams, rng: np.random.Generator, batch: int) -> tuple[np.ndarray, np.ndarray]:
    """Users uniform on the map; non-agent UAVs on a ring around the centre, equally
    spaced in angle with a random rotation (design.md section 2).

    Returns user positions (B, N, 2) and non-agent positions (B, K, 2). The
    simulator draws its world with this same function, so a seed means one world.
    """
    scale = np.array([p.width_m, p.height_m])
    users = rng.random((batch, p.num_users, 2)) * scale
    rotation = rng.random((batch, 1)) * 2 * np.pi
    angle = rotation + 2 * np.pi * np.arange(p.num_non_agents) / max(p.num_non_agents, 1)
    ring = p.non_agent_distance_m * np.stack([np.cos(angle), np.sin(angle)], -1)
    non_agents = np.clip(scale / 2 + ring, 0.0, scale)
    return users, non_agents


def draw_failures(p: MdpParams, rng: np.random.Generator, non_agent_alive: np.ndarray) -> np.ndarray:
    """Each live non-agent UAV malfunctions with probability p per step, permanently."""
    return non_agent_alive & (rng.random(non_agent_alive.shape) >= p.non_agent_failure_prob)


# ---------------------------------------------------------------- allocation (C1-C3)


def uav_arrays(
    p: MdpParams,
    agent_xy: np.ndarray,
    res_idx: np.ndarray,
    agent_alive: np.ndarray,
    non_agent_xy: np.ndarray,
    non_agent_alive: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stack agents then non-agents: positions (B,U,2), radius (B,U), resolution (B,U), alive (B,U)."""
    b, k = non_agent_xy.shape[:2]
    xy = np.concatenate([agent_xy, non_agent_xy], axis=1)
    radius = np.concatenate(
        [p.coverage_radius_m[res_idx], np.full((b, k), p.non_agent_radius_m)], axis=1
    )
    q = np.concatenate([p.resolutions_p[res_idx], np.full((b, k), p.non_agent_resolution_p)], axis=1)
    alive = np.concatenate([agent_alive, non_agent_alive], axis=1)
    return xy, radius, q, alive


def allocate(
    uav_xy: np.ndarray,
    uav_radius: np.ndarray,
    uav_q: np.ndarray,
    uav_alive: np.ndarray,
    user_xy: np.ndarray,
) -> np.ndarray:
    """Assign each user to at most one live UAV that covers it (C1-C3).

    Among the covering UAVs the highest resolution wins (C2); ties go to the
    nearest, then to the lower index. Returns ``holder`` (B, N): the UAV index, or -1.
    """
    d2 = pairwise_sq_dist(uav_xy, user_xy)  # (B, U, N)
    covers = (d2 <= (uav_radius * uav_radius)[..., None]) & uav_alive[..., None]
    # One key orders by resolution, then by nearness: resolutions differ by >= 1 p and
    # d2 / scale < 1 for any user the UAV covers, so the q term always dominates.
    scale = 2.0 * float((uav_radius.max() if uav_radius.size else 1.0) ** 2) + 1.0
    key = np.where(covers, uav_q[..., None] - d2 / scale, -1.0)
    holder = key.argmax(axis=1)
    held = np.take_along_axis(key, holder[:, None, :], axis=1)[:, 0] >= 0
    return np.where(held, holder, -1)


def pairwise_sq_dist(a_xy: np.ndarray, b_xy: np.ndarray) -> np.ndarray:
    """(B, A, 2), (B, C, 2) -> squared distances (B, A, C), float32."""
    dx = a_xy[..., 0, None].astype(np.float32) - b_xy[:, None, :, 0].astype(np.float32)
    dy = a_xy[..., 1, None].astype(np.float32) - b_xy[:, None, :, 1].astype(np.float32)
    return dx * dx + dy * dy


def held_counts(holder: np.ndarray, num_uavs: int) -> np.ndarray:
    """Users held by each UAV, (B, U)."""
    b = holder.shape[0]
    flat = (holder + 1) + (num_uavs + 1) * np.arange(b)[:, None]
    return np.bincount(flat.ravel(), minlength=b * (num_uavs + 1)).reshape(b, num_uavs + 1)[:, 1:]


# ---------------------------------------------------------------- overlap (eq. 11)


def _level_lengths(starts, labels, base, period_end, levels):
    """Lengths where a piecewise-constant count reaches each level.

    ``starts`` (..., P) are break points, ``labels`` (..., P) the count's change
    at each, ``base`` (...) the count before the first. The last piece ends at
    ``period_end``. Returns, per level k, the sorted pieces' lengths masked by
    count >= k, as (..., P) arrays, plus the order used.
    """
    order = np.argsort(starts, axis=-1)
    s = np.take_along_axis(starts, order, -1)
    count = base[..., None] + np.cumsum(np.take_along_axis(labels, order, -1), -1)
    ends = np.concatenate([s[..., 1:], np.broadcast_to(period_end, s[..., :1].shape)], -1)
    return s, ends, count


def overlap_fraction(
    p: MdpParams, xy: np.ndarray, radius: np.ndarray, alive: np.ndarray
) -> np.ndarray:
    """omega = 1 - area(covered by exactly one agent) / area(union), clipped to the map (eq. 11).

    Exact, by Green's theorem: the area of {covered by >= k circles} inside the
    map is 1/2 of the integral of (x dy - y dx) along its boundary, which is
    made of the arcs of circle m lying inside exactly k-1 other circles, and of
    the map's edges where the count reaches k (with the origin at a map corner
    only the top and right edges contribute). Along each circle the count of
    other circles changes by +-1 at their crossings, so a sort and a cumulative
    sum give it on every arc. Returns (B,); 0 where no live agent covers anything.
    """
    f = np.float32  # exact geometry; float32 keeps omega within ~1e-5 and halves the time
    w, h = f(p.width_m), f(p.height_m)
    cx, cy = xy[..., 0].astype(f), xy[..., 1].astype(f)
    r = np.where(alive, radius, 0.0).astype(f)
    bsz, m = cx.shape
    idx = _others_index(m)  # (M, M-1)
    two_pi = f(2 * np.pi)

    # Crossings of circle m with each other circle m': circle m lies inside m' on (phi - g, phi + g).
    dx, dy = cx[:, idx] - cx[..., None], cy[:, idx] - cy[..., None]  # (B, M, M-1) from m to m'
    d2 = dx * dx + dy * dy
    d = np.sqrt(d2)
    r_o = r[:, idx]
    rm = r[..., None]
    crosses = (d > np.abs(rm - r_o)) & (d < rm + r_o) & (rm > 0) & (r_o > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        cos_g = np.where(crosses, (d2 + rm * rm - r_o * r_o) / (2 * d * rm), 1.0)
    gamma = np.arccos(np.clip(cos_g, -1.0, 1.0))
    phi = np.arctan2(dy, dx)
    lab = crosses.astype(f)
    # Crossings with the nearer vertical and horizontal map lines (R < half the map, so a
    # circle meets at most one of each pair) split arcs into inside and outside pieces.
    near_x = np.where(cx < w / 2, 0, w).astype(f)
    near_y = np.where(cy < h / 2, 0, h).astype(f)
    with np.errstate(divide="ignore", invalid="ignore"):
        ax = np.arccos(np.clip(np.nan_to_num((near_x - cx) / r), -1, 1))
        ay = np.arcsin(np.clip(np.nan_to_num((near_y - cy) / r), -1, 1))
    line_breaks = np.stack([ax, -ax, ay, np.pi - ay], -1)  # (B, M, 4)
    starts = np.concatenate([phi - gamma, phi + gamma, line_breaks, np.zeros((bsz, m, 1), f)], -1)
    labels = np.concatenate([lab, -lab, np.zeros((bsz, m, 5), f)], -1)
    starts = np.where(starts < 0, starts + two_pi, starts)
    starts = np.where(starts >= two_pi, starts - two_pi, starts).astype(f)
    t0, t1, steps = _level_lengths(starts, labels, np.zeros((bsz, m), f), two_pi, None)
    # Anchor the cumulative count on the longest arc, where a direct test is unambiguous.
    ref = np.argmax(t1 - t0, axis=-1)[..., None]
    t_ref = 0.5 * (np.take_along_axis(t0, ref, -1) + np.take_along_axis(t1, ref, -1))  # (B, M, 1)
    px, py = cx[..., None] + rm * np.cos(t_ref), cy[..., None] + rm * np.sin(t_ref)
    inside_ref = ((px - cx[:, idx]) ** 2 + (py - cy[:, idx]) ** 2) < r_o * r_o
    coincident = (d < 1e-9) & (np.abs(rm - r_o) < 1e-9)
    lower = idx < np.arange(m)[:, None]  # m' < m covers m when coincident
    inside_ref = np.where(coincident, lower[None], inside_ref) & (r_o > 0)
    count = inside_ref.sum(-1)[..., None] + steps - np.take_along_axis(steps, ref, -1)
    tm = 0.5 * (t0 + t1)
    mx, my = cx[..., None] + rm * np.cos(tm), cy[..., None] + rm * np.sin(tm)
    in_map = (mx > 0) & (mx < w) & (my > 0) & (my < h) & (rm > 0)
    cos0, sin0 = np.cos(t0), np.sin(t0)
    cos1 = np.concatenate([cos0[..., 1:], np.ones((bsz, m, 1), f)], -1)  # t1 is the next t0, or 2 pi
    sin1 = np.concatenate([sin0[..., 1:], np.zeros((bsz, m, 1), f)], -1)
    arc = 0.5 * (rm * cx[..., None] * (sin1 - sin0) - rm * cy[..., None] * (cos1 - cos0) + rm * rm * (t1 - t0))
    arc = np.where(in_map, arc, 0.0)

    # The top (y = h) and right (x = w) edges: chords of each circle, counted the same way.
    def edge(centre_along, centre_across, across_edge, length):
        half = np.sqrt(np.maximum(r * r - (across_edge - centre_across) ** 2, 0.0))
        lo, hi = np.clip(centre_along - half, 0, length), np.clip(centre_along + half, 0, length)
        pts = np.concatenate([lo, hi], -1)
        labs = np.concatenate([(hi > lo).astype(f), -(hi > lo).astype(f)], -1)
        s, e, c = _level_lengths(pts, labs, np.zeros(bsz, f), length, None)
        return [((e - s) * (c >= k)).sum(-1) for k in (1, 2)]

    top = edge(cx, cy, h, w)
    right = edge(cy, cx, w, h)
    area_ge = [
        np.where(count == k - 1, arc, 0.0).sum(axis=(1, 2)) + 0.5 * h * top[k - 1] + 0.5 * w * right[k - 1]
        for k in (1, 2)
    ]
    union, exactly_one = area_ge[0], area_ge[0] - area_ge[1]
    ok = union > 1e-6
    return np.where(ok, np.clip(1.0 - exactly_one / np.where(ok, union, 1.0), 0.0, 1.0), 0.0)


# ---------------------------------------------------------------- rewards (eqs. 9, 10, 12, 13)


@dataclass
class Rewards:
    energy: np.ndarray  # r^e (B, M), eq. 9
    surveillance: np.ndarray  # r^c (B, M), eq. 10
    utilization: np.ndarray  # r^u (B,), eq. 12, shared by the agents
    total: np.ndarray  # (B, M), eq. 13


def rewards(
    p: MdpParams,
    e_b: np.ndarray,
    e_c: np.ndarray,
    operating: np.ndarray,
    agent_q: np.ndarray,
    agent_held: np.ndarray,
    omega: np.ndarray,
) -> Rewards:
    """Per-agent rewards as design.md reads eqs. 9-13 (the paper's labels swapped).

    ``operating`` marks agents that flew this step; only they are rewarded.
    ``agent_held`` is users held per agent (B, M).
    """
    r_e = -p.rho_e1 * (e_b + e_c) - p.rho_e2 * operating
    r_c = p.rho_c * np.log(agent_q) * agent_held
    r_u = np.where(omega < p.overlap_threshold, p.rho_u * agent_held.sum(1) / p.num_users, 0.0)
    total = np.where(operating, r_e + r_c + r_u[:, None], 0.0)
    return Rewards(r_e * operating, r_c * operating, r_u, total)


# ---------------------------------------------------------------- one step's outcome


@dataclass
class StepOutcome:
    """What a decision step achieved: the allocation, overlap and rewards it earned."""

    holder: np.ndarray  # (B, N) UAV index or -1
    users_per_uav: np.ndarray  # (B, U), agents first
    omega: np.ndarray  # (B,)
    rewards: Rewards
    support_rate: np.ndarray  # (B,) users held by any live UAV / N
    resolution_p: np.ndarray  # (B, M) agents' resolutions


def score_step(
    p: MdpParams,
    agent_xy: np.ndarray,
    res_idx: np.ndarray,
    agent_alive: np.ndarray,
    operating: np.ndarray,
    e_b: np.ndarray,
    e_c: np.ndarray,
    non_agent_xy: np.ndarray,
    non_agent_alive: np.ndarray,
    user_xy: np.ndarray,
) -> StepOutcome:
    """Allocate (C1-C3), measure overlap (eq. 11) and reward (eqs. 9-13) a world after its move.

    The env calls this on simulated state, the bridge on state heard over MAVLink.
    ``operating`` marks the agents that flew the step (alive at its start).
    """
    m = p.num_agents
    uav_xy, uav_r, uav_q, uav_alive = uav_arrays(p, agent_xy, res_idx, agent_alive, non_agent_xy, non_agent_alive)
    holder = allocate(uav_xy, uav_r, uav_q, uav_alive, user_xy)
    counts = held_counts(holder, m + p.num_non_agents)
    omega = overlap_fraction(p, agent_xy, uav_r[:, :m], agent_alive)
    rew = rewards(p, e_b, e_c, operating, uav_q[:, :m], counts[:, :m], omega)
    return StepOutcome(holder, counts, omega, rew, (holder >= 0).mean(1), uav_q[:, :m])


# ---------------------------------------------------------------- observation s_m = {p_m, e_m, c_m}


def obs_layout(p: MdpParams) -> list[tuple[str, int]]:
    """The observation's blocks in order, with their widths. The one description of the layout.

    All features lie in [-1, 1]: positions / map size, distances / map diagonal,
    energies / their per-step maximum, battery / capacity, radius / R(q_0).
    """
    m, n, k, i = p.num_agents, p.num_users, p.num_non_agents, p.num_resolutions
    return [
        ("own_position", 2),  # p(b_m) / map size
        ("own_energy", 3),  # e^b, e^c of the last step, battery fraction
        ("own_radius", 1),  # R^C_m / R(q_0)
        ("own_resolution_onehot", i),  # q(b_m)
        ("agents", 4 * (m - 1)),  # per other agent: dx, dy, distance, alive
        ("users", 5 * n),  # per user: dx, dy, distance, held by me (c_mn), held by another UAV
        ("non_agents", 4 * k),  # per non-agent UAV: dx, dy, distance, alive
    ]


def obs_dim(p: MdpParams) -> int:
    return sum(w for _, w in obs_layout(p))


def _others_index(m: int) -> np.ndarray:
    """(M, M-1) indices of the other agents, in index order."""
    return np.array([[j for j in range(m) if j != i] for i in range(m)], dtype=np.int64).reshape(m, m - 1)


def observe(
    p: MdpParams,
    agent_xy: np.ndarray,
    res_idx: np.ndarray,
    agent_alive: np.ndarray,
    battery_wh: np.ndarray,
    e_b: np.ndarray,
    e_c: np.ndarray,
    non_agent_xy: np.ndarray,
    non_agent_alive: np.ndarray,
    user_xy: np.ndarray,
    holder: np.ndarray,
) -> np.ndarray:
    """Build every agent's observation (B, M, D), float32, in the layout of ``obs_layout``.

    Dead or failed entities are masked: their relative terms are zero and their
    alive bit is 0; a dead agent's whole observation is zero.
    """
    bsz, m = agent_alive.shape
    f = np.float32
    w, h = f(p.width_m), f(p.height_m)
    inv_diag = f(1.0 / np.hypot(p.width_m, p.height_m))
    obs = np.empty((bsz, m, obs_dim(p)), dtype=f)
    off = dict(zip([n for n, _ in obs_layout(p)], np.cumsum([0] + [w_ for _, w_ in obs_layout(p)])))
    ax, ay = agent_xy[..., 0].astype(f), agent_xy[..., 1].astype(f)

    def relative(block, xy, per, extra):
        """Write dx, dy, distance (+ extra columns) from every agent to each target."""
        n = xy.shape[1]
        view = obs[:, :, off[block]: off[block] + per * n].reshape(bsz, m, n, per)
        dx = xy[:, None, :, 0].astype(f) - ax[..., None]
        dy = xy[:, None, :, 1].astype(f) - ay[..., None]
        view[..., 0] = dx / w
        view[..., 1] = dy / h
        view[..., 2] = np.sqrt(dx * dx + dy * dy) * inv_diag
        for j, col in enumerate(extra):
            view[..., 3 + j] = col
        return view

    obs[..., 0] = ax / w
    obs[..., 1] = ay / h
    o = off["own_energy"]
    obs[..., o] = e_b / p.max_step_energy_wh
    obs[..., o + 1] = e_c / p.max_camera_energy_wh
    obs[..., o + 2] = battery_wh / p.battery_wh
    obs[..., off["own_radius"]] = p.coverage_radius_m[res_idx] / p.coverage_radius_m[0]
    o = off["own_resolution_onehot"]
    obs[..., o: o + p.num_resolutions] = res_idx[..., None] == np.arange(p.num_resolutions)
    if m > 1:
        idx = _others_index(m)
        alive_o = agent_alive[:, idx]  # (B, M, M-1)
        view = obs[:, :, off["agents"]: off["agents"] + 4 * (m - 1)].reshape(bsz, m, m - 1, 4)
        oxy = agent_xy[:, idx].astype(f)  # (B, M, M-1, 2)
        dx, dy = oxy[..., 0] - ax[..., None], oxy[..., 1] - ay[..., None]
        view[..., 0] = dx / w * alive_o
        view[..., 1] = dy / h * alive_o
        view[..., 2] = np.sqrt(dx * dx + dy * dy) * inv_diag * alive_o
        view[..., 3] = alive_o
    mine = holder[:, None, :] == np.arange(m)[None, :, None]  # (B, M, N)
    relative("users", user_xy, 5, (mine, (holder[:, None, :] >= 0) & ~mine))
    if p.num_non_agents:
        view = relative("non_agents", non_agent_xy, 4, (np.broadcast_to(non_agent_alive[:, None, :], (bsz, m, p.num_non_agents)),))
        view[..., :3] *= non_agent_alive[:, None, :, None]
    obs[~agent_alive] = 0.0
    return obs
