"""The CommNet leader link (section III-C) over ACR_LEADER_EMBEDDING messages.

A 64-float vector does not fit one MAVLink 2 payload beside its header fields,
so it travels as ``ceil(64 / 32)`` = 2 chunks of 32 exact float32 values: no
precision is lost, so the policy flown is bit-for-bit the policy trained.
Lost or late chunks never hang a step: the leader averages the vectors that
arrived whole by its deadline, and a member that misses the mean falls back
(``Policy.act_agent`` with no mean: the DNN path, or a zero message for a
CommNet). Both are counted, and so is every step the leader decided on a partial or
an empty mean.

The chunks travel on the radio mesh (``mesh.MeshLink``), never through an autopilot.
Deadlines run in the waiting vehicle's own time (``clock.Deadline``), with a wall
bound for lockstep, where that time stands still while the bridge decides.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from acr_flight.actor import Scheme
from acr_flight.dialect import EMBEDDING_CHUNK_FLOATS, mavlink_module

mav = mavlink_module()
TO_LEADER = mav.ACR_EMBEDDING_TO_LEADER
MEAN_FROM_LEADER = mav.ACR_EMBEDDING_MEAN_FROM_LEADER


def send_vector(
    link, vector: np.ndarray, *, step: int, sender: int, kind: int, target_system: int, layer: int = 1
) -> int:
    """Send one vector as chunks on a link (anything with a pymavlink ``mav``); returns the number of chunks."""
    v = np.asarray(vector, dtype=np.float32).ravel()
    n = max(1, math.ceil(len(v) / EMBEDDING_CHUNK_FLOATS))
    for c in range(n):
        part = v[c * EMBEDDING_CHUNK_FLOATS : (c + 1) * EMBEDDING_CHUNK_FLOATS]
        values = np.zeros(EMBEDDING_CHUNK_FLOATS, dtype=np.float32)
        values[: len(part)] = part
        link.mav.acr_leader_embedding_send(
            step=step,
            values=values.tolist(),
            target_system=target_system,
            target_component=0,
            sender=sender,
            layer=layer,
            kind=kind,
            chunk=c,
            num_chunks=n,
            count=len(part),
        )
    return n


@dataclass
class Reassembler:
    """Collects chunks into whole vectors, keyed by (step, kind, sender)."""

    parts: dict = field(default_factory=dict)

    def feed(self, msg) -> tuple[tuple[int, int, int], np.ndarray] | None:
        key = (msg.step, msg.kind, msg.sender)
        chunks = self.parts.setdefault(key, {})
        chunks[msg.chunk] = np.asarray(msg.values[: msg.count], dtype=np.float32)
        if len(chunks) == msg.num_chunks:
            del self.parts[key]
            return key, np.concatenate([chunks[i] for i in range(msg.num_chunks)])
        return None

    def drop_before(self, step: int) -> None:
        for key in [k for k in self.parts if k[0] < step]:
            del self.parts[key]


@dataclass
class LinkStats:
    sent: int = 0
    received: int = 0
    missing_at_deadline: int = 0  # embeddings the leader did not have by its deadline
    fallbacks: int = 0  # members that acted without the leader's mean
    partial_mean_steps: list[int] = field(default_factory=list)  # the leader averaged some, not all
    empty_mean_steps: list[int] = field(default_factory=list)  # the leader ran CommNet on no mean
    round_trip_s: list[float] = field(default_factory=list)

    def summary(self) -> dict:
        return {
            "sent_chunks": self.sent,
            "received": self.received,
            "missing_at_deadline": self.missing_at_deadline,
            "fallbacks": self.fallbacks,
            "partial_means": len(self.partial_mean_steps),
            "empty_means": len(self.empty_mean_steps),
            "partial_mean_steps": self.partial_mean_steps,
            "empty_mean_steps": self.empty_mean_steps,
            "round_trip_p50_s": _pct(self.round_trip_s, 50),
            "round_trip_p99_s": _pct(self.round_trip_s, 99),
        }


def _pct(xs: list[float], q: float) -> float | None:
    return float(np.percentile(xs, q)) if xs else None


# ---------------------------------------------------------------- one decision step of the scheme


def next_leader(alive: np.ndarray) -> int:
    """The leader after the last one is lost: the lowest-index live agent, a rule every onboard
    agent computes alike from what it hears, with no election traffic."""
    return int(np.flatnonzero(alive)[0])


def hand_over(leader: int | None, alive: np.ndarray, events, step: int) -> int | None:
    """The leader for this step: the same one while it is alive, else ``next_leader`` (said as an
    event); None for a scheme without one, or when no agent is left to lead."""
    if leader is None or alive[leader] or not alive.any():
        return leader
    new = next_leader(alive)
    say_handover(events, leader, new, step)
    return new


def say_leader(events, leader: int, wall_s: float | None = None) -> None:
    """The mission's first leader, as an event at step 0 (``wall_s``: when, if not now)."""
    events.add("leader", f"leader is uav_{leader}", 0, wall_s=wall_s)


