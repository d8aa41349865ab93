"""The CommNet leader link (section III-C) over ACR_LEADER_EMBEDDING messages.

A 64-float vector does not fit one MAVLink 2 payload beside its header fields,
so it travels as ``ceil(64 / 32)`` = 2 chunks of 32 exact float32 values: no
precision is lost, so the policy flown is bit-for-bit the policy trained.
Lost or late chunks never hang a step: the leader averages the vectors that
arrived whole by its deadline, and a member that misses the mean falls back
(``Policy.act_agent`` with no mean: the DNN path, or a zero message for a
CommNet). Both are counted.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from acr_flight.dialect import EMBEDDING_CHUNK_FLOATS, mavlink_module

mav = mavlink_module()
TO_LEADER = mav.ACR_EMBEDDING_TO_LEADER
MEAN_FROM_LEADER = mav.ACR_EMBEDDING_MEAN_FROM_LEADER


def send_vector(
    conn, vector: np.ndarray, *, step: int, sender: int, kind: int, target_system: int, layer: int = 1
) -> int:
    """Send one vector as chunks on a pymavlink connection; returns the number of chunks."""
    v = np.asarray(vector, dtype=np.float32).ravel()
    n = max(1, math.ceil(len(v) / EMBEDDING_CHUNK_FLOATS))
    for c in range(n):
        part = v[c * EMBEDDING_CHUNK_FLOATS : (c + 1) * EMBEDDING_CHUNK_FLOATS]
        values = np.zeros(EMBEDDING_CHUNK_FLOATS, dtype=np.float32)
        values[: len(part)] = part
        conn.mav.acr_leader_embedding_send(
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
    round_trip_s: list[float] = field(default_factory=list)


def collect(
    links, reassemblers, wanted: dict[int, set], step: int, kind: int, deadline_s: float, pump
) -> dict[int, dict[int, np.ndarray]]:
    """Pump every link until each receiver ``r`` has vectors from all of ``wanted[r]``, or the deadline.

    ``links[r].embeddings`` are the raw messages heard on receiver r's link.
    Returns receiver -> sender -> vector.
    """
    got: dict[int, dict[int, np.ndarray]] = {r: {} for r in wanted}
    end = time.monotonic() + deadline_s
    while True:
        pump()
        for r in wanted:
            link = links[r]
            for msg in link.embeddings:
                done = reassemblers[r].feed(msg)
                if done is not None:
                    (s, k, sender), vec = done
                    if s == step and k == kind and sender in wanted[r]:
                        got[r][sender] = vec
            link.embeddings.clear()
        if all(set(got[r]) >= wanted[r] for r in wanted) or time.monotonic() >= end:
            return got
        time.sleep(0.0005)


# ---------------------------------------------------------------- one decision step of the scheme


def next_leader(alive: np.ndarray) -> int:
    """The leader after the last one is lost: the lowest-index live agent, a rule every onboard
    agent computes alike from what it hears, with no election traffic."""
    return int(np.flatnonzero(alive)[0])


def member_send(policy, link, obs: np.ndarray, step: int, me: int, leader_sysid: int, stats: LinkStats) -> None:
    """A member's part before the leader decides: send its embedding h1 to the leader."""
    stats.sent += send_vector(
        link.conn, policy.message(obs), step=step, sender=me, kind=TO_LEADER, target_system=leader_sysid
    )


def leader_act(
    policy,
    link,
    reassembler: Reassembler,
    obs: np.ndarray,
    step: int,
    me: int,
    members: list[int],
    member_sysids: dict[int, int],
    deadline_s: float,
    pump,
    stats: LinkStats,
) -> int:
    """The leader's part: average the members' embeddings that arrived by the deadline (eq. 15),
    act on them with the CommNet, and send the mean back - to everyone (proposed), or to each
    member the mean of the others, the leader's own message included (comp1)."""
    got = collect([link], [reassembler], {0: set(members)}, step, TO_LEADER, deadline_s, pump)[0]
    stats.received += len(got)
    stats.missing_at_deadline += len(set(members) - set(got))
    mean = np.mean(list(got.values()), axis=0) if got else None
    action = policy.act_agent(obs, mean, leader=True)
    if policy.scheme == "proposed":
        if mean is not None:
            send_vector(link.conn, mean, step=step, sender=me, kind=MEAN_FROM_LEADER, target_system=0)
        return action
    vectors = {**got, me: policy.message(obs, leader=True)}
    for i in members:
        others = [v for s, v in vectors.items() if s != i]
        if others:
            send_vector(
                link.conn,
                np.mean(others, axis=0),
                step=step,
                sender=me,
                kind=MEAN_FROM_LEADER,
                target_system=member_sysids[i],
            )
    return action


def member_act(
    policy,
    link,
    reassembler: Reassembler,
    obs: np.ndarray,
    step: int,
    leader: int,
    deadline_s: float,
    pump,
    stats: LinkStats,
) -> int:
    """A member's action: proposed members run the DNN on their own observation; a comp1 member
    waits for the leader's mean until the deadline, else falls back to a zero message."""
    if policy.scheme == "proposed":
        return policy.act_agent(obs)
    got = collect([link], [reassembler], {0: {leader}}, step, MEAN_FROM_LEADER, deadline_s, pump)[0]
    if leader not in got:
        stats.fallbacks += 1
    return policy.act_agent(obs, got.get(leader))
