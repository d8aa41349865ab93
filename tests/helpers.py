"""What several test folders share: paths, the CLI run as a user runs it, policy files, assertions.

Imported as ``helpers`` (pytest puts ``tests/`` on the path, see pyproject); fixtures stay
in each folder's ``conftest.py``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as apm

from acr_flight import model
from acr_flight.learn.networks import build_nets
from acr_flight.learn.policy import save_policy
from acr_flight.resources import paper_config

ROOT = Path(__file__).resolve().parents[1]
PAPER = str(paper_config())
#: A MAVLink 2 signing key for tests.
KEY = bytes(range(1, 33))
#: The simulator's warm-up shortened (vehicle s) for tests that are not about it; the real-like
#: defaults are ArduPilot 10 / 20 / 40 s and PX4 2 / 3 / 5 s to fix, home and ready.
QUICK_WARMUP = {"gps_fix_after_s": 1.0, "home_after_s": 1.5, "ekf_ready_after_s": 2.0}


def group_spread_m(p: model.MdpParams, users: np.ndarray) -> np.ndarray:
    """Per world (B,), the mean distance of its users (B, N, 2) to their group's centre, over the
    groups of ``users.clusters`` (user n in group n mod G): ~125 m when a world's users were drawn
    in groups, ~900 m when drawn uniformly. A world counts as grouped below 4 sigma."""
    group = np.arange(p.num_users) % p.user_clusters
    return np.mean(
        [
            np.linalg.norm(users[:, group == g] - users[:, group == g].mean(1, keepdims=True), axis=-1).mean(1)
            for g in range(p.user_clusters)
        ],
        axis=0,
    )


def interrupt_session(proc: subprocess.Popen, timeout_s: float) -> int | None:
    """Ctrl-C to ``proc`` (started with ``start_new_session=True``): its exit status, or None when it
    was still running after ``timeout_s`` and its whole session (its children too) had to be killed."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return None


def acr(*args, timeout=120):
    """Run the ``acr`` CLI in a fresh interpreter, as a user would."""
    return subprocess.run(
        [sys.executable, "-m", "acr_flight.cli", *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def tlog_messages(path: Path) -> list:
    """Every frame of a .tlog (an 8-byte timestamp, then the frame), parsed with the project's dialect."""
    from acr_flight import dialect

    conn = dialect.connect(str(path))
    out = []
    while (msg := conn.recv_msg()) is not None:
        out.append(msg)
    conn.close()
    return out


def tlog_systems(path: Path) -> set[int]:
    """The system ids of a .tlog's frames (the bridge is 245)."""
    return {m.get_srcSystem() for m in tlog_messages(path)}


def write_policy(path: Path, scheme: str, cfg, **shape) -> Path:
    """A policy file that fits the config (untrained weights: the wiring is what is tested);
    ``shape`` passes hidden / comm_layers / dense_layers to ``build_nets``."""
    p = model.MdpParams.from_config(cfg)
    save_policy(path, scheme, build_nets(scheme, model.obs_dim(p), **shape), p)
    return path


def assert_fenced(setpoints: list[dict], cfg, summary: dict) -> None:
    """Every setpoint the bridge sent lies in the map, at its own UAV's survey altitude (and there
    are some, unless the untrained policy chose only camera actions, which GPS noise can tip it to)."""
    moves = sum(a < 8 for step in summary.get("actions", []) for a in step)
    assert setpoints or not moves, f"the bridge sent no setpoints for {moves} moves"
    for s in setpoints:
        assert 0 <= s["x_m"] <= cfg.map.width_m and 0 <= s["y_m"] <= cfg.map.height_m, s
        assert s["alt_m"] == pytest.approx(cfg.survey_altitude_of(s["uav"]), abs=0.5), s


_APM = apm.MAVLink(None)


def decoded(msg):
    """ArduPilot's own messages (EKF_STATUS_REPORT) decoded even where the project's dialect lacks them
    (pymavlink gives them as UNKNOWN_<id>); a no-op once acr.xml includes ardupilotmega."""
    if not msg.get_type().startswith("UNKNOWN_"):
        return msg
    try:
        return _APM.decode(bytearray(msg.get_msgbuf()))
    except apm.MAVError:
        return msg


def kinds(summary: dict, kind: str, uav: str | None = None) -> list[dict]:
    """summary.json's events of one kind (and UAV)."""
    return [e for e in summary.get("events", []) if e["kind"] == kind and (uav is None or e["uav"] == uav)]


def assert_no_battery_emptied_in_air(fleet) -> None:
    """The simulator's own record (a deploy test's ``SimFleet``): no vehicle failed for an empty battery."""
    for i, events in enumerate(fleet.vehicle_events()):
        assert "failed: battery" not in events, (i, events)
