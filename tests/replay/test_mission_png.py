"""``mission.png``: the non-agent UAVs from the vehicles' logs, failures as red crosses, a legend."""

from __future__ import annotations

import numpy as np
from PIL import Image

from acr_flight.replay.layout import FAILED, PALETTE
from acr_flight.replay.mission_png import plot_mission
from acr_flight.replay.tlog import read_mission_flight


def _pixels(png, rgb, tol: int = 12, map_only: bool = False) -> int:
    """Pixels of colour ``rgb``; ``map_only``: on the map, the left third (the legend is beside it)."""
    img = np.asarray(Image.open(png).convert("RGB")).astype(np.int16)
    if map_only:
        img = img[:, : img.shape[1] // 3]
    return int((np.abs(img - np.asarray(rgb, dtype=np.int16)) <= tol).all(-1).sum())


def test_mission_png_draws_non_agents_and_failures(short_flight, tmp_path):
    out, cfg, result = short_flight
    summary = result.summary() | {"scheme": "proposed"}
    flight = read_mission_flight(out, cfg)
    plain = plot_mission(summary, cfg.map.width_m, cfg.map.height_m, tmp_path / "plain.png", flight)
    m = cfg.fleet.num_agents
    for j in range(cfg.fleet.num_non_agents):  # a marker and a legend entry each, in the replay's colours
        assert _pixels(plain, PALETTE[m + j]) > 40, f"non_agent_{j}"
    assert _pixels(plain, FAILED) < 20 or any("fail" in str(e) for e in summary["events"])
    lost = dict(summary, agent_alive=[[True] * m, [True] * m, [True, False] + [True] * (m - 2)])
    failed = plot_mission(lost, cfg.map.width_m, cfg.map.height_m, tmp_path / "failed.png", flight)
    assert _pixels(failed, FAILED) > _pixels(plain, FAILED) + 40  # the cross, its label and the legend's


def test_mission_png_draws_no_failure_for_an_agent_home_on_its_reserve(short_flight, tmp_path):
    """uav_1 out of the mission at the end, its battery at the reserve (and its autopilot's failsafe
    warning): labelled in its colour, no red cross, no failure in the legend."""
    out, cfg, result = short_flight
    m = cfg.fleet.num_agents
    summary = result.summary() | {"scheme": "proposed"}
    flight = read_mission_flight(out, cfg)
    plain = plot_mission(summary, cfg.map.width_m, cfg.map.height_m, tmp_path / "plain.png", flight)
    home = [
        {"kind": "failsafe_warning", "step": 3, "uav": "uav_1", "text": "the autopilot reports a failsafe (CRITICAL)"},
        {"kind": "battery", "step": 3, "uav": "uav_1", "text": "battery at reserve: RTL, masked"},
    ]
    alive = [[True] * m, [True] * m, [True, False] + [True] * (m - 2)]
    went_home = dict(summary, agent_alive=alive, events=summary["events"] + home)
    png = plot_mission(went_home, cfg.map.width_m, cfg.map.height_m, tmp_path / "home.png", flight)
    assert _pixels(png, FAILED) <= _pixels(plain, FAILED) + 5
    assert _pixels(png, PALETTE[1]) > _pixels(plain, PALETTE[1])  # its label, in its colour


def test_a_non_agent_the_mission_saw_fail_is_crossed_out_though_its_log_does_not_tell(short_flight, tmp_path):
    """A vehicle whose motors stop says disarmed as it falls; its log alone may not call it failed,
    the mission's ``non_agent_failed`` event does."""
    from dataclasses import replace

    out, cfg, result = short_flight
    summary = result.summary() | {"scheme": "proposed"}
    flight = read_mission_flight(out, cfg)
    flight.vehicles = [replace(v, failure=None) for v in flight.vehicles]
    plain = plot_mission(summary, cfg.map.width_m, cfg.map.height_m, tmp_path / "plain.png", flight)
    event = {"kind": "non_agent_failed", "step": 2, "uav": "non_agent_0", "text": "failed (heartbeat lost)"}
    seen = dict(summary, events=[*summary["events"], event])
    failed = plot_mission(seen, cfg.map.width_m, cfg.map.height_m, tmp_path / "failed.png", flight)
    assert _pixels(failed, FAILED, map_only=True) > _pixels(plain, FAILED, map_only=True) + 40  # cross and label
