"""How fast a .tlog reads: ``replay.tlog.read_frames`` (numpy over the frame layout) against
pymavlink's own reader (``mavlink_connection(path).recv_match()``), on one synthetic log of a
vehicle's default streams, both in this run: ``python bench/tlog_read.py [--minutes 10]``."""

from __future__ import annotations

import argparse
import struct
import tempfile
import time
from pathlib import Path

from acr_flight import dialect
from acr_flight.replay.tlog import MESSAGES, read_frames


def write_log(path: Path, minutes: float) -> int:
    """A vehicle's link at its streams' rates (position, time, battery and status at 10 Hz,
    heartbeat at 1 Hz); returns the number of frames."""
    mav = dialect.mavlink_module()
    out = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    frames, t0 = 0, 1.7e9
    with path.open("wb") as f:
        for k in range(int(minutes * 60 * 10)):
            t = t0 + k / 10
            msgs = [
                out.global_position_int_encode(
                    int(t * 1e3) & 0xFFFFFFFF, 375_000_000 + k, 1_270_000_000 + k, 50_000, 20_000, 100, -50, 0, 9000
                ),  # fmt: skip
                out.system_time_encode(int(t * 1e6), int(k * 100)),
                out.sys_status_encode(0, 0, 0, 500, 15_800, -1, 80, 0, 0, 0, 0, 0, 0),
                out.battery_status_encode(0, 0, 0, 2500, [15_800] + [65535] * 9, 120, 1000, -1, 80),
            ]
            if k % 10 == 0:
                msgs.append(out.heartbeat_encode(2, 12, 0x81, 4, 4))
            for msg in msgs:
                f.write(struct.pack(">Q", int(t * 1e6)) + msg.pack(out))
                frames += 1
    return frames


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--minutes", type=float, default=10.0, help="flight time the log covers")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "uav_0.tlog"
        n = write_log(path, args.minutes)
        t0 = time.perf_counter()
        ours = sum(len(v) for v in read_frames(path).values())
        numpy_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        log = dialect.connect(str(path))
        theirs = 0
        while (msg := log.recv_match()) is not None:
            theirs += msg.get_type() in MESSAGES
        log.close()
        pymavlink_s = time.perf_counter() - t0
        size_mb = path.stat().st_size / 1e6
    print(f"{n:,} frames ({size_mb:.1f} MB), {args.minutes:g} min of one vehicle")
    print(f"{'reader':<22} {'frames':>9} {'s':>7} {'us/frame':>9}")
    print(f"{'read_frames (numpy)':<22} {ours:>9,} {numpy_s:>7.2f} {1e6 * numpy_s / n:>9.2f}")
    print(f"{'pymavlink recv_match':<22} {theirs:>9,} {pymavlink_s:>7.2f} {1e6 * pymavlink_s / n:>9.2f}")
    print(f"ratio: read_frames is {pymavlink_s / numpy_s:.0f}x pymavlink's reader (same frames: {ours == theirs})")


if __name__ == "__main__":
    main()
