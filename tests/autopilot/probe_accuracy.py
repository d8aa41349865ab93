"""What a real stack reports of its own position accuracy, for docs/autopilots.md 0.7: one
vehicle of each stack started as the tests start them (``sitl.py``), readied, then sampled on
the ground and (``--fly``) hovering: GPS_RAW_INT ``eph``/``epv``/``h_acc``/``v_acc``, and the
estimators' own figures where they send them (ArduPilot's EKF_STATUS_REPORT variances, PX4's
ESTIMATOR_STATUS accuracies). Run it by hand (not collected by pytest), under the heavy lock:

    flock /tmp/acr-heavy.lock python tests/autopilot/probe_accuracy.py px4 ardupilot
"""

from __future__ import annotations

import argparse
import json
import logging
import statistics
import sys
import time

import sitl

#: Fields sampled, per message type.
FIELDS = {
    "GPS_RAW_INT": ("fix_type", "satellites_visible", "eph", "epv", "h_acc", "v_acc", "vel_acc"),
    "EKF_STATUS_REPORT": ("pos_horiz_variance", "pos_vert_variance", "velocity_variance"),
    "ESTIMATOR_STATUS": ("pos_horiz_accuracy", "pos_vert_accuracy", "pos_horiz_ratio"),
}
MSG_IDS = {"GPS_RAW_INT": 24, "EKF_STATUS_REPORT": 193, "ESTIMATOR_STATUS": 230}


def sample(c: sitl.Client, seconds: float) -> dict:
    """Every field of FIELDS, sampled ``seconds`` of wall time: min, median, max per field."""
    values: dict[str, list[float]] = {}
    seen: set[int] = set()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        c.pump(0.05)
        for kind, names in FIELDS.items():
            msg = c.last.get(kind)
            if msg is None or id(msg) in seen:
                continue
            seen.add(id(msg))
            for name in names:
                values.setdefault(f"{kind}.{name}", []).append(float(getattr(msg, name)))
    return {k: [min(v), statistics.median(v), max(v), len(v)] for k, v in sorted(values.items())}


def probe(stack: str, fly: bool, seconds: float) -> dict:
    make = sitl.ArduPilotFleet if stack == "ardupilot" else sitl.Px4Fleet
    speed = 10 if stack == "ardupilot" else 2
    # sitl.started's sensor check reads GPS_RAW_INT, which ArduPilot streams only once asked
    with make(1, speedup=speed) if stack == "ardupilot" else sitl.started(lambda: make(1, speedup=speed)) as fleet:
        fleet.wait_ready(test_arm=False)
        v = fleet.vehicles[0]
        c = sitl.Client(v.url, v.sysid, exited=v.exited)
        try:
            c.wait(lambda: c.heartbeat is not None, 30, "HEARTBEAT")
            for msg_id in MSG_IDS.values():
                c.command(sitl.COMMAND["SET_MESSAGE_INTERVAL"], msg_id, 2e5, wait=False)
            c.pump(2.0)
            out = {"stack": stack, "speedup": speed, "ground": sample(c, seconds)}
            if fly:
                if stack == "ardupilot":
                    c.command(sitl.COMMAND["DO_SET_MODE"], 1, 4)  # GUIDED
                c.arm_until_accepted(120)
                c.command(sitl.COMMAND["NAV_TAKEOFF"], 0, 0, 0, float("nan"), float("nan"), float("nan"), 50.0
                          if stack == "px4" else 20.0)  # fmt: skip
                c.pump(15.0)
                out["hover"] = sample(c, seconds)
            return out
        finally:
            c.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stacks", nargs="+", choices=("px4", "ardupilot"))
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--fly", action="store_true")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    for stack in args.stacks:
        print(json.dumps(probe(stack, args.fly, args.seconds), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
