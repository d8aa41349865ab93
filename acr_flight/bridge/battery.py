"""A real pack's charge mapped onto the MDP's battery budget, and each step's measured energy.

The MDP (docs/model.md, energy) gives every agent ``energy.battery_wh`` usable above ``energy.reserve_wh``
kept for the way home: a pack of ``battery_wh + reserve_wh``. A vehicle's pack has its own
size, so the bridge maps its *fraction* onto that budget:

    f = charge left as a fraction of the full pack
    r = reserve_wh / (battery_wh + reserve_wh)          (the reserve's share of the pack)
    battery observed = battery_wh * max(f - r, 0) / (1 - r)

so an agent reaches 0 (leaves the mission and flies home, as in the env) when its pack holds
the reserve's share. ``f`` comes from the consumed charge against the pack's capacity
parameter (BATT_CAPACITY on ArduPilot, BAT1_CAPACITY on PX4, in mAh) where the vehicle reports
both and they agree with its own ``battery_remaining`` to 2 points; otherwise from
``battery_remaining`` itself, taken at the low edge of its 1 % step (a pack at its reserve must
read as at its reserve); with neither the budget counts as full.

Measured energy per step is the rise of BATTERY_STATUS.energy_consumed (hJ), else of the
consumed mAh times the pack voltage, else unknown (None): never invented. PX4's SIH battery
simulator reports only a percentage that drains on a timer, clamps at 50 % and refills on
disarm, with energy and current "unknown" (docs/autopilots.md 3.9): its steps' measured energy is None,
and its observed battery is that percentage, as the vehicle reports it.
"""

from __future__ import annotations

from dataclasses import dataclass

from acr_flight.bridge.telemetry import Battery
from acr_flight.config import MissionConfig

#: How far (percentage points) mAh / capacity may stray from battery_remaining and still be used.
AGREE_PCT = 2.0

MAPPING = (
    "observed battery_wh = battery_wh * max(f - r, 0) / (1 - r), f = pack fraction left "
    "(1 - consumed mAh / capacity parameter where it agrees with battery_remaining to 2 points, "
    "else (battery_remaining - 0.5) / 100), r = reserve_wh / (battery_wh + reserve_wh); measured step energy "
    "= rise of energy_consumed, else of mAh x volts, else not provided"
)


@dataclass
class BatteryGauge:
    battery_wh: float
    reserve_wh: float
    capacity_mah: float | None = None  # the vehicle's capacity parameter, if it has a sensible one

    @classmethod
    def from_config(cls, cfg: MissionConfig) -> BatteryGauge:
        return cls(cfg.energy.battery_wh, cfg.energy.reserve_wh)

    def fraction(self, b: Battery) -> tuple[float | None, str]:
        """(pack fraction left, where it came from)."""
        by_mah = None
        if self.capacity_mah and b.consumed_mah is not None:
            by_mah = 1.0 - b.consumed_mah / self.capacity_mah
        if by_mah is not None and (b.remaining_pct is None or abs(100 * by_mah - b.remaining_pct) <= AGREE_PCT):
            return min(max(by_mah, 0.0), 1.0), "mAh / capacity"
        if b.remaining_pct is not None:
            return max(b.remaining_pct - 0.5, 0.0) / 100.0, "battery_remaining"
        return None, "none"

    def usable_wh(self, b: Battery) -> float:
        f, _ = self.fraction(b)
        if f is None:
            return self.battery_wh
        r = self.reserve_wh / (self.battery_wh + self.reserve_wh)
        return self.battery_wh * max(f - r, 0.0) / (1.0 - r)

    def source(self, b: Battery) -> str:
        return self.fraction(b)[1]


def consumed_wh(b: Battery) -> float | None:
    """Energy drawn from the pack so far, as the vehicle measures it (None: not provided)."""
    if b.consumed_wh is not None:
        return b.consumed_wh
    if b.consumed_mah is not None and b.voltage_v is not None and b.current_a is not None:
        return b.consumed_mah / 1000.0 * b.voltage_v
    return None
