"""The simulator as its own process on free loopback ports: the bridge meets it only on the wire."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from contextlib import ExitStack

from acr_flight.config import ConfigError


def free_base_port(count: int) -> int:
    """A port P with P .. P+count-1, the simulator's own P+1000 .. P+1000+count-1 and its mesh
    hub's P+2000 all free on 127.0.0.1 (checked by binding each)."""
    for _ in range(200):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            base = s.getsockname()[1]
        if base + 2000 >= 65535 or base + 1000 + count >= 65535:
            continue
        try:
            with ExitStack() as stack:
                for port in [*range(base, base + count), *range(base + 1000, base + 1000 + count), base + 2000]:
                    sock = stack.enter_context(socket.socket(socket.AF_INET, socket.SOCK_DGRAM))
                    sock.bind(("127.0.0.1", port))
            return base
        except OSError:
            continue
    raise OSError("no run of free UDP ports found on 127.0.0.1")


def start_simulator(
    config: str,
    base_port: int,
    seed: int,
    autopilot: str,
    extra_args: tuple[str, ...] = (),
    speedup: float | None = None,
) -> subprocess.Popen:
    """The simulator as its own process, in lockstep unless a speedup is given: the bridge
    meets it only on the wire.

    Its output goes to a temporary file (a pipe nobody reads could fill and stall it).
    """
    clock = ["--lockstep"] if speedup is None else ["--speedup", str(speedup)]
    cmd = [
        sys.executable,
        "-m",
        "acr_flight.cli",
        "sim",
        "--config",
        config,
        *clock,
        "--base-port",
        str(base_port),
        "--seed",
        str(seed),
        "--autopilot",
        autopilot,
        *extra_args,
    ]
    log = tempfile.TemporaryFile(mode="w+")
    proc = subprocess.Popen(
        cmd, stdout=log, stderr=subprocess.STDOUT, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"}
    )
    time.sleep(0.3)
    if proc.poll() is not None:
        log.seek(0)
        raise ConfigError(f"the simulator did not start: {log.read().strip()}")
    return proc


def stop_process(proc: subprocess.Popen, grace_s: float = 5.0) -> None:
    """SIGTERM, then SIGKILL if it has not exited within ``grace_s``."""
    proc.terminate()
    try:
        proc.wait(grace_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
