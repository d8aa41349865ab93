"""One scripted MAVLink scenario, flown the same way against ``acr sim`` and against real autopilots.

``fly(client, stack, home_amsl_m)`` drives one vehicle through what a bridge does: listen before
asking, ask for streams (SET_MESSAGE_INTERVAL per id), ask for single messages, try to arm and
change mode before the vehicle is ready, wait for readiness, arm and idle until the auto-disarm,
arm and take off, fly to points the way the bridge does, command the camera through the autopilot,
read and set parameters, return to launch and land. It returns a plain record of what the vehicle
answered and did; ``EXPECTED`` holds what the real stacks answered (measured: ArduCopter 4.7.0-dev
SITL and PX4 1.16.2 SITL-SIH), ``mismatches`` compares a record with it, and ``more_permissive``
compares a simulator's record with a real stack's.
"""

from __future__ import annotations

import math
import struct
import time

from sitl import COMMAND, PX4_NOISY_STREAMS, Client, offset

#: Message ids asked for with SET_MESSAGE_INTERVAL: what the bridge reads, then ones that are refused.
INTERVAL_IDS = (33, 24, 1, 147, 193, 242, 2, 245, 253, 0, 259, 45000)
#: Message ids asked for once with REQUEST_MESSAGE: AUTOPILOT_VERSION, CAMERA_INFORMATION, an ACR id.
REQUEST_IDS = (148, 259, 45000)
PARAMS = {
    "ardupilot": (
        "BATT_CAPACITY",
        "RTL_ALT",
        "RTL_ALT_FINAL",
        "RTL_LOIT_TIME",
        "WPNAV_SPEED",
        "WPNAV_SPEED_UP",
        "WPNAV_SPEED_DN",
        "LAND_SPEED",
        "DISARM_DELAY",
        "PILOT_TKOFF_ALT",
    ),
    "px4": (
        "BAT1_CAPACITY",
        "RTL_RETURN_ALT",
        "RTL_DESCEND_ALT",
        "RTL_LAND_DELAY",
        "MPC_XY_CRUISE",
        "MPC_XY_VEL_MAX",
        "MPC_TKO_SPEED",
        "MPC_Z_VEL_MAX_UP",
        "MPC_Z_V_AUTO_DN",
        "MPC_LAND_SPEED",
        "MIS_TAKEOFF_ALT",
        "COM_DISARM_PRFLT",
        "COM_DISARM_LAND",
        "COM_OF_LOSS_T",
    ),
}
#: The return altitude the scenario sets (m) before its RTL, in each stack's own unit.
RTL_ALT_M = 20.0
RTL_PARAM = {"ardupilot": ("RTL_ALT", RTL_ALT_M * 100), "px4": ("RTL_RETURN_ALT", RTL_ALT_M)}
TAKEOFF_M, MOVE_ALT_M, MOVE_M = 10.0, 15.0, 20.0
_INT_TYPES = {1, 2, 3, 4, 5, 6}  # MAV_PARAM_TYPE_UINT8 .. INT32


