"""Real-autopilot tests: ``require_stack(stack)`` skips with the one-line reason when the stack is
not configured (ACR_ARDUPILOT_SITL / ACR_PX4_SITL unset), and fails instead where
ACR_REQUIRE_AUTOPILOTS=1 (``sitl.require``); a configured stack that does not start fails the
test (``sitl.SitlError``)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import sitl
import yaml
from flying import CFG, Observer

from helpers import write_policy


@pytest.fixture
def require_stack():
    return sitl.require


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """The mission config, an (untrained) proposed-scheme policy for it, and the users' briefing."""
    d = tmp_path_factory.mktemp("real")
    config = d / "mission.yaml"
    config.write_text(yaml.safe_dump(CFG.model_dump(mode="json")))
    users = np.random.default_rng(0).uniform(50.0, 550.0, (CFG.users.num_users, 2))
    briefing = d / "briefing.json"
    briefing.write_text(json.dumps({"users": users.tolist()}))
    return {"config": config, "policy": write_policy(d / "proposed.pt", "proposed", CFG), "briefing": briefing}


@pytest.fixture
def observer_of():
    made = []

    def make(fleet) -> Observer:
        made.append(Observer(fleet))
        return made[-1]

    yield make
    for o in made:
        o.close()
