import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAPER = str(ROOT / "mission_configs" / "paper.yaml")


def acr(*args, timeout=120):
    """Run the ``acr`` CLI in a fresh interpreter, as a user would."""
    return subprocess.run([sys.executable, "-m", "acr_flight.cli", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def paper_config():
    return PAPER
