"""Fixtures of the training tests."""

import pytest

from helpers import PAPER


@pytest.fixture
def paper_config():
    return PAPER
