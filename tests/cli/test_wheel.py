"""The built wheel works outside the checkout: package data inside it, ``acr`` run from another folder.

The wheel is built from a copy of the checkout through setuptools' PEP 517 hook (what ``pip wheel``
calls), unpacked without dependencies into a folder of its own, and run from an empty working folder
with that folder first on the path, so nothing of the checkout can be found by accident.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from acr_flight.actor import SCHEMES
from helpers import ROOT

#: What the build reads: the project's files, without build outputs or local environments.
SOURCES = ("pyproject.toml", "README.md", "LICENSE", "acr_flight", "sim", "mission_configs", "policies")
NOT_SOURCES = shutil.ignore_patterns("__pycache__", "*.egg-info", "build")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    src = tmp_path_factory.mktemp("src")
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, ignore=NOT_SOURCES)
        else:
            shutil.copy2(ROOT / name, src / name)
    out = tmp_path_factory.mktemp("wheel")
    hook = "import sys, setuptools.build_meta as b; print(b.build_wheel(sys.argv[1]))"
    proc = subprocess.run([sys.executable, "-c", hook, str(out)], cwd=src, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return out / proc.stdout.strip().splitlines()[-1]


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> Path:
    """The wheel unpacked as pip installs it (``--target``, no dependencies: those are this venv's)."""
    target = tmp_path_factory.mktemp("site")
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-index", "--target", str(target), str(wheel)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    return target


def test_the_wheel_holds_the_package_data_and_no_stray_top_level_package(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = {
        "acr_flight/mission_configs/paper.yaml",
        "acr_flight/evaluation/templates/report.md.j2",
        "acr_flight/dialect/acr.xml",
        "acr_sim/cli.py",
        *(f"acr_flight/policies/{s}.{ext}" for s in SCHEMES for ext in ("pt", "json")),
    }
    assert expected <= names, expected - names
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    assert {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")} == {"acr_flight", "acr_sim"}


@pytest.mark.slow
def test_acr_runs_from_another_folder_on_the_shipped_config_and_policies(installed, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(installed)}

    def run(*args: str) -> subprocess.CompletedProcess:
        proc = subprocess.run(args, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, f"{args}: {proc.stderr}"
        return proc

    where = run(sys.executable, "-c", "import acr_flight, acr_sim; print(acr_flight.__file__, acr_sim.__file__)")
    assert all(Path(p).is_relative_to(installed) for p in where.stdout.split()), where.stdout
    acr = (sys.executable, "-m", "acr_flight.cli")
    assert json.loads(run(*acr, "flops", "--json").stdout)["commnet"] > 0
    run(*acr, "evaluate", "--episodes", "1", "--out", "eval", "--no-progress")
    assert "## FLOPs (Table III)" in (tmp_path / "eval" / "report.md").read_text()
    assert set(json.loads((tmp_path / "eval" / "results.json").read_text())) >= set(SCHEMES)
    run(*acr, "mission", "run", "--scheme", "proposed", "--out", "run")
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["steps"] == 40
