"""rerun's viewers for a recording: the native window, or the web viewer served to a browser.

Both run the ``rerun`` binary shipped in the rerun-sdk wheel itself, not its ``rerun`` console
script: that is a Python wrapper around the binary, and stopping the wrapper left the binary
running. The binary runs in its own session (a Ctrl-C reaches us, and we stop it in order),
with SIGINT back to its default (a shell's background job starts with SIGINT ignored, and the
ignore would survive exec) and, on Linux, told to stop should this process die first. The
command's ``ProcessOwner`` owns it, and stops it on any way out.
"""

from __future__ import annotations

import ctypes
import http.server
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.parse
import urllib.request
from pathlib import Path
from typing import IO

from acr_flight.launch import ProcessOwner, stop_process


class ViewerError(RuntimeError):
    """The viewer could not be started (no display, a port taken, rerun exiting early)."""


def display_available() -> bool:
    """The native viewer needs X11 or Wayland on Linux and the BSDs (rerun's window library checks
    the same variables, and fails after ~8 s with a winit error without them)."""
    if sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")):
        return any(os.environ.get(k) for k in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"))
    return True


def rerun_binary() -> Path:
    import rerun_cli

    exe = Path(rerun_cli.__file__).parent / ("rerun.exe" if sys.platform == "win32" else "rerun")
    if not exe.is_file():
        raise ViewerError(f"the rerun-sdk install has no viewer binary at {exe}")
    return exe


_LIBC = ctypes.CDLL(None) if sys.platform.startswith("linux") else None
_PR_SET_PDEATHSIG = 1


def _child_setup() -> None:
    """In the child before exec: SIGINT at its default, and SIGTERM when its parent dies."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    if _LIBC is not None:
        _LIBC.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def _start(args: list[str], owner: ProcessOwner, env: dict | None = None) -> tuple[subprocess.Popen, IO[str]]:
    """The binary with ``args``, ``owner``'s, its output kept aside (a pipe nobody reads could stall it)."""
    out = tempfile.TemporaryFile(mode="w+")
    proc = subprocess.Popen(
        [str(rerun_binary()), *args],
        stdin=subprocess.DEVNULL,
        stdout=out,
        stderr=subprocess.STDOUT,
        env=env,
        start_new_session=True,
        preexec_fn=_child_setup,
    )
    return owner.own(proc, stop=stop), out


def stop(proc: subprocess.Popen) -> None:
    """SIGINT (rerun's own clean exit), then SIGTERM, then SIGKILL."""
    stop_process(proc, first=signal.SIGINT)


def _last_line(out) -> str:
    out.seek(0)
    lines = [line.strip() for line in out.read().splitlines() if line.strip()]
    return lines[-1] if lines else "no output"


def open_native(path: str | Path, owner: ProcessOwner) -> int:
    """The native viewer on ``path`` until its window is closed (or Ctrl-C: ``owner`` stops it);
    its own server on 127.0.0.1 (rerun's default would be every interface), a free port if 9876
    is taken."""
    if not display_available():
        raise ViewerError(
            "no display (DISPLAY and WAYLAND_DISPLAY unset) for the native viewer; "
            f"view it in a browser instead: acr replay {path} --web"
        )
    proc, out = _start([str(path), "--bind", "127.0.0.1", "--port", "auto"], owner)
    with out:
        try:
            return proc.wait()
        except KeyboardInterrupt:
            return 0


def port_free(bind: str, port: int) -> bool:
    """Whether a server could listen on ``port``: with SO_REUSEADDR, as the servers themselves bind,
    so a port a viewer stopped a minute ago (its connections in TIME-WAIT) counts as free."""
    family = socket.AF_INET6 if ":" in bind else socket.AF_INET
    with socket.socket(family) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((bind, port))
        except OSError:
            return False
    return True


class _OneFile(http.server.SimpleHTTPRequestHandler):
    """Serves the recording and nothing else, to the viewer's page (another port: CORS)."""

    path_served: Path

    def translate_path(self, path: str) -> str:
        return str(self.path_served) if urllib.parse.urlsplit(path).path == f"/{self.path_served.name}" else ""

    def end_headers(self) -> None:
        self.send_header("Access-Control-Allow-Origin", "*")
        super().end_headers()

    def log_message(self, *args) -> None:  # not on the terminal the URL was printed to
        pass


class _FileServer(http.server.ThreadingHTTPServer):
    daemon_threads = True

    def handle_error(self, request, client_address) -> None:
        """A browser that closes its connection mid-reply (a reload, a closed tab) is no error."""
        if not isinstance(sys.exc_info()[1], ConnectionError):
            super().handle_error(request, client_address)


class WebViewer:
    """rerun's web viewer for one recording: the page on ``bind:port`` (the ``rerun`` binary)
    and the .rrd file on ``bind:port + 1`` (a plain HTTP server in this process), which the page
    fetches. Forward both when tunnelling. rerun's own gRPC proxy would serve the recording as
    well, but it keeps a core ~45 % busy even with no browser connected (rerun 0.41, measured),
    which slowed the software-rendered viewer's start on a small machine."""

    def __init__(
        self,
        path: str | Path,
        owner: ProcessOwner,
        bind: str = "127.0.0.1",
        port: int = 9090,
        open_browser: bool = False,
    ):
        self.path, self.bind, self.port, self.file_port = Path(path).resolve(), bind, port, port + 1
        self.owner, self.open_browser = owner, open_browser
        self.proc: subprocess.Popen | None = None
        self._out: IO[str] | None = None
        self._files: http.server.ThreadingHTTPServer | None = None

    @property
    def host(self) -> str:
        """Where a browser on this machine reaches the servers."""
        return "127.0.0.1" if self.bind in ("0.0.0.0", "::", "") else self.bind

    def _http(self, port: int) -> str:
        return f"http://{f'[{self.host}]' if ':' in self.host else self.host}:{port}"

    @property
    def file_url(self) -> str:
        return f"{self._http(self.file_port)}/{urllib.parse.quote(self.path.name)}"

    @property
    def url(self) -> str:
        return f"{self._http(self.port)}/?url={urllib.parse.quote(self.file_url, safe='')}"

    def start(self, timeout_s: float = 60.0) -> WebViewer:
        """Start serving; returns once the page and the file answer."""
        for p in (self.port, self.file_port):
            if not port_free(self.bind, p):
                raise ViewerError(f"port {p} on {self.bind} is taken (the viewer needs --port P and P+1): give --port")
        handler = type("RecordingHandler", (_OneFile,), {"path_served": self.path})
        family = socket.AF_INET6 if ":" in self.bind else socket.AF_INET
        server_class = type("Server", (_FileServer,), {"address_family": family})
        self._files = server_class((self.bind, self.file_port), handler)
        threading.Thread(target=self._files.serve_forever, name="rrd-file-server", daemon=True).start()
        env = dict(os.environ)
        if not self.open_browser:
            env["BROWSER"] = shutil.which("true") or "true"  # rerun opens $BROWSER otherwise
        args = [self.file_url, "--web-viewer", "--bind", self.bind, "--web-viewer-port", str(self.port)]
        self.proc, self._out = _start(args, self.owner, env)
        end = time.monotonic() + timeout_s
        while True:
            if self.proc.poll() is not None:
                why = _last_line(self._out)
                self.stop()
                raise ViewerError(f"rerun exited ({self.proc.returncode}) before serving: {why}")
            if self._answers():
                return self
            if time.monotonic() > end:
                self.stop()
                raise ViewerError(f"the web viewer did not answer within {timeout_s:.0f} s")
            time.sleep(0.1)

    def _answers(self) -> bool:
        try:
            for url in (f"{self._http(self.port)}/", self.file_url):
                with urllib.request.urlopen(url, timeout=2) as r:
                    if r.status != 200:
                        return False
            return True
        except OSError:
            return False

    def wait(self) -> int:
        if self.proc is None:
            raise ViewerError("the web viewer was not started")
        return self.proc.wait()

    def stop(self) -> None:
        if self.proc is not None:
            stop(self.proc)
        if self._files is not None:
            self._files.shutdown()
            self._files.server_close()
            self._files = None
        if self._out is not None:
            self._out.close()
            self._out = None

    def __enter__(self) -> WebViewer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
