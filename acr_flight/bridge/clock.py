"""Time as the vehicles keep it.

Each autopilot counts its own ``time_boot_ms`` from its own boot, at its own rate: four
ArduPilot SITLs asked for 10x ran at 3.2-4.2x and ended 37-92 s apart (docs/autopilots.md 1.5). So a
vehicle's clock is compared only with itself, every time-out of the bridge runs in the
vehicle time of the vehicles it waits for, and a wall-clock bound backs each one up for the
case where a vehicle's clock stops (the vehicle went silent) or, in lockstep, stands still
between the bridge's requests.
"""

from __future__ import annotations

import time

#: A time_boot_ms this far below the latest means the vehicle rebooted.
REBOOT_JUMP_S = 5.0


class VehicleClock:
    """One vehicle's boot clock, from the time_boot_ms of its autopilot's messages."""

    def __init__(self):
        self.now_s = 0.0
        self.started = False
        self.reboots = 0

    def observe(self, time_boot_ms: int) -> bool:
        """Take a timestamp; returns True when it shows a reboot (the clock jumped back)."""
        t = time_boot_ms / 1e3
        if self.started and t < self.now_s - REBOOT_JUMP_S:
            self.now_s = t
            self.reboots += 1
            return True
        self.started = True
        self.now_s = max(self.now_s, t)
        return False


class Deadline:
    """Expires once ``vehicle_s`` of a vehicle's own time has passed, or ``wall_s`` of wall time.

    In lockstep the vehicle's clock stands still while the bridge decides, so the wall bound is
    what ends a wait there; running free, the vehicle's clock does.
    """

    def __init__(self, clock: VehicleClock, vehicle_s: float, wall_s: float):
        self.clock, self.vehicle_s = clock, vehicle_s
        self.start_s = clock.now_s
        self.wall_end = time.monotonic() + wall_s

    def expired(self) -> bool:
        return self.clock.now_s - self.start_s >= self.vehicle_s or time.monotonic() >= self.wall_end
