"""The full-knowledge upper reference, ``planner``: coverage stations for the rest of the episode.

The one-step oracle (``baselines.OneStepOracleController``) maximises the next step's J and
is myopic; this controller plans over the whole remaining episode within each agent's
energy budget. It knows what the simulator knows at the decision: every user, every UAV's
position, resolution and battery, and which non-agent UAVs have failed so far. Of future
failures it knows only their probability (``fleet.non_agent_failure_prob``).

A plan gives each live agent one *station*, a point it reaches by the 8 moves (alpha along
an axis, beta on both), and a *camera mode* to hold there:

- mode 0: the lowest resolution, held by 'res-' (a no-op there), radius R(q_0);
- mode I-1: the highest, held by 'res+' (a no-op there), radius R(q_{I-1});
- mode i between: every action moves or changes the resolution, so it alternates q_i and
  q_{i-1}; its cover set is R(q_i)'s, the smaller.

The stations solve a max-coverage integer program (``scipy.optimize.milp``, HiGHS):

    max  sum_n w_n z_n + sum_{m,c} (bonus_{m,c} - move_cost * moves_{m,c}) x_{m,c}
    s.t. sum_c x_{m,c} = 1 for every live agent m;  z_n <= sum_{(m,c) covers n} x_{m,c};
         x binary, z in [0, 1]

over each agent's energy-feasible candidates: stations k moves away with k cruise steps and
hover for the rest, the camera at its most costly, within the battery, so a planned agent
never empties before T (eqs. 4-5, ``model.step_energy_wh``'s powers). w_n is the expected
fraction of the remaining steps in which no live non-agent UAV covers user n (each survives
a step with 1 - p): an agent covering such a user hedges its failure. The resolution bonus
is small (support first), the move cost smaller still (nearer of equal covers).

The agents fly their plan on a shortest path of moves (``Lattice``), then hold their mode;
the plan is made again from the state as it is whenever a non-agent UAV fails or an agent
drops out (failures as they happen). Support along the realised trajectory is measured by
the env, as for every other controller.

``OwnViewPlannerController`` solves the same plan from each agent's own observation instead,
at every step: a decentralised policy of s_m, to tell what the observation allows.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cache

import numpy as np
from scipy.optimize import Bounds, LinearConstraint, milp
from scipy.sparse import csr_matrix

from acr_flight import model
from acr_flight.model.env import VectorEnv
from acr_flight.model.geometry import uav_major_sq_dist, user_coordinates
from acr_flight.model.world import World

log = logging.getLogger(__name__)

MOVE_ACTIONS = 8
RES_DOWN, RES_UP = 8, 9
#: Lattice points are told apart at 1 cm.
KEY_SCALE = 100.0
#: A lattice cost meaning "not within the lattice's depth".
FAR = 1 << 20


class Lattice:
    """Every displacement the 8 moves reach within ``depth`` moves on an unbounded plane, with the
    fewest moves to it, found by breadth-first search; sorted by a 1-cm key for vectorized look-ups."""

    def __init__(self, move_m: np.ndarray, depth: int):
        moves = move_m[:MOVE_ACTIONS]
        vec, cost = [np.zeros((1, 2))], [np.zeros(1, np.int64)]
        seen = self.key(vec[0])
        frontier = vec[0]
        for k in range(1, depth + 1):
            nxt = (frontier[:, None, :] + moves[None]).reshape(-1, 2)
            keys, first = np.unique(self.key(nxt), return_index=True)
            new = ~np.isin(keys, seen)
            frontier = nxt[first[new]]
            seen = np.union1d(seen, keys[new])
            vec.append(frontier)
            cost.append(np.full(len(frontier), k))
        self.vec, self.cost = np.concatenate(vec), np.concatenate(cost)
        order = np.argsort(self.key(self.vec))
        self.vec, self.cost = self.vec[order], self.cost[order]
        self.keys = self.key(self.vec)
        self.depth = depth

    @staticmethod
    def key(v: np.ndarray) -> np.ndarray:
        c = np.round(np.asarray(v) * KEY_SCALE).astype(np.int64) + (1 << 30)
        return (c[..., 0] << 32) + c[..., 1]

    def moves_to(self, v: np.ndarray) -> np.ndarray:
        """Fewest moves for displacements ``v`` (..., 2); ``FAR`` where none within the depth."""
        k = self.key(v)
        i = np.clip(np.searchsorted(self.keys, k), 0, len(self.keys) - 1)
        return np.where(self.keys[i] == k, self.cost[i], FAR)


@cache
def _lattice(alpha: float, beta: float, depth: int, move_bytes: bytes) -> Lattice:
    return Lattice(np.frombuffer(move_bytes).reshape(-1, 2), depth)


def lattice(p: model.MdpParams, depth: int) -> Lattice:
    """The ``Lattice`` of the config's moves, built once per (moves, depth)."""
    return _lattice(float(p.move_m[0, 0]), float(p.move_m[4, 0]), depth, p.move_m.tobytes())


