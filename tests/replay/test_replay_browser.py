"""``acr replay --web`` in a real browser: Debian's chromium, headless, software-rendered
(SwiftShader), driven by playwright through the system binary (playwright's own browser
downloads cannot be fetched here). The map view must draw every UAV in its colour (of agents that
flew the very same track, the one drawn on top); the screenshot is kept as a test artifact
(``tests/artifacts/replay_web.png``, path printed)."""

from __future__ import annotations

import io
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from acr_flight.launch import free_base_port
from acr_flight.replay.layout import MAP_BG, PALETTE
from helpers import ROOT, interrupt_session

pytestmark = pytest.mark.slow

ARTIFACT = ROOT / "tests" / "artifacts" / "replay_web.png"
VIEWPORT = {"width": 1280, "height": 800}
#: Software WebGL (ANGLE on SwiftShader); nothing leaves the machine (the viewer's page links
#: web fonts and its wasm fetches analytics and release notes: they resolve to nothing); wasm
#: compiled once by the baseline compiler, without the optimising tier that competes for the
#: same cores while the viewer starts.
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-default-apps",
    "--disable-extensions",
    "--mute-audio",
    "--disable-dev-shm-usage",
    "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1, EXCLUDE localhost",
    "--js-flags=--liftoff --no-wasm-tier-up",
]
#: Generous for a loaded 2-core machine, where the first full picture took 1.5-3.5 minutes.
FIRST_PICTURE_TIMEOUT_S = 480.0
MIN_PIXELS = 30


def map_view(img: np.ndarray) -> np.ndarray | None:
    """The map view: the bounding box of its background colour (the blueprint sets it)."""
    mask = (np.abs(img.astype(np.int16) - np.array(MAP_BG)) <= 3).all(-1)
    if mask.sum() < 10_000:
        return None
    rows, cols = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
    return img[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1]


def seen_alike(result, num_agents: int, num_non_agents: int) -> list[list[int]]:
    """The UAVs grouped by what the map can tell apart: agents that ended every step in the same
    place after the same actions draw one track and one circle, so only the top one can show;
    each non-agent hovers in a place of its own."""
    tracks: dict[tuple, list[int]] = {}
    for i in range(num_agents):
        xy = tuple(tuple(np.round(step[i], 1)) for step in result.agent_xy)
        tracks.setdefault((xy, tuple(a[i] for a in result.actions)), []).append(i)
    return list(tracks.values()) + [[num_agents + k] for k in range(num_non_agents)]


def colour_pixels(view: np.ndarray, colours: np.ndarray, tol: int = 16) -> list[int]:
    px = view.reshape(-1, 3).astype(np.int16)
    return [int((np.abs(px - c.astype(np.int16)) <= tol).all(-1).sum()) for c in colours]


def _serve(recording: Path) -> tuple[subprocess.Popen, str]:
    port = free_base_port(2)
    proc = subprocess.Popen(
        [sys.executable, "-m", "acr_flight.cli", "replay", str(recording), "--web", "--port", str(port)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    for line in proc.stdout:
        if "open http" in line:
            return proc, line.split("open ", 1)[1].strip()
    proc.wait(10)
    raise AssertionError(f"acr replay --web exited: {proc.stderr.read()}")


@pytest.mark.timeout(FIRST_PICTURE_TIMEOUT_S + 240)
def test_the_web_viewer_draws_every_uav_in_its_colour(short_flight, tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api")
    from PIL import Image

    chromium = shutil.which("chromium")
    if chromium is None:
        pytest.skip("Debian's chromium is not installed (.ci/run installs it)")
    out, cfg, result = short_flight
    colours = PALETTE[: cfg.fleet.num_agents + cfg.fleet.num_non_agents]
    groups = seen_alike(result, cfg.fleet.num_agents, cfg.fleet.num_non_agents)
    server, url = _serve(out / "mission.rrd")
    blocked: list[str] = []
    try:
        with sync_api.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, headless=True, args=CHROMIUM_ARGS)
            try:
                page = browser.new_page(viewport=VIEWPORT)

                def loopback_only(route):
                    if route.request.url.startswith(("http://127.0.0.1", "ws://127.0.0.1", "data:", "blob:")):
                        route.continue_()
                    else:
                        blocked.append(route.request.url)
                        route.abort()

                page.route("**/*", loopback_only)
                t0 = time.monotonic()
                page.goto(url, wait_until="load")
                counts, png = [0] * len(colours), b""
                while time.monotonic() - t0 < FIRST_PICTURE_TIMEOUT_S:
                    png = page.screenshot(timeout=180_000)  # a frame takes tens of seconds while it loads
                    view = map_view(np.asarray(Image.open(io.BytesIO(png)).convert("RGB")))
                    counts = colour_pixels(view, colours) if view is not None else [0] * len(colours)
                    if _every_group_shows(counts, groups):
                        break
                    time.sleep(3.0)
                first_picture_s = time.monotonic() - t0
            finally:
                browser.close()
    finally:
        interrupt_session(server, 30)
    for path in (tmp_path / "replay_web.png", ARTIFACT):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(png)
    print(f"\nscreenshot: {ARTIFACT} ({first_picture_s:.0f} s to the full map; pixels per UAV {counts})")
    print(f"requests kept off the network: {len(blocked)}; UAVs the map can tell apart: {groups}")
    assert _every_group_shows(counts, groups), f"UAV colours in the map view: {counts} (screenshot {ARTIFACT})"
    assert len(groups) > cfg.fleet.num_non_agents + 1, f"the agents all flew one track: {groups}"


def _every_group_shows(counts: list[int], groups: list[list[int]]) -> bool:
    return all(max(counts[i] for i in group) >= MIN_PIXELS for group in groups)
