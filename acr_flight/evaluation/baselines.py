"""Baselines for the paper's test protocol: random, hover, greedy, the one-step oracle and the planner.

Each is a ``protocol.Controller``; greedy, the one-step oracle and the planner read the full
state (``env.state``). The one-step oracle maximises the protocol's per-step objective J
(``protocol.step_objective``) exactly, one step at a time, and is myopic; the upper reference
is the episode planner (``planner.PlannerController``, results key ``planner``). The one-step
oracle keeps the results key ``oracle`` (docs/interfaces.md).

Greedy and the oracle score candidate moves by the allocation rule C1-C3 in a
decomposed form (``coverage_keys``): each UAV has a key per user,
q - d^2 / KEY_SCALE where it covers the user and -inf elsewhere; the highest
key holds the user. This is ``model.allocate``'s ordering, written so that the
keys of every agent's candidates can be combined by a maximum without
re-running the allocation for every joint action.
"""

from __future__ import annotations

import numpy as np

from acr_flight import model
from acr_flight.evaluation.planner import PlannerController
from acr_flight.model.env import VectorEnv
from acr_flight.model.geometry import others_index
from acr_flight.model.protocol import ActFnController, Controller, hover_policy, random_policy

#: Actions 0-7 move; 8 and 9 change the resolution only.
MOVE_ACTIONS = 8
BASELINES = ("random", "hover", "greedy", "oracle", "planner")


# ---------------------------------------------------------------- the objective and its pieces


def key_scale(p: model.MdpParams) -> float:
    """Divides d^2 so that d^2 / KEY_SCALE < 1/2 for any covered user: the resolution term
    dominates (C2), nearness breaks ties, and ceil(key) recovers q."""
    r = max(float(p.coverage_radius_m.max()), p.non_agent_radius_m)
    return 2.0 * r * r + 1.0


def coverage_keys(
    p: model.MdpParams, xy: np.ndarray, radius: np.ndarray, q: np.ndarray, alive: np.ndarray, user_xy: np.ndarray
) -> np.ndarray:
    """Keys (B, C, N) of C UAVs (or candidate UAV states) for every user: q - d^2 / scale
    where the UAV is alive and covers the user (C1), -inf elsewhere."""
    d2 = model.pairwise_sq_dist(xy, user_xy)
    covers = (d2 <= (radius * radius)[..., None]) & alive[..., None]
    return np.where(covers, q[..., None] - d2 / key_scale(p), -np.inf)


def non_agent_keys(p: model.MdpParams, s) -> np.ndarray:
    """The best non-agent key per user (B, N): what an agent must beat to hold the user."""
    b, k = s.non_agent_xy.shape[:2]
    if k == 0:
        return np.full((b, p.num_users), -np.inf)
    keys = coverage_keys(
        p,
        s.non_agent_xy,
        np.full((b, k), p.non_agent_radius_m),
        np.full((b, k), p.non_agent_resolution_p),
        s.non_agent_alive,
        s.user_xy,
    )
    return keys.max(1)


def candidates(p: model.MdpParams, s) -> tuple[np.ndarray, np.ndarray]:
    """Every agent's position (B, M, A, 2) and resolution index (B, M, A) after each action a."""
    b, m = s.res_idx.shape
    a = model.NUM_ACTIONS
    rep = lambda x: np.repeat(x, a, axis=1)  # noqa: E731  (B, M*A, ...)
    acts = np.broadcast_to(np.tile(np.arange(a), m), (b, m * a))
    xy, res, _ = model.apply_actions(p, rep(s.agent_xy), rep(s.res_idx), rep(s.agent_alive), acts)
    return xy.reshape(b, m, a, 2), res.reshape(b, m, a)


def candidate_keys(p: model.MdpParams, s, cand_xy: np.ndarray, cand_res: np.ndarray) -> np.ndarray:
    """Keys (B, M, A, N) of every agent's candidate states."""
    b, m, a = cand_res.shape
    keys = coverage_keys(
        p,
        cand_xy.reshape(b, m * a, 2),
        p.coverage_radius_m[cand_res].reshape(b, m * a),
        p.resolutions_p[cand_res].reshape(b, m * a),
        np.repeat(s.agent_alive, a, axis=1),
        s.user_xy,
    )
    return keys.reshape(b, m, a, -1)


def surveillance_of(best_agent_key: np.ndarray, na_key: np.ndarray) -> np.ndarray:
    """sum over users of log q of the agent holding it, from the agents' best key per user (..., N).

    An agent beats a non-agent of equal key (agents come first in C1-C3's tie-break)."""
    held = np.isfinite(best_agent_key) & (best_agent_key >= na_key)
    return np.where(held, np.log(np.ceil(np.where(held, best_agent_key, 1.0))), 0.0).sum(-1)


