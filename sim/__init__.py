"""A kinematic multirotor simulator that speaks MAVLink 2 like a PX4 or ArduPilot vehicle.

``from sim import World``: ``World(cfg, autopilot="px4", base_port=14540, lockstep=True,
seed=0, signing_key=None)``, then ``start()`` / ``advance(seconds)`` / ``stop()`` or use it as
a context manager. It never imports the bridge; the two meet on the wire.
"""

from sim.mavlink_link import SimError
from sim.world import World

__all__ = ["SimError", "World"]
