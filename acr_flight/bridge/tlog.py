"""MAVLink telemetry logs (.tlog): each frame as it crossed the link, both directions, after an
8-byte big-endian timestamp in microseconds since the Unix epoch: the format QGroundControl,
MAVProxy and pymavlink's ``mavlink_connection("x.tlog")`` read."""

from __future__ import annotations

import struct
import threading
import time
from pathlib import Path


class Tlog:
    def __init__(self, path: Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("wb")
        self._lock = threading.Lock()  # the leader link and the mission loop may both send
        self.frames = 0

    def write(self, frame: bytes) -> None:
        with self._lock:
            if self._file.closed:
                return
            self._file.write(struct.pack(">Q", int(time.time() * 1e6)) + bytes(frame))
            self.frames += 1

    def close(self) -> None:
        with self._lock:
            self._file.close()