def say_handover(events, old: int, new: int, step: int, wall_s: float | None = None) -> None:
    """A leader out and the one after it, as an event at the step the new one first leads."""
    events.add("leader", f"leader uav_{old} out, uav_{new} takes over as leader", step, wall_s=wall_s)


class LinkEnd:
    """One agent's end of the leader link: its link on the radio mesh, the chunks it has heard,
    how to pump the links while it waits, and the counts it adds to (``stats``, which the
    central loop's agents share)."""

    def __init__(self, mesh, pump: Callable[[], None], stats: LinkStats):
        self.mesh, self.pump, self.stats = mesh, pump, stats
        self.reassembler = Reassembler()

    def collect(self, wanted: set[int], step: int, kind: int, deadline) -> dict[int, np.ndarray]:
        """Pump until the chunks heard make whole vectors from every sender in ``wanted`` for
        ``step`` and ``kind``, or ``deadline`` (a ``clock.Deadline``) expires; sender -> vector."""
        got: dict[int, np.ndarray] = {}
        inbox = self.mesh.inbox
        while True:
            self.pump()
            for msg in inbox.embeddings:
                done = self.reassembler.feed(msg)
                if done is not None:
                    (s, k, sender), vec = done
                    if s == step and k == kind and sender in wanted:
                        got[sender] = vec
            inbox.embeddings.clear()
            self.reassembler.drop_before(step)
            if set(got) >= wanted or deadline.expired():
                return got
            time.sleep(0.0002)

    def send_to_leader(self, policy, obs: np.ndarray, step: int, me: int, leader_sysid: int) -> None:
        """A member's part before the leader decides: send its embedding h1 to the leader."""
        self.stats.sent += send_vector(
            self.mesh, policy.message(obs), step=step, sender=me, kind=TO_LEADER, target_system=leader_sysid
        )

    def lead(self, policy, obs: np.ndarray, step: int, me: int, member_sysids: dict[int, int], deadline) -> int:
        """The leader's part: average the embeddings of the members (index -> system id) that
        arrived by the deadline (eq. 15), act on them with the CommNet, and send the mean back - to
        everyone (proposed), or to each member the mean of the others, the leader's own message
        included (comp1)."""
        stats, members = self.stats, set(member_sysids)
        got = self.collect(members, step, TO_LEADER, deadline)
        stats.received += len(got)
        stats.missing_at_deadline += len(members - set(got))
        if not got:
            stats.empty_mean_steps.append(step)
        elif len(got) < len(members):
            stats.partial_mean_steps.append(step)
        mean = np.mean(list(got.values()), axis=0) if got else None
        action = policy.act_agent(obs, mean, leader=True)
        if policy.scheme is Scheme.PROPOSED:
            if mean is not None:
                send_vector(self.mesh, mean, step=step, sender=me, kind=MEAN_FROM_LEADER, target_system=0)
            return action
        vectors = {**got, me: policy.message(obs, leader=True)}
        for i, sysid in member_sysids.items():
            others = [v for s, v in vectors.items() if s != i]
            if others:
                send_vector(
                    self.mesh, np.mean(others, axis=0), step=step, sender=me, kind=MEAN_FROM_LEADER, target_system=sysid
                )
        return action

    def follow(self, policy, obs: np.ndarray, step: int, leader: int, deadline) -> int:
        """A member's action: proposed members run the DNN on their own observation; a comp1 member
        waits for the leader's mean until the deadline, else falls back to a zero message."""
        if policy.scheme is Scheme.PROPOSED:
            return policy.act_agent(obs)
        got = self.collect({leader}, step, MEAN_FROM_LEADER, deadline)
        if leader not in got:
            self.stats.fallbacks += 1
        return policy.act_agent(obs, got.get(leader))
