"""``World``: the one type that carries the state of B worlds of the MDP, wherever it goes.

The env steps it, the mission loop builds it from telemetry, the onboard agents from what
they hear over the radio, the baselines read it. Arrays lead with the batch axis B; the
bridge's worlds are batches of one.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np


@dataclass
class Energy:
    """The energy each agent spent in its last decision step, in Wh (B, M): e^b of eq. 4, e^c of eq. 5."""

    flight_wh: np.ndarray
    camera_wh: np.ndarray

    @classmethod
    def zeros(cls, batch: int, num_agents: int) -> Energy:
        return cls(np.zeros((batch, num_agents)), np.zeros((batch, num_agents)))


@dataclass
class World:
    """Everything the MDP knows about B worlds at the start of a decision step."""

    t: np.ndarray  # (B,) steps taken
    agent_xy: np.ndarray  # (B, M, 2) map metres
    res_idx: np.ndarray  # (B, M) index into resolutions_p
    battery_wh: np.ndarray  # (B, M) usable energy left
    agent_alive: np.ndarray  # (B, M)
    energy: Energy  # of the last step
    non_agent_xy: np.ndarray  # (B, K, 2)
    non_agent_alive: np.ndarray  # (B, K)
    user_xy: np.ndarray  # (B, N, 2)
    holder: np.ndarray  # (B, N) UAV index holding each user, or -1

    @classmethod
    def of(
        cls,
        t,
        agent_xy,
        battery_wh,
        agent_alive,
        non_agent_xy,
        non_agent_alive,
        user_xy,
        res_idx=None,
        energy: Energy | None = None,
        holder=None,
    ) -> World:
        """The one way to build worlds, from arrays that lead with B (the env's fresh worlds, the
        bridge's from telemetry, an onboard agent's from what it hears, the planner's views). It
        fixes the dtypes and fills what is not given as at the start: lowest resolution, no energy
        spent yet, no user held."""
        agent_alive = np.asarray(agent_alive, dtype=bool)
        b, m = agent_alive.shape
        user_xy = np.asarray(user_xy, dtype=float)
        return cls(
            t=np.asarray(t, dtype=np.int64).reshape(b),
            agent_xy=np.asarray(agent_xy, dtype=float).reshape(b, m, 2),
            res_idx=np.zeros((b, m), np.int64) if res_idx is None else np.asarray(res_idx, dtype=np.int64),
            battery_wh=np.asarray(battery_wh, dtype=float),
            agent_alive=agent_alive,
            energy=Energy.zeros(b, m) if energy is None else energy,
            non_agent_xy=np.asarray(non_agent_xy, dtype=float).reshape(b, -1, 2),
            non_agent_alive=np.asarray(non_agent_alive, dtype=bool).reshape(b, -1),
            user_xy=user_xy,
            holder=np.full(user_xy.shape[:2], -1, np.int64) if holder is None else np.asarray(holder, np.int64),
        )

    @property
    def batch(self) -> int:
        return self.agent_alive.shape[0]

    def copy(self) -> World:
        return World(**{f.name: _copy(getattr(self, f.name)) for f in fields(self)})

    def put_rows(self, rows: np.ndarray, fresh: World) -> None:
        """Write ``fresh``, worlds of ``len(rows)``, into rows ``rows`` (the env's auto-reset)."""
        for f in fields(self):
            mine, theirs = getattr(self, f.name), getattr(fresh, f.name)
            if isinstance(mine, Energy):
                mine.flight_wh[rows], mine.camera_wh[rows] = theirs.flight_wh, theirs.camera_wh
            else:
                mine[rows] = theirs


def _copy(x):
    return Energy(x.flight_wh.copy(), x.camera_wh.copy()) if isinstance(x, Energy) else x.copy()
