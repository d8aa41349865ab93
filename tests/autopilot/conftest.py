"""Real-autopilot tests: ``require_stack(stack)`` skips with the one-line reason when the stack is
not configured (ACR_ARDUPILOT_SITL / ACR_PX4_SITL unset); a configured stack that does not start
fails the test (``sitl.SitlError``)."""

from __future__ import annotations

import pytest
import sitl


@pytest.fixture
def require_stack():
    def need(stack: str) -> None:
        reason = sitl.missing(stack)
        if reason is not None:
            pytest.skip(reason)

    return need
