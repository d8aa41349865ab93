"""Starting the simulator process: ``wait_ready`` returns once the sim runs, and a sim that cannot
start says why in one line at once (not as a bridge's 15-s wait for heartbeats that never come)."""

from __future__ import annotations

import socket

import pytest

from acr_flight.config import ConfigError
from acr_flight.launch import free_base_port, start_simulator, stop_process
from helpers import PAPER


def test_a_port_the_simulator_cannot_bind_is_one_line_and_no_process_left():
    base = free_base_port(7)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", base + 1000))  # vehicle 0's own port (the sim binds P+1000+i)
        sim = start_simulator(PAPER, base, seed=0, autopilot="px4")
        with pytest.raises(ConfigError) as e:
            sim.wait_ready()
    message = str(e.value)
    assert "\n" not in message and "exited with status 2" in message and f"{base + 1000}" in message, message
    assert sim.returncode is not None


def test_a_ready_simulator_runs_on_its_ports():
    base = free_base_port(7)
    sim = start_simulator(PAPER, base, seed=0, autopilot="px4")
    try:
        sim.wait_ready()
        assert sim.poll() is None
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe, pytest.raises(OSError):
            probe.bind(("127.0.0.1", base + 1000))  # already the simulator's
    finally:
        stop_process(sim)


def test_silence_past_the_timeout_is_one_line_and_no_process_left():
    sim = start_simulator(PAPER, free_base_port(7), seed=0, autopilot="px4")
    with pytest.raises(ConfigError, match="not ready within 0.01 s"):
        sim.wait_ready(timeout_s=0.01)  # far less than any interpreter needs to start
    assert sim.returncode is not None