def _px4(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


#: custom_mode -> name, per stack (ArduCopter's mode numbers; PX4's main and sub modes).
MODE_NAMES = {
    "ardupilot": {0: "STABILIZE", 4: "GUIDED", 5: "LOITER", 6: "RTL", 9: "LAND"},
    "px4": {
        _px4(4, 2): "TAKEOFF",
        _px4(4, 3): "LOITER",
        _px4(4, 5): "RTL",
        _px4(4, 6): "LAND",
        _px4(6): "OFFBOARD",
        _px4(3): "POSCTL",
    },
}


def mode_name(stack: str, custom_mode: int) -> str:
    return MODE_NAMES[stack].get(custom_mode, hex(custom_mode))


class Scenario:
    def __init__(self, client: Client, stack: str, home_amsl_m: float):
        self.c, self.stack, self.home_amsl_m = client, stack, home_amsl_m
        self.record: dict = {"stack": stack}

    # -------------------------------------------------------------- helpers

    def _ack(self, key: str, cmd: str, *params: float, **kw) -> int | None:
        result = self.c.command(COMMAND[cmd], *params, **kw)
        self.record[key] = result
        return result

    def _texts_since(self, n: int) -> list[str]:
        return [t for _, _, t in self.c.texts[n:]]

    def _mode(self) -> str:
        return mode_name(self.stack, self.c.heartbeat.custom_mode)

    def _set_mode(self, key: str, name: str) -> int | None:
        base = 1  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.stack == "ardupilot":
            number = next(k for k, v in MODE_NAMES["ardupilot"].items() if v == name)
            result = self._ack(key, "DO_SET_MODE", base, number)
        else:
            custom = next(k for k, v in MODE_NAMES["px4"].items() if v == name)
            result = self._ack(key, "DO_SET_MODE", base, custom >> 16 & 0xFF, custom >> 24 & 0xFF)
        self.c.wait_vehicle_s(1.0)
        self.record[key + "_mode"] = self._mode()
        return result

    def _rel_alt_m(self) -> float:
        return self.c.last["GLOBAL_POSITION_INT"].relative_alt / 1e3

    def _latlon(self) -> tuple[float, float]:
        g = self.c.last["GLOBAL_POSITION_INT"]
        return g.lat / 1e7, g.lon / 1e7

    def _distance_m(self, lat: float, lon: float) -> float:
        la, lo = self._latlon()
        return math.hypot((la - lat) * 111_000, (lo - lon) * 111_000 * math.cos(math.radians(lat)))

    def _wait(self, cond, vehicle_s: float, what: str, wall_s: float = 90.0) -> bool:
        """Pump until cond(), at most ``vehicle_s`` of vehicle time (and ``wall_s`` of wall time)."""
        end_v, end_w = self.c.vehicle_s + vehicle_s, time.monotonic() + wall_s
        while not cond():
            if self.c.vehicle_s > end_v or time.monotonic() > end_w:
                self.record.setdefault("timeouts", []).append(what)
                return False
            self.c.pump(0.02)
        return True

    def _param(self, name: str) -> float | None:
        self.c.last.pop("PARAM_VALUE", None)
        self.c.mav.param_request_read_send(self.c.sysid, 1, name.encode(), -1)
        ok = self._wait(
            lambda: "PARAM_VALUE" in self.c.last and self.c.last["PARAM_VALUE"].param_id == name,
            30,
            f"PARAM_VALUE {name}",
            wall_s=3.0,
        )
        if not ok:
            return None
        pv = self.c.last["PARAM_VALUE"]
        if self.stack == "px4" and pv.param_type in _INT_TYPES:  # PX4 sends integers bytewise in the float
            return float(struct.unpack("<i", struct.pack("<f", pv.param_value))[0])
        return pv.param_value

    # -------------------------------------------------------------- the scenario

    def fly(self) -> dict:
        c, r = self.c, self.record
        t0 = time.monotonic()
        c.wait(lambda: c.heartbeat is not None, 60, "first HEARTBEAT")
        c.hello()
        c.pump(0.05)
        if self.stack == "px4":  # PX4 is ready within seconds: try to arm at once
            n = len(c.texts)
            r["arm_at_boot_sent_vehicle_s"] = c.vehicle_s
            result = self._ack("arm_at_boot", "COMPONENT_ARM_DISARM", 1)
            r["arm_at_boot_acked_vehicle_s"] = c.vehicle_s
            if result == 0:
                self._ack("disarm_at_boot", "COMPONENT_ARM_DISARM", 0)
            c.pump(0.5)
            r["arm_at_boot_texts"] = self._texts_since(n)
        self._unasked()
        self._intervals()
        self._before_ready()
        if r["ready_at_refusals"] and self.stack == "ardupilot":
            raise AssertionError("the vehicle was ready before the refusal checks ran: the host is too slow")
        self._requests()
        self._ready()
        self._auto_disarm()
        self._take_off()
        self._moves()
        self._camera_and_params()
        self._rtl()
        r["modes"] = [mode_name(self.stack, m) for m in c.modes]
        r["texts"] = [t for _, _, t in c.texts]
        # the autopilot's frames that do not follow the one before by sequence number, per frame heard
        r["frame_gaps"] = c.autopilot_seq_gaps / max(c.autopilot_frames, 1)
        r["wall_s"] = time.monotonic() - t0
        return r

    def _unasked(self) -> None:
        c = self.c
        c.forget_seen()
        c.wait_heartbeats(4)
        self.record["unasked"] = sorted(c.seen)
        if self.stack == "px4":  # what a bridge does first on PX4: its 10-100 Hz streams off
            for msg_id in PX4_NOISY_STREAMS:
                c.command(COMMAND["SET_MESSAGE_INTERVAL"], msg_id, -1, wait=False)
            c.pump(0.5)

    def _intervals(self) -> None:
        c, r = self.c, self.record
        r["interval"] = {}
        for msg_id in INTERVAL_IDS:  # HEARTBEAT stays at 1 Hz: the scenario counts them as vehicle seconds
            interval_us = 1_000_000 if msg_id == 0 else 500_000
            r["interval"][msg_id] = c.command(COMMAND["SET_MESSAGE_INTERVAL"], msg_id, interval_us)

    def _requests(self) -> None:
        """REQUEST_MESSAGE: the ACK, and whether the message came within 3 s of vehicle time (ArduPilot
        ACKs CAMERA_INFORMATION without a camera and sends nothing)."""
        c, r = self.c, self.record
        r["request_message"] = {}
        for msg_id in REQUEST_IDS:
            name = {148: "AUTOPILOT_VERSION", 259: "CAMERA_INFORMATION", 45000: "UNKNOWN_45000"}[msg_id]
            c.by_component.pop((1, name), None)
            result = c.command(COMMAND["REQUEST_MESSAGE"], msg_id)
            c.wait_vehicle_s(3.0)
            r["request_message"][msg_id] = (result, (1, name) in c.by_component)
        c.forget_seen()
        c.wait_vehicle_s(3.0)
        r["after_requests"] = sorted(c.seen)

    def _before_ready(self) -> None:
        """Refusals before the vehicle is ready (ArduPilot: its EKF needs ~40 s); PX4 is ready within
        seconds, so its deterministic refusal is OFFBOARD on the ground without a setpoint stream."""
        c, r = self.c, self.record
        r["ready_at_refusals"] = c.ready(self.stack)
        n = len(c.texts)
        if self.stack == "ardupilot":
            if self._ack("arm_stabilize_unready", "COMPONENT_ARM_DISARM", 1) == 0:
                self._ack("disarm_stabilize", "COMPONENT_ARM_DISARM", 0)
            self._set_mode("guided_unready", "GUIDED")
            if self._ack("arm_guided_unready", "COMPONENT_ARM_DISARM", 1) == 0:
                self._ack("disarm_guided", "COMPONENT_ARM_DISARM", 0)
            self._ack("takeoff_disarmed", "NAV_TAKEOFF", 0, 0, 0, 0, 0, 0, TAKEOFF_M)
        else:
            self._set_mode("offboard_no_stream", "OFFBOARD")
            self._ack("arm_offboard_no_stream", "COMPONENT_ARM_DISARM", 1)
            self._set_mode("loiter", "LOITER")
            nan = math.nan
            self._ack("takeoff_disarmed", "NAV_TAKEOFF", 0, 0, 0, nan, nan, nan, self.home_amsl_m + TAKEOFF_M)
            c.wait_vehicle_s(1.0)
            r["takeoff_disarmed_mode"] = self._mode()
            self._set_mode("loiter_again", "LOITER")
        c.wait_vehicle_s(1.0)
        r["refusal_texts"] = self._texts_since(n)
        r["armed_before_ready"] = c.armed

    def _ready(self) -> None:
        c, r = self.c, self.record
        self._wait(lambda: c.ready(self.stack), 120, "ready")
        r["ready_heartbeats"] = c.heartbeats  # ~1 per vehicle second since the first, on both stacks
        r["positions_before_home"] = sorted(c.positions_before_home)

    def _arm(self, key: str) -> int | None:
        if self.stack == "ardupilot":
            self._set_mode(key + "_guided", "GUIDED")
        return self._ack(key, "COMPONENT_ARM_DISARM", 1)

    def _auto_disarm(self) -> None:
        """Armed and left on the ground: vehicle seconds from the arm ACK to the disarmed HEARTBEAT
        (the heartbeat is 1 Hz, so +0-1 s)."""
        c, r = self.c, self.record
        n = len(c.texts)
        if self._arm("arm") == 0:
            armed_at = c.vehicle_s
            self._wait(lambda: c.armed, 5, "armed")
            self._wait(lambda: not c.armed, 30, "auto-disarm")
            r["auto_disarm_after_s"] = round(c.vehicle_s - armed_at, 1)
        r["arm_texts"] = self._texts_since(n)

    def _take_off(self) -> None:
        c, r = self.c, self.record
        alt = TAKEOFF_M if self.stack == "ardupilot" else self.home_amsl_m + TAKEOFF_M  # PX4: AMSL
        if self._arm("arm_for_takeoff") == 0:
            self._ack("takeoff", "NAV_TAKEOFF", 0, 0, 0, math.nan, math.nan, math.nan, alt)
            self._wait(lambda: self._rel_alt_m() >= TAKEOFF_M - 1.0, 60, "take-off altitude")
            if self.stack == "px4":
                self._wait(lambda: self._mode() == "LOITER", 30, "LOITER after take-off")
            c.wait_vehicle_s(3.0)
            r["takeoff_alt_m"] = round(self._rel_alt_m(), 1)
            r["takeoff_mode"] = self._mode()

    def _moves(self) -> None:
        """DO_REPOSITION as COMMAND_LONG (to where it is) and as COMMAND_INT in the relative frame with
        the altitude each stack flies there (PX4 reads z as AMSL whatever the frame); then, on
        ArduPilot, a GUIDED position target and DO_CHANGE_SPEED."""
        c, r = self.c, self.record
        if "takeoff_alt_m" not in r:
            return
        lat, lon = self._latlon()
        here_alt = self._rel_alt_m() + (self.home_amsl_m if self.stack == "px4" else 0.0)
        nan = math.nan
        self._ack("reposition_long", "DO_REPOSITION", -1, 1, 0, nan, lat, lon, here_alt)
        c.wait_vehicle_s(1.0)
        lat1, lon1 = offset(lat, lon, MOVE_M, 0.0)
        z = MOVE_ALT_M if self.stack == "ardupilot" else self.home_amsl_m + MOVE_ALT_M
        frame = 6  # MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        r["reposition_int"] = c.command_int(
            COMMAND["DO_REPOSITION"], frame, (2.0, 1, 0, nan), int(lat1 * 1e7), int(lon1 * 1e7), z
        )
        arrived = self._wait(
            lambda: self._distance_m(lat1, lon1) < 2.0 and abs(self._rel_alt_m() - MOVE_ALT_M) < 1.0,
            60,
            "reposition target",
        )
        r["reposition_alt_m"] = round(self._rel_alt_m(), 1) if arrived else None
        r["reposition_mode"] = self._mode()
        self._ack("change_speed", "DO_CHANGE_SPEED", 1, 3.0, -1)
        if self.stack == "ardupilot":
            lat2, lon2 = offset(lat1, lon1, 0.0, MOVE_M)
            c.mav.set_position_target_global_int_send(
                0, c.sysid, 1, frame, 0b110111111000, int(lat2 * 1e7), int(lon2 * 1e7), MOVE_ALT_M, *[0] * 8
            )
            r["setpoint_arrived"] = self._wait(lambda: self._distance_m(lat2, lon2) < 2.0, 60, "position target")

    def _camera_and_params(self) -> None:
        c, r = self.c, self.record
        self._ack("zoom_autopilot", "SET_CAMERA_ZOOM", 2, 50, timeout_s=3.0)  # ZOOM_TYPE_RANGE, 50 %
        r["params"] = {name: self._param(name) for name in PARAMS[self.stack]}
        name, value = RTL_PARAM[self.stack]
        c.last.pop("PARAM_VALUE", None)
        c.mav.param_set_send(c.sysid, 1, name.encode(), value, 9)  # MAV_PARAM_TYPE_REAL32
        self._wait(lambda: "PARAM_VALUE" in c.last and c.last["PARAM_VALUE"].param_id == name, 30, "PARAM_SET echo")
        r["param_set"] = self._param(name)

    def _rtl(self) -> None:
        c, r = self.c, self.record
        if "takeoff_alt_m" not in r:
            return
        n = len(c.texts)
        highest = [0.0]

        def landed() -> bool:
            highest[0] = max(highest[0], self._rel_alt_m())
            return not c.armed

        self._ack("rtl", "NAV_RETURN_TO_LAUNCH")
        c.wait_vehicle_s(1.0)
        r["rtl_mode"] = self._mode()
        r["rtl_disarmed"] = self._wait(landed, 150, "RTL landing and disarm")
        r["rtl_highest_m"] = round(highest[0], 1)
        c.wait_vehicle_s(2.0)
        r["mode_after_landing"] = self._mode()
        home = c.home
        r["landed_from_home_m"] = round(self._distance_m(home.latitude / 1e7, home.longitude / 1e7), 1)
        r["rtl_texts"] = self._texts_since(n)


