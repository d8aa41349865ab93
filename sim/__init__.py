"""A kinematic multirotor simulator that speaks MAVLink 2 like a PX4 or ArduPilot vehicle."""
