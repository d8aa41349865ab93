"""`acr evaluate --through-mavlink`: the schemes' episodes flown through the simulator and the bridge."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

POLICIES = Path(__file__).resolve().parents[2] / "policies"


@pytest.mark.slow
@pytest.mark.skipif(not (POLICIES / "proposed.pt").exists(), reason="no shipped policies")
def test_through_mavlink_reports_both(tmp_path):
    out = tmp_path / "eval"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "acr_flight.cli",
            "evaluate",
            "--config",
            "mission_configs/paper.yaml",
            "--policies",
            str(POLICIES),
            "--episodes",
            "1",
            "--out",
            str(out),
            "--through-mavlink",
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=POLICIES.parent,
    )
    assert proc.returncode == 0, proc.stderr
    results = json.loads((out / "results.json").read_text())
    wire = results["proposed"]["through_mavlink"]
    assert len(wire["support_rate"]) == 40 and len(wire["users_per_uav"][0]) == 7
    assert wire["support_rate_difference"] == pytest.approx(
        [w - e for w, e in zip(wire["support_rate"], results["proposed"]["support_rate"])]
    )
    assert any(s > 0 for s in wire["support_rate"])
    report = (out / "report.md").read_text()
    assert "## Through MAVLink" in report and (out / "through_mavlink.png").is_file()
    assert "through_mavlink" not in results["greedy"]  # baselines run in the env only