def fly(client: Client, stack: str, home_amsl_m: float) -> dict:
    return Scenario(client, stack, home_amsl_m).fly()


# ------------------------------------------------------------------ what the real stacks answered

ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
#: What the bridge reads, which both stacks must send once asked (PX4: unasked).
NEEDED = {"HEARTBEAT", "GLOBAL_POSITION_INT", "GPS_RAW_INT", "SYS_STATUS", "BATTERY_STATUS", "SYSTEM_TIME"}


def _near(target: float, tol: float):
    return lambda x: isinstance(x, (int, float)) and abs(x - target) <= tol  # '<missing>' is a mismatch


def _within(lo: float, hi: float):
    return lambda x: isinstance(x, (int, float)) and lo <= x <= hi


def _has(*texts: str):
    return lambda got: all(any(t in g for g in got) for t in texts)


def _subset_of(allowed: set[str]):
    return lambda got: set(got) <= allowed


def _superset_of(needed: set[str]):
    return lambda got: set(got) >= needed


_COMMON = {
    # every sender numbers its frames one by one: PX4 per link, across the components it speaks for
    # (2.5 % of its autopilot's frames skip a number, measured), ArduPilot and the sim per component
    "frame_gaps": _within(0.0, 0.05),
    "armed_before_ready": False,
    "arm": ACCEPTED,
    "auto_disarm_after_s": _within(9.5, 13.0),  # 10 s (DISARM_DELAY, COM_DISARM_PRFLT), +1 s on PX4
    "arm_for_takeoff": ACCEPTED,
    "takeoff": ACCEPTED,
    "takeoff_alt_m": _near(TAKEOFF_M, 1.5),
    "reposition_int": ACCEPTED,
    "reposition_alt_m": _near(MOVE_ALT_M, 1.5),
    "change_speed": ACCEPTED,
    "rtl": ACCEPTED,
    "rtl_mode": "RTL",
    "rtl_disarmed": True,
    "rtl_highest_m": _near(RTL_ALT_M, 1.5),
    "landed_from_home_m": _within(0.0, 2.0),
    "after_requests": _superset_of(NEEDED | {"EXTENDED_SYS_STATE"}),
}
#: Per stack: record key -> the value the real stack gave, or a predicate it satisfied.
EXPECTED = {
    "ardupilot": _COMMON
    | {
        # until asked: HEARTBEAT (TIMESYNC, STATUSTEXT, and HOME_POSITION / GPS_GLOBAL_ORIGIN once home is set)
        "unasked": _subset_of(
            {"HEARTBEAT", "TIMESYNC", "STATUSTEXT", "PARAM_VALUE", "HOME_POSITION", "GPS_GLOBAL_ORIGIN"}
        ),
        "interval": {i: DENIED if i in (253, 45000) else ACCEPTED for i in INTERVAL_IDS},
        "request_message": {148: (ACCEPTED, True), 259: (ACCEPTED, False), 45000: (FAILED, False)},
        "arm_stabilize_unready": FAILED,
        "guided_unready": ACCEPTED,
        "guided_unready_mode": "GUIDED",
        "arm_guided_unready": FAILED,
        "takeoff_disarmed": FAILED,
        "refusal_texts": _has("Arm: "),
        "positions_before_home": lambda got: (0, 0) in got,  # zeros until the EKF has an origin
        "ready_heartbeats": _within(20, 200),  # the EKF uses GPS ~40 s after boot (early ones may be missed)
        "arm_texts": _has("Arming motors", "Disarming motors"),
        "takeoff_mode": "GUIDED",
        "reposition_long": UNSUPPORTED,
        "reposition_mode": "GUIDED",
        "setpoint_arrived": True,
        "zoom_autopilot": UNSUPPORTED,
        "params": lambda got: (
            all(got[k] is not None for k in PARAMS["ardupilot"])
            and {k: got[k] for k in ("RTL_ALT", "WPNAV_SPEED", "WPNAV_SPEED_UP", "LAND_SPEED", "DISARM_DELAY")}
            == {
                "RTL_ALT": 1500.0,
                "WPNAV_SPEED": 1000.0,
                "WPNAV_SPEED_UP": 250.0,
                "LAND_SPEED": 50.0,
                "DISARM_DELAY": 10.0,
            }
        ),
        "param_set": lambda x: x == RTL_PARAM["ardupilot"][1],
        "mode_after_landing": "RTL",
        "rtl_texts": _has("Disarming motors"),
        "modes": ["STABILIZE", "GUIDED", "RTL"],
    },
    "px4": _COMMON
    | {
        "arm_at_boot": lambda x: x in (ACCEPTED, TEMPORARILY_REJECTED),  # PX4 may be ready that soon
        "unasked": _superset_of(NEEDED | {"HOME_POSITION", "EXTENDED_SYS_STATE"}),
        "interval": {i: FAILED if i in (0, 193, 259, 45000) else ACCEPTED for i in INTERVAL_IDS},
        "request_message": {148: (ACCEPTED, True), 259: (DENIED, False), 45000: (DENIED, False)},
        "offboard_no_stream": ACCEPTED,
        "offboard_no_stream_mode": "OFFBOARD",
        "arm_offboard_no_stream": TEMPORARILY_REJECTED,
        "loiter": ACCEPTED,
        "takeoff_disarmed": ACCEPTED,
        "takeoff_disarmed_mode": "TAKEOFF",
        "loiter_again": ACCEPTED,
        "refusal_texts": _has("Arming denied: Resolve system health failures first"),
        "positions_before_home": lambda got: (0, 0) not in got,  # none before the fix
        "arm_texts": _has("Armed by external command", "Disarmed by auto preflight disarming"),
        "takeoff_mode": "LOITER",
        "reposition_long": ACCEPTED,
        "reposition_mode": "LOITER",
        "zoom_autopilot": None,  # no COMMAND_ACK at all
        "params": lambda got: (
            all(got[k] is not None for k in PARAMS["px4"])
            and {
                k: got[k]
                for k in ("MPC_XY_CRUISE", "MPC_TKO_SPEED", "MIS_TAKEOFF_ALT", "COM_DISARM_PRFLT", "RTL_RETURN_ALT")
            }
            == {
                "MPC_XY_CRUISE": 5.0,
                "MPC_TKO_SPEED": 1.5,
                "MIS_TAKEOFF_ALT": 2.5,
                "COM_DISARM_PRFLT": 10.0,
                "RTL_RETURN_ALT": 30.0,
            }
        ),
        "param_set": lambda x: x == RTL_PARAM["px4"][1],
        "mode_after_landing": "LOITER",
        "rtl_texts": _has("Returning to launch", "Landing detected", "Disarmed by landing"),
        "modes": ["LOITER", "OFFBOARD", "LOITER", "TAKEOFF", "LOITER", "TAKEOFF", "LOITER", "RTL", "LOITER"],
    },
}


