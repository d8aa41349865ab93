"""The project's own messages as one link heard them: briefings, detections, leader-link chunks,
the other agents' states, and the lockstep simulator's clock.

Briefings and detections feed the mission's shared ``UserMap``; the rest stays per link, since a
receiver's link is where a chunk meant for it arrives (on the radio mesh every member hears every
frame, so frames for another target are dropped here).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any

from acr_flight.bridge.estimation import UserMap

#: Leader-link chunks kept unread, per link.
EMBEDDINGS_KEPT = 4096


class AcrInbox:
    def __init__(self, users: UserMap | None, step_s: float, my_sysid: Callable[[], int | None] = lambda: None):
        """``my_sysid``: the system id frames must be addressed to (or 0 = everyone) to be kept;
        None keeps every frame."""
        self.users = users
        self.step_s = step_s
        self.my_sysid = my_sysid
        self.briefing_step = -1  # latest ground-station step heard
        # ACR_LEADER_EMBEDDING chunks, consumed by the leader link (bounded: a member of the proposed
        # scheme never reads the leader's broadcast mean)
        self.embeddings: deque = deque(maxlen=EMBEDDINGS_KEPT)
        self.peer_states: dict[int, Any] = {}  # agent index -> its latest ACR_AGENT_STATE
        self.uav_briefing: dict[int, Any] = {}  # non-agent index -> its latest ACR_UAV_BRIEFING
        self.world_time_s = 0.0  # the lockstep simulator's ACR_SIM_TIME
        self.world_time_reports = 0

    def _for_me(self, msg) -> bool:
        me = self.my_sysid()
        return me is None or msg.target_system in (0, me)

    def _user(self, user_id: int, xy) -> None:
        """Users are static (the paper; docs/model.md): tracks are dated in the ground station's decision steps,
        the one clock every agent shares."""
        if self.users is not None:
            self.users.observe(user_id, xy, max(self.briefing_step, 0) * self.step_s)

    def user_briefing(self, msg) -> None:
        self.briefing_step = max(self.briefing_step, msg.step)
        self._user(msg.user_id, (msg.x_m, msg.y_m))

    def user_detection(self, msg) -> None:
        """The camera's own sighting refines that user's track."""
        self._user(msg.user_id, (msg.x_m, msg.y_m))

    def leader_embedding(self, msg) -> None:
        if self._for_me(msg):
            self.embeddings.append(msg)

    def agent_state(self, msg) -> None:
        if not self._for_me(msg):
            return
        old = self.peer_states.get(msg.sender)
        if old is None or msg.step >= old.step:
            self.peer_states[msg.sender] = msg

    def uav_briefing_msg(self, msg) -> None:
        self.uav_briefing[msg.uav_index] = msg

    def sim_time(self, msg) -> None:
        self.world_time_s = max(self.world_time_s, msg.time_usec / 1e6)
        self.world_time_reports += 1

    def handlers(self) -> dict[str, Callable]:
        """Message type -> handler, for the link's dispatch table."""
        return {
            "ACR_USER_BRIEFING": self.user_briefing,
            "ACR_USER_DETECTION": self.user_detection,
            "ACR_LEADER_EMBEDDING": self.leader_embedding,
            "ACR_AGENT_STATE": self.agent_state,
            "ACR_UAV_BRIEFING": self.uav_briefing_msg,
            "ACR_SIM_TIME": self.sim_time,
        }