def hold_action(mode: np.ndarray, res_idx: np.ndarray, num_resolutions: int) -> np.ndarray:
    """The camera action that reaches ``mode`` from ``res_idx`` and then holds it (module docstring)."""
    up = (res_idx < mode) | (mode == num_resolutions - 1)
    return np.where(up, RES_UP, RES_DOWN)


def mode_log_gain(p: model.MdpParams) -> np.ndarray:
    """Mean ln(q / q_0) a mode holds per step: (I,). Middle modes alternate q_i and q_{i-1}."""
    g = np.log(p.resolutions_p / p.resolutions_p[0])
    out = g.copy()
    out[1:-1] = (g[1:-1] + g[:-2]) / 2
    return out


@dataclass
class Candidates:
    """One agent's energy-feasible stations: points (C, 2), the users each covers (C, N), moves (C,), mode (C,)."""

    xy: np.ndarray
    covers: np.ndarray
    moves: np.ndarray
    mode: np.ndarray


class PlannerController:
    """The episode planner as a ``protocol.Controller`` (see the module docstring).

    ``max_depth`` bounds the moves to a station (the battery allows about 15 over an episode;
    stations beyond 9 moves rarely pay for their flight). ``margin_wh`` is kept in every
    energy budget against rounding.
    """

    name = "planner"

    def __init__(
        self,
        max_depth: int = 9,
        move_cost: float = 0.02,
        resolution_bonus: float = 5e-4,
        time_limit_s: float = 10.0,
        margin_wh: float = 0.05,
    ):
        self.max_depth = max_depth
        self.move_cost = move_cost
        self.resolution_bonus = resolution_bonus
        self.time_limit_s = time_limit_s
        self.margin_wh = margin_wh
        self.replans = 0
        self.station_xy = np.zeros((0, 0, 2))
        self.mode = np.zeros((0, 0), np.int64)
        self._known = np.zeros((0, 0), bool)

    def reset(self, env: VectorEnv) -> None:
        p = env.params
        self.station_xy = env.state.agent_xy.copy()
        self.mode = np.zeros((env.num_envs, p.num_agents), np.int64)
        self._known = np.zeros((env.num_envs, p.num_agents + p.num_non_agents), bool)  # all "failed": plan at t = 0
        self.replans = 0

    def act(self, obs: np.ndarray, env: VectorEnv) -> np.ndarray:
        p, s = env.params, env.state
        alive_now = np.concatenate([s.agent_alive, s.non_agent_alive], axis=1)
        for w in np.flatnonzero((alive_now != self._known).any(1)):
            self.station_xy[w], self.mode[w] = self.plan(p, s, int(w))
            self.replans += 1
        self._known = alive_now
        return self.follow(p, s)

    # ------------------------------------------------------------ flying the plan, all worlds at once

    def follow(self, p: model.MdpParams, s: model.World) -> np.ndarray:
        """Each agent's next move on a shortest path to its station, or its mode's camera action there (B, M).

        A move is taken only if the battery still covers hovering to T after it, so an agent
        never empties whatever the path."""
        lat = lattice(p, self.max_depth)
        nxt = s.agent_xy[:, :, None, :] + p.move_m[:MOVE_ACTIONS]  # (B, M, 8, 2), unclipped
        on_map = (nxt >= 0).all(-1) & (nxt[..., 0] <= p.width_m) & (nxt[..., 1] <= p.height_m)
        left = np.where(on_map, lat.moves_to(self.station_xy[:, :, None, :] - nxt), FAR)
        here = lat.moves_to(self.station_xy - s.agent_xy)
        steps_left = (p.num_steps - s.t)[:, None]
        can_move = s.battery_wh - self._move_extra_wh(p) - steps_left * self._hover_step_wh(p) > self.margin_wh
        move = (here > 0) & (left.min(-1) < here) & can_move
        return np.where(move, left.argmin(-1), hold_action(self.mode, s.res_idx, p.num_resolutions))

    # ------------------------------------------------------------ planning one world

    @staticmethod
    def _hover_step_wh(p: model.MdpParams) -> float:
        """A step in place with the camera at its most costly (eqs. 4-5)."""
        e_b, e_c = model.step_energy_wh(p, np.zeros(1), np.array([int(np.argmax(p.camera_power_w))]), np.ones(1))
        return float(e_b[0] + e_c[0])

    @staticmethod
    def _move_extra_wh(p: model.MdpParams) -> float:
        """What a move costs beyond hovering for the step (eq. 4 at alpha / step_s)."""
        flown, still = model.step_energy_wh(p, np.array([p.move_m[0, 0], 0.0]), np.zeros(2, np.int64), np.ones(2))[0]
        return float(flown - still)

    def weights(self, p: model.MdpParams, s: model.World, w: int) -> np.ndarray:
        """w_n (N,): the expected fraction of the remaining steps in which no live non-agent covers user n."""
        steps_left = int(p.num_steps - s.t[w])
        if p.num_non_agents == 0 or steps_left <= 0:
            return np.ones(p.num_users)
        d2 = uav_major_sq_dist(s.non_agent_xy[w : w + 1], *user_coordinates(s.user_xy[w : w + 1]))[:, 0]  # (K, N)
        covers = (d2 <= np.float32(p.non_agent_radius_m) ** 2) & s.non_agent_alive[w][:, None]
        survive = (1.0 - p.non_agent_failure_prob) ** np.arange(1, steps_left + 1)  # (R,)
        uncovered = np.prod(1.0 - covers[None] * survive[:, None, None], axis=1)  # (R, N)
        return uncovered.mean(0)

    def candidates(self, p: model.MdpParams, s: model.World, w: int, i: int) -> Candidates:
        """Agent ``i``'s energy-feasible stations, one per (cover set, mode): the fewest moves, and
        none whose cover set another reaches in as few moves at no lower mode."""
        steps_left = int(p.num_steps - s.t[w])
        budget = s.battery_wh[w, i] - steps_left * self._hover_step_wh(p) - self.margin_wh
        depth = int(np.clip(budget // self._move_extra_wh(p), 0, min(self.max_depth, steps_left)))
        lat = lattice(p, self.max_depth)
        near = lat.cost <= depth
        xy, moves = s.agent_xy[w, i] + lat.vec[near], lat.cost[near]
        inside = (xy >= 0).all(-1) & (xy[:, 0] <= p.width_m) & (xy[:, 1] <= p.height_m)
        xy, moves = xy[inside], moves[inside]
        d2 = uav_major_sq_dist(xy[None], *user_coordinates(s.user_xy[w : w + 1]))[:, 0]  # (P, N), float32 as C1
        r2 = np.square(p.coverage_radius_m.astype(np.float32))  # (I,)
        covers = (d2[None] <= r2[:, None, None]).reshape(-1, p.num_users)  # (I*P, N), mode-major
        mode = np.repeat(np.arange(p.num_resolutions), len(xy))
        xy, moves = np.tile(xy, (p.num_resolutions, 1)), np.tile(moves, p.num_resolutions)
        keep = _undominated(covers, moves, mode)
        return Candidates(xy[keep], covers[keep], moves[keep], mode[keep])

    def plan(self, p: model.MdpParams, s: model.World, w: int) -> tuple[np.ndarray, np.ndarray]:
        """The stations (M, 2) and modes (M,) of world ``w`` (a dead agent's: where it is, mode 0)."""
        station, mode = s.agent_xy[w].copy(), np.zeros(p.num_agents, np.int64)
        live = np.flatnonzero(s.agent_alive[w])
        if live.size == 0:
            return station, mode
        weight = self.weights(p, s, w)
        cands = [self.candidates(p, s, w, int(i)) for i in live]
        gain = mode_log_gain(p)
        value = [self.resolution_bonus * gain[c.mode] * (c.covers @ weight) - self.move_cost * c.moves for c in cands]
        for i, c, k in zip(live, cands, self._solve(cands, value, weight)):
            station[i], mode[i] = c.xy[k], c.mode[k]
        return station, mode

    def _solve(self, cands: list[Candidates], value: list[np.ndarray], weight: np.ndarray) -> list[int]:
        """The integer program of the module docstring: each live agent's chosen candidate."""
        sizes = np.array([len(c.moves) for c in cands])
        offsets = np.concatenate([[0], np.cumsum(sizes)])
        n_x, n_users = int(offsets[-1]), len(weight)
        one_each = np.zeros((len(cands), n_x + n_users))
        for j in range(len(cands)):
            one_each[j, offsets[j] : offsets[j + 1]] = 1
        covers = np.concatenate([c.covers for c in cands]).T.astype(float)  # (N, X)
        held_only_if_covered = np.hstack([-covers, np.eye(n_users)])
        res = milp(
            -np.concatenate(value + [weight]),
            constraints=[
                LinearConstraint(csr_matrix(one_each), 1, 1),
                LinearConstraint(csr_matrix(held_only_if_covered), -np.inf, 0),
            ],
            integrality=np.concatenate([np.ones(n_x), np.zeros(n_users)]),
            bounds=Bounds(0, 1),
            options={"time_limit": self.time_limit_s, "disp": False},
        )
        if res.x is None:
            raise RuntimeError(f"planner: HiGHS found no station plan ({res.message})")
        if res.status != 0:
            log.warning("planner: %s; the best plan found is flown", res.message)
        x = res.x[:n_x]
        return [int(np.argmax(x[offsets[j] : offsets[j + 1]])) for j in range(len(cands))]


class OwnViewPlannerController(PlannerController):
    """The planner run by every agent on its own observation s_m, again at every step: a policy pi(s_m).

    What it answers: could a decentralised, memoryless policy of the paper's observation alone,
    with no message, reach the full-knowledge planner? Each agent builds ``own_view``, the world
    as its s_m holds it, solves the planner's integer program on it, and flies its own station
    of that plan; nothing is kept between steps. s_m holds every position (its own, the other
    agents', the users', the non-agents') with the alive bits, t and its own battery. It lacks
    the other agents' batteries, resolutions and holdings; the plan reads none of these but the
    batteries, which ``own_view`` estimates. It solves M programs per world and step, so it is
    a bench reference (``bench/own_view_planner.py``), not one of ``acr evaluate``'s rows.
    """

    name = "planner-own-view"

    def act(self, obs: np.ndarray, env: VectorEnv) -> np.ndarray:
        p, s = env.params, env.state
        for w, i in zip(*np.nonzero(s.agent_alive)):
            station, mode = self.plan(p, own_view(p, s, int(w), int(i), self._move_extra_wh(p), self.max_depth), 0)
            self.station_xy[w, i], self.mode[w, i] = station[i], mode[i]
            self.replans += 1
        return self.follow(p, s)


def own_view(p: model.MdpParams, s: model.World, w: int, i: int, move_extra_wh: float, depth: int) -> model.World:
    """World ``w`` as agent ``i``'s s_m holds it, a batch of one: the other agents' resolutions,
    holdings and last-step energies and the failed UAVs' positions blanked, the other agents'
    batteries estimated.

    Every agent starts at the map's centre with a full battery and pays the same hover and
    camera costs each step, so another agent's battery is taken as agent ``i``'s own, less the
    cruise cost (eq. 4) of the moves it lies further from the start (``depth`` moves at most on
    the lattice, beyond or off it by distance over alpha), within [0, capacity]."""
    view = World.of(
        t=s.t[w : w + 1].copy(),
        agent_xy=s.agent_xy[w : w + 1].copy(),
        battery_wh=np.zeros((1, p.num_agents)),
        agent_alive=s.agent_alive[w : w + 1].copy(),
        non_agent_xy=s.non_agent_xy[w : w + 1].copy(),
        non_agent_alive=s.non_agent_alive[w : w + 1].copy(),
        user_xy=s.user_xy[w : w + 1].copy(),
    )
    offset = s.agent_xy[w] - p.start_xy  # how far each agent lies from the common start
    moves = lattice(p, depth).moves_to(offset).astype(float)
    off = moves == FAR
    moves[off] = np.ceil(np.hypot(offset[off, 0], offset[off, 1]) / p.move_m[0, 0])
    view.battery_wh[0] = np.clip(s.battery_wh[w, i] - (moves - moves[i]) * move_extra_wh, 0.0, p.battery_wh)
    view.battery_wh[0, i] = s.battery_wh[w, i]
    view.res_idx[0, i] = s.res_idx[w, i]
    view.non_agent_xy[0, ~view.non_agent_alive[0]] = 0.0  # s_m zeroes a failed UAV's position
    return view


def _undominated(covers: np.ndarray, moves: np.ndarray, mode: np.ndarray) -> np.ndarray:
    """Indices of the candidates worth offering: per (cover set, mode) the fewest moves, then none
    whose set lies inside another's that takes no more moves at no lower mode."""
    words = _bit_words(covers)
    row = np.concatenate([words, mode[:, None].astype(np.uint64)], axis=1)
    order = np.lexsort((moves,) + tuple(row.T[::-1]))  # by (set, mode), then moves
    rs = row[order]
    first = np.ones(len(order), bool)
    first[1:] = (rs[1:] != rs[:-1]).any(1)
    keep = order[first]
    wk, mv, md = words[keep], moves[keep], mode[keep]
    inside = np.ones((len(keep), len(keep)), bool)  # row's set within column's
    for j in range(wk.shape[1]):
        inside &= (wk[:, None, j] & ~wk[None, :, j]) == 0
    cheaper = (mv[None, :] <= mv[:, None]) & (md[None, :] >= md[:, None])
    itself = inside & inside.T & (md[None, :] == md[:, None])  # same set and mode: only the row itself
    return keep[~(inside & cheaper & ~itself).any(1)]


def _bit_words(covers: np.ndarray) -> np.ndarray:
    """(C, N) bool -> (C, ceil(N / 64)) uint64 bitsets."""
    packed = np.packbits(covers, axis=1)
    pad = (-packed.shape[1]) % 8
    packed = np.pad(packed, ((0, 0), (0, pad)))
    return np.ascontiguousarray(packed).view(np.uint64)