# ---------------------------------------------------------------- baselines


def random_controller(seed: int = 0) -> ActFnController:
    """Uniform random actions (protocol.random_policy)."""
    return ActFnController("random", random_policy(seed))


def hover_controller() -> ActFnController:
    """Stay at the start (the map centre) at 720p for the whole episode (protocol.hover_policy)."""
    return ActFnController("hover", hover_policy)


class GreedyController:
    """Each step, each agent either heads for uncovered users or improves what it holds.

    An agent that holds no user now claims a target: the nearest user that no UAV
    covers and that it can still reach on its battery (remaining flight steps *
    alpha). Agents claim in index order, and a claim removes the users within the
    claimer's coverage radius of the target from the later agents' choice, so they
    spread instead of chasing one user. It takes the move (of the 8) that brings it
    nearest to the target.

    An agent that holds users (or finds no target) takes the action that maximises
    its own next-step r^c (eq. 10: log q times the users it would hold under C1-C3)
    with every other UAV held where it is now: the resolution that maximises r^c, or
    a move that holds more. Ties go to an action that changes nothing, then to the
    lowest action id. Energy, omega and r^u are ignored.
    """

    name = "greedy"

    def reset(self, env: VectorEnv) -> None:
        pass

    def act(self, obs: np.ndarray, env: VectorEnv) -> np.ndarray:
        p, s = env.params, env.state
        b, m = s.res_idx.shape
        cand_xy, cand_res = candidates(p, s)
        keys = candidate_keys(p, s, cand_xy, cand_res)  # (B, M, A, N)
        now = coverage_keys(
            p, s.agent_xy, p.coverage_radius_m[s.res_idx], p.resolutions_p[s.res_idx], s.agent_alive, s.user_xy
        )  # (B, M, N)
        others = now[:, others_index(m)].max(2, initial=-np.inf)  # (B, M, N) best other agent
        rival = np.maximum(others, non_agent_keys(p, s)[:, None, :])
        wins = keys > rival[:, :, None, :]
        r_c = np.log(p.resolutions_p[cand_res]) * wins.sum(-1)  # (B, M, A)

        holding = s.holder[:, None, :] == np.arange(m)[None, :, None]
        free = ~holding.any(-1) & s.agent_alive
        target_xy, has_target = self._targets(p, s, free)
        d_target = ((cand_xy[..., :MOVE_ACTIONS, :] - target_xy[:, :, None, :]) ** 2).sum(-1)
        noop = (cand_xy == s.agent_xy[:, :, None, :]).all(-1) & (cand_res == s.res_idx[..., None])
        top = r_c >= r_c.max(-1, keepdims=True) - 1e-9
        best_r_c = np.where(top, 1 + noop, 0).argmax(-1)
        return np.where(has_target, d_target.argmin(-1), best_r_c)

    @staticmethod
    def _targets(p: model.MdpParams, s, free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The claimed target (B, M, 2) of each ``free`` agent and whether it has one (B, M)."""
        b, m = s.res_idx.shape
        step_wh = (p.cruise_power_w * p.step_s / 3600.0) + p.max_camera_energy_wh
        reach = np.floor(s.battery_wh / step_wh) * p.move_m[0, 0]  # (B, M)
        d_user = np.sqrt(model.pairwise_sq_dist(s.agent_xy, s.user_xy))  # (B, M, N)
        uncovered = s.holder < 0
        target_xy = s.agent_xy.copy()
        has = np.zeros((b, m), dtype=bool)
        rows = np.arange(b)
        for i in range(m):  # sequential by nature: each claim narrows the next agent's choice
            ok = uncovered & (d_user[:, i] <= reach[:, i, None]) & free[:, i, None]
            pick = np.where(ok, d_user[:, i], np.inf).argmin(-1)
            has[:, i] = ok.any(-1)
            target_xy[has[:, i], i] = s.user_xy[rows, pick][has[:, i]]
            near = np.sqrt(((s.user_xy - s.user_xy[rows, pick][:, None, :]) ** 2).sum(-1))
            uncovered &= ~(has[:, i, None] & (near <= p.coverage_radius_m[s.res_idx[:, i]][:, None]))
        return target_xy, has


class OneStepOracleController:
    """A one-step maximiser with full knowledge of the state: each step it picks the joint
    action (all 10^M of them) that maximises the per-step objective J of the world it leads
    to, with the non-agent UAVs as they are at the decision. This is exact, not a bound: J of
    every joint action is evaluated (the allocation by the decomposed keys, exact; omega by
    ``model.overlap_fraction``, exact), and the best is taken. It is myopic (one step, no look-
    ahead over battery or failures), so it is an upper bound on J for the state it acts in,
    not on another controller's J along that controller's own trajectory, nor on the episode
    return. The realised J differs from the planned one only if a non-agent fails in that
    very step (p = 0.03 each), which the planner cannot know.

    Ties in J go to fewer moving agents (less flight energy), then the lowest joint index.
    When no joint action meets omega < omega_th (J = 0 for all, e.g. while the agents are
    still stacked at the start), it takes the one with the smallest omega.

    omega is evaluated lazily: joint actions are sorted by J and omega is computed for the
    best ``first_chunk`` first, then the rest only where none of those is feasible; the first
    feasible one in that order is the exact maximiser.
    """

    name = "oracle"

    def __init__(self, first_chunk: int = 64, max_elements: int = 1_250_000):
        self.first_chunk = first_chunk
        self.max_elements = (
            max_elements  # bounds the (envs, A^M, N) key array: 10 MB at float64; larger chunks ran slower (cache)
        )
        self.planned_objective = np.zeros(0)
        self.planned_omega = np.zeros(0)

    def reset(self, env: VectorEnv) -> None:
        pass

    def act(self, obs: np.ndarray, env: VectorEnv) -> np.ndarray:
        p, s = env.params, env.state
        b, m = s.res_idx.shape
        a = model.NUM_ACTIONS
        joint = np.stack(np.unravel_index(np.arange(a**m), (a,) * m), -1)  # (A^M, M) actions per agent
        moves = (joint < MOVE_ACTIONS).sum(-1)
        cand_xy, cand_res = candidates(p, s)
        keys = candidate_keys(p, s, cand_xy, cand_res)
        na = non_agent_keys(p, s)
        actions = np.empty((b, m), dtype=np.int64)
        self.planned_objective, self.planned_omega = np.empty(b), np.empty(b)
        per_chunk = max(1, self.max_elements // (a**m * p.num_users))
        for lo in range(0, b, per_chunk):
            sl = slice(lo, min(lo + per_chunk, b))
            best = keys[sl, 0].reshape((-1, a) + (1,) * (m - 1) + keys.shape[-1:])
            for i in range(1, m):  # the joint maximum, built one agent axis at a time
                shape = (-1,) + (1,) * i + (a,) + (1,) * (m - 1 - i) + keys.shape[-1:]
                best = np.maximum(best, keys[sl, i].reshape(shape))
            surv = surveillance_of(best.reshape(best.shape[0], a**m, -1), na[sl, None, :])
            pick, omega = self._best_feasible(p, s, sl, surv, moves, joint, cand_xy, cand_res)
            rows = np.arange(surv.shape[0])
            actions[sl] = joint[pick]
            self.planned_omega[sl] = omega
            self.planned_objective[sl] = np.where(omega < p.overlap_threshold, surv[rows, pick], 0.0)
        return actions

    def _best_feasible(self, p, s, sl, surv, moves, joint, cand_xy, cand_res):
        """Index of the best joint action with omega < omega_th per env, and its omega."""
        n_env, n_joint = surv.shape
        order = np.lexsort((np.broadcast_to(moves, surv.shape), -surv), axis=-1)
        omega = np.full((n_env, n_joint), np.inf)
        pick = np.full(n_env, -1)
        m = joint.shape[1]
        start = 0
        for stop in (min(self.first_chunk, n_joint), n_joint):
            todo = np.flatnonzero(pick < 0)
            if todo.size == 0 or stop <= start:
                break
            cols = order[todo, start:stop]  # (E, C) joint indices to test
            ag = joint[cols]  # (E, C, M)
            env_i = (np.arange(sl.start, sl.stop)[todo])[:, None, None]
            xy = cand_xy[env_i, np.arange(m), ag]  # (E, C, M, 2)
            r = p.coverage_radius_m[cand_res[env_i, np.arange(m), ag]]
            alive = np.broadcast_to(s.agent_alive[env_i[:, 0, 0]][:, None, :], ag.shape)
            om = model.overlap_fraction(p, xy.reshape(-1, m, 2), r.reshape(-1, m), alive.reshape(-1, m))
            om = om.reshape(cols.shape)
            omega[todo, start:stop] = om
            feasible = om < p.overlap_threshold
            found = feasible.any(-1)
            pick[todo[found]] = start + feasible[found].argmax(-1)
            start = stop
        none = pick < 0
        pick[none] = omega[none].argmin(-1)  # all infeasible: the least overlap
        rows = np.arange(n_env)
        return order[rows, pick], omega[rows, pick]


def baseline_controllers(seed: int = 0) -> list[Controller]:
    """The baselines in report order: random, hover, greedy, the one-step oracle, the planner."""
    return [
        random_controller(seed),
        hover_controller(),
        GreedyController(),
        OneStepOracleController(),
        PlannerController(),
    ]