def mismatches(record: dict, stack: str) -> list[str]:
    """Where ``record`` differs from what the real ``stack`` answered (``EXPECTED``)."""
    out = []
    for key, want in EXPECTED[stack].items():
        got = record.get(key, "<missing>")
        if isinstance(want, dict):
            bad = {
                k: got.get(k) if isinstance(got, dict) else got
                for k, v in want.items()
                if not isinstance(got, dict) or got.get(k) != v
            }
            if bad:
                out.append(f"{key}: got {bad}, expected {{{', '.join(f'{k}: {want[k]}' for k in bad)}}}")
        elif callable(want):
            if not want(got):
                out.append(f"{key}: got {got!r}")
        elif got != want:
            out.append(f"{key}: got {got!r}, expected {want!r}")
    return out


def _results(record: dict) -> dict[str, int | None]:
    """Every ACK result of a record (None: no ACK), keyed by where it came from."""
    out = {k: v for k, v in record.items() if k in _ACK_KEYS}
    out |= {f"interval {i}": v for i, v in record.get("interval", {}).items()}
    out |= {f"request_message {i}": v[0] for i, v in record.get("request_message", {}).items()}
    return out


_ACK_KEYS = {
    "arm_at_boot",
    "arm_stabilize_unready",
    "guided_unready",
    "arm_guided_unready",
    "takeoff_disarmed",
    "offboard_no_stream",
    "arm_offboard_no_stream",
    "arm",
    "takeoff",
    "reposition_long",
    "reposition_int",
    "change_speed",
    "zoom_autopilot",
    "rtl",
}


def more_permissive(sim: dict, real: dict) -> list[str]:
    """Where the simulator accepted what the real stack refused (or sent more unasked, or armed
    before it was ready): each of these would let a bridge pass against the sim and fail for real."""
    out = []
    real_results = _results(real)
    for key, got in _results(sim).items():
        if key in real_results and real_results[key] != ACCEPTED and got == ACCEPTED:
            out.append(f"{key}: the sim accepted, the real stack answered {real_results[key]}")
    if sim["stack"] == "ardupilot" and not set(sim["unasked"]) <= set(real["unasked"]) | {"STATUSTEXT", "TIMESYNC"}:
        out.append(f"unasked: the sim sent {sorted(set(sim['unasked']) - set(real['unasked']))} without a request")
    if sim.get("armed_before_ready") and not real.get("armed_before_ready"):
        out.append("armed before ready")
    return out
