"""The processes the commands start: the simulator on free loopback ports (the bridge meets it
only on the wire), and the one owner every started process belongs to, which stops it on every
way out."""

from __future__ import annotations

import logging
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from contextlib import ExitStack
from typing import TypeVar

from acr_flight.config import ConfigError

log = logging.getLogger(__name__)

#: What ``acr sim`` prints once every socket is bound and the world is about to run (acr_sim/cli.py).
READY_LINE = "Ctrl-C to stop"
#: ``acr sim``'s mesh hub (leader link, ground-station briefings) listens this far above its base port.
MESH_PORT_OFFSET = 2000


def sim_mesh_url(base_port: int) -> str:
    """The URL a companion uses to join the mesh of an ``acr sim`` started on ``base_port``."""
    return f"udpout:127.0.0.1:{base_port + MESH_PORT_OFFSET}"


def sim_ports(base: int, count: int) -> list[int]:
    """The ports an ``acr sim`` of ``count`` vehicles on base port P takes: P .. P+count-1 (where
    they send), its own P+1000 .. P+1000+count-1 and its mesh hub's P+2000."""
    return [*range(base, base + count), *range(base + 1000, base + 1000 + count), base + MESH_PORT_OFFSET]


def check_base_port(base: int, count: int) -> None:
    """``--base-port``: refused in one line when a port the simulator would take is past 65535."""
    if max(sim_ports(base, count)) > 65535:
        raise ConfigError(
            f"--base-port {base}: the simulator takes ports up to {max(sim_ports(base, count))} "
            f"(P+i, P+1000+i, P+{MESH_PORT_OFFSET}), past 65535"
        )


def free_base_port(count: int) -> int:
    """A base port P whose ``sim_ports`` are all free on 127.0.0.1 (checked by binding each)."""
    for _ in range(200):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            base = s.getsockname()[1]
        if max(sim_ports(base, count)) >= 65535:
            continue
        try:
            with ExitStack() as stack:
                for port in sim_ports(base, count):
                    sock = stack.enter_context(socket.socket(socket.AF_INET, socket.SOCK_DGRAM))
                    sock.bind(("127.0.0.1", port))
            return base
        except OSError:
            continue
    raise OSError("no run of free UDP ports found on 127.0.0.1")


class SimulatorProcess(subprocess.Popen[str]):
    """``acr sim`` as a child process. Its output goes to a temporary file (a pipe nobody reads
    could fill and stall it), which ``wait_ready`` reads."""

    def __init__(self, cmd: list[str]):
        self._output = tempfile.TemporaryFile(mode="w+")
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        super().__init__(cmd, stdout=self._output, stderr=subprocess.STDOUT, text=True, env=env)

    def wait_ready(self, timeout_s: float = 120.0) -> None:
        """Return once the simulator has bound its sockets and runs (it prints READY_LINE).

        Its exit before that (a port it cannot bind, a bad config) or silence past ``timeout_s``
        is a one-line ConfigError carrying the last line it printed, and no process is left
        behind. Call it once the bridge's links listen: the simulator's first briefing (the users'
        positions for step 0) goes out once, as soon as it runs.
        """
        deadline = time.monotonic() + timeout_s
        try:
            while True:
                exited = self.poll() is not None  # before reading, so an exit's last words are read too
                text = self.output()
                if READY_LINE in text:
                    log.info("simulator pid %d ready", self.pid)
                    return
                last = text.strip().splitlines()[-1] if text.strip() else "no output"
                if exited:
                    raise ConfigError(f"the simulator exited with status {self.returncode}: {last}")
                if time.monotonic() > deadline:
                    raise ConfigError(f"the simulator was not ready within {timeout_s:g} s: {last}")
                time.sleep(0.05)
        except BaseException:  # the error above, or Ctrl-C
            stop_process(self)
            raise

    def output(self) -> str:
        """What the simulator has printed so far. Read with ``pread`` at offset 0: the child shares
        the file's offset, so seeking it would make the child overwrite its own output."""
        fd = self._output.fileno()
        return os.pread(fd, os.fstat(fd).st_size, 0).decode(errors="replace")


