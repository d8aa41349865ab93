"""A kinematic multirotor simulator that speaks MAVLink 2 like a PX4 or ArduPilot vehicle.

``from acr_sim import Simulator``: ``Simulator(cfg, autopilot="px4", base_port=14540, lockstep=True,
seed=0, signing_key=None)``, then ``start()`` / ``advance(seconds)`` / ``stop()`` or use it as
a context manager. It never imports the bridge; the two meet on the wire.
"""

from acr_sim.mavlink_link import SimError
from acr_sim.simulator import Simulator

__all__ = ["SimError", "Simulator"]
