"""``acr replay``: no display, the web viewer on loopback only, a clean Ctrl-C, bad input."""

from __future__ import annotations

import os
import socket
import struct
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from acr_flight.launch import free_base_port
from acr_flight.replay.viewer import port_free
from helpers import ROOT, acr, interrupt_session


def _no_display_env() -> dict:
    return {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")}


def _listening(port: int) -> list[str]:
    """The local addresses listening on ``port`` (TCP, IPv4 and IPv6), from /proc/net."""
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            address, hex_port = local.split(":")
            if state == "0A" and int(hex_port, 16) == port:  # 0A: LISTEN
                found.append(address)
    return found


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(c) for c in path.read_text().split()] if path.exists() else []


def test_without_a_display_it_says_so_and_suggests_web(short_flight):
    out, _, _ = short_flight
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "acr_flight.cli", "replay", str(out / "mission.rrd")],
        env=_no_display_env(),
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "no display" in lines[0] and "--web" in lines[0], proc.stderr
    assert time.monotonic() - t0 < 30  # said at once, not after the viewer's own failure


def _reset_mid_reply(port: int, path: str) -> None:
    """A browser that asks for the recording and drops the connection at once (a reload)."""
    with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
        s.sendall(f"GET /{path} HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n".encode())
        s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))  # close with a reset


def test_web_serves_on_loopback_only_and_stops_cleanly_on_ctrl_c(short_flight):
    """Also: a browser dropping its connection prints no traceback, and once stopped both ports count
    as free again at once for the next viewer, their served connections still in TIME-WAIT."""
    out, _, _ = short_flight
    port = free_base_port(2)
    proc = subprocess.Popen(
        [sys.executable, "-m", "acr_flight.cli", "replay", str(out / "mission.rrd"), "--web", "--port", str(port)],
        env=_no_display_env(),
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        url = None
        deadline = time.monotonic() + 120
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            assert line, f"exited early: {proc.stderr.read()}"
            if "open http" in line:
                url = line.split("open ", 1)[1].strip()
        assert url is not None and url.startswith(f"http://127.0.0.1:{port}/?url=")
        with urllib.request.urlopen(url, timeout=30) as page:
            assert page.status == 200 and b"<html" in page.read().lower()
        for p in (port, port + 1):  # the page and the recording's proxy: 127.0.0.1, nothing else
            assert _listening(p) == ["0100007F"], (p, _listening(p))
        for _ in range(3):
            _reset_mid_reply(port + 1, "mission.rrd")
        with urllib.request.urlopen(f"http://127.0.0.1:{port + 1}/mission.rrd", timeout=30) as rrd:
            assert rrd.status == 200 and rrd.read()
        viewers = _children(proc.pid)
        assert viewers, "no rerun server process under acr replay"
        assert interrupt_session(proc, 30) == 0
        assert "stopped" in proc.stdout.read()
        err = proc.stderr.read()
        assert "Traceback" not in err and "Error" not in err, err
    finally:
        interrupt_session(proc, 5)
    for pid in viewers:
        assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text().lower()
    assert _listening(port) == [] and _listening(port + 1) == []
    assert port_free("127.0.0.1", port) and port_free("127.0.0.1", port + 1)


@pytest.mark.parametrize(
    "args, says",
    [
        (["nowhere.rrd"], "no such file"),
        (["README.md"], "expected one .rrd or .tlog"),
        (["{rrd}", "--save", "x.rrd"], "--save"),
        (["{rrd}", "--web", "--port", "0"], "--port"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(short_flight, args, says):
    out, _, _ = short_flight
    proc = acr("replay", *[a.format(rrd=out / "mission.rrd") for a in args])
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and says in proc.stderr, proc.stderr