def start_simulator(
    config: str,
    base_port: int,
    seed: int,
    autopilot: str,
    extra_args: tuple[str, ...] = (),
    speedup: float | None = None,
) -> SimulatorProcess:
    """The simulator as its own process, in lockstep unless a speedup is given: the bridge meets
    it only on the wire. Returns at once; ``wait_ready`` waits until it runs."""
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
    proc = SimulatorProcess(cmd)
    log.info("simulator pid %d starting: vehicle i sends to 127.0.0.1:%d+i (%s)", proc.pid, base_port, " ".join(clock))
    return proc


def stop_process(proc: subprocess.Popen, grace_s: float = 5.0, first: int = signal.SIGTERM) -> None:
    """``first`` (SIGTERM, or the signal a program exits cleanly on), then SIGTERM, each given
    ``grace_s`` to end it, then SIGKILL."""
    for sig in dict.fromkeys((first, signal.SIGTERM, signal.SIGKILL)):
        if proc.poll() is not None:
            return
        proc.send_signal(sig)
        try:
            proc.wait(None if sig == signal.SIGKILL else grace_s)
            return
        except subprocess.TimeoutExpired:
            continue


def _interrupt(*_) -> None:
    raise KeyboardInterrupt


#: The signals that stop a command: held back while a process it starts is taken into its owner.
STOP_SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM})


def unblock_stop_signals() -> None:
    """In a child before it runs (``preexec_fn``): the stop signals that ``ProcessOwner.start``
    held back while starting it (a child inherits the mask) reach it again."""
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)


def sigterm_interrupts():
    """SIGTERM takes Ctrl-C's path (a KeyboardInterrupt): what was started is stopped, the vehicles
    held and brought home. Returns the handler it replaced (None off the main thread, where
    handlers cannot be set)."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, _interrupt)


P = TypeVar("P", bound=subprocess.Popen)


class ProcessOwner:
    """The processes one command starts, owned by one ``with`` block that stops them all, the last
    started first, however it ends: a return, an exception, a check that fails after a start,
    Ctrl-C, or SIGTERM, which takes Ctrl-C's path while the block is open. ``stop`` stops them
    sooner, once they are done with."""

    def __init__(self) -> None:
        self._owned: list[tuple[subprocess.Popen, Callable[[subprocess.Popen], None]]] = []
        self._previous_sigterm = None

    def __enter__(self) -> ProcessOwner:
        self._previous_sigterm = sigterm_interrupts()
        return self

    def own(self, proc: P, stop: Callable[[subprocess.Popen], None] = stop_process) -> P:
        """``proc``, now stopped with ``stop`` when the block ends."""
        self._owned.append((proc, stop))
        return proc

    def start(self, spawn: Callable[[], P], stop: Callable[[subprocess.Popen], None] = stop_process) -> P:
        """``spawn()``'s process, owned from the moment it exists: a Ctrl-C or SIGTERM that comes
        while it starts waits until it is owned, so none can leave it running unowned. ``spawn``
        starts it with ``preexec_fn`` calling ``unblock_stop_signals``."""
        held = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
        try:
            return self.own(spawn(), stop)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)

    def stop(self) -> None:
        """Stop every process owned. A Ctrl-C meanwhile kills the one being stopped, the rest are
        still stopped, and the Ctrl-C is raised after."""
        interrupted = False
        while self._owned:
            proc, stop = self._owned.pop()
            try:
                stop(proc)
            except KeyboardInterrupt:
                proc.kill()
                proc.wait()
                interrupted = True
        if interrupted:
            raise KeyboardInterrupt

    def __exit__(self, kind, *_) -> None:
        try:
            self.stop()
        except KeyboardInterrupt:
            if kind is None:
                raise
        finally:
            if self._previous_sigterm is not None:
                signal.signal(signal.SIGTERM, self._previous_sigterm)
