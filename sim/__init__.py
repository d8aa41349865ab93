"""A kinematic multirotor simulator that speaks MAVLink 2 like a PX4 or ArduPilot vehicle, and is no
more forgiving than the real stacks (issue 13: tests/autopilot/test_conformance.py checks it).

``from acr_sim import Simulator``: ``Simulator(cfg, autopilot="px4", base_port=14540, mesh_port=None,
lockstep=True, seed=0, signing_key=None)``, then ``start()`` / ``advance(seconds)`` / ``stop()`` or use
it as a context manager. Vehicle i (system id i+1) sends to 127.0.0.1:(base_port+i) (with ``one_port``
all to base_port, told apart by system id); the radio mesh
(leader link, ground-station briefings) is a UDP hub on 127.0.0.1:mesh_port (default base_port+2000).
It never imports the bridge; the two meet on the wire.

Layout: ``physics`` (the vehicles' kinematics and packs), ``autopilot`` (modes, arming, take-off,
RTL, speeds), ``estimator`` (GPS and EKF warm-up), ``flavour`` (what PX4 and ArduPilot do
differently, as data), ``telemetry`` and ``commands`` (the autopilot's messages), ``camera`` (the
camera component), ``params``, ``mission``, ``offboard`` (setpoints), ``mavlink_link`` (one link
per vehicle), ``mesh`` (the mesh hub and the ground station), ``simulator`` (the world and its loop).
"""

from __future__ import annotations

from typing import Any

__all__ = ["SimError", "Simulator"]


def __getattr__(name: str) -> Any:
    """``Simulator`` and ``SimError`` load on first use: ``acr --help`` and every other command
    register ``acr sim`` through this package, and need not import the simulator and its dialect."""
    if name == "Simulator":
        from .simulator import Simulator

        return Simulator
    if name == "SimError":
        from .mavlink_link import SimError

        return SimError
    raise AttributeError(f"module 'acr_sim' has no attribute {name!r}")
