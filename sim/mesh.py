"""The simulator's ground station on the radio mesh (``acr_flight.mavlink.hub.MeshRelay``, which
the simulator drives on its own clock, with ``sim.mesh_loss_pct`` and ``sim.latency_ms``): its
briefings go to every member."""

from __future__ import annotations

from acr_flight.mavlink.frames import encoder, mav, pack
from acr_flight.mavlink.hub import MeshRelay

GROUND_STATION_COMPID = mav.MAV_COMP_ID_MISSIONPLANNER


class GroundStation:
    """The ground station's radio (system id cfg.sim.ground_station_sysid, component 190) on the mesh:
    ACR_USER_BRIEFING with every user's last known position and ACR_UAV_BRIEFING with each non-agent
    UAV as it hears it (silent once it malfunctioned)."""

    def __init__(self, sysid: int, hub: MeshRelay, signing_key: bytes | None):
        self.hub = hub
        self.enc = encoder(sysid, GROUND_STATION_COMPID, signing_key, link_id=1)
        self.sysid = sysid

    def brief(self, step_k: int, users_xy, non_agents) -> None:
        """``non_agents``: (x, y, alive) of each non-agent UAV."""
        if not self.hub.members:
            return
        enc, n, k = self.enc, len(users_xy), len(non_agents)
        frames = [
            pack(enc.acr_user_briefing_encode(step_k, float(x), float(y), uid, n), enc)
            for uid, (x, y) in enumerate(users_xy)
        ]
        frames += [
            pack(enc.acr_uav_briefing_encode(step_k, float(x), float(y), j, int(alive), k), enc)
            for j, (x, y, alive) in enumerate(non_agents)
        ]
        for data in frames:
            self.hub.broadcast(data)
