"""What ships inside the package: the paper's mission config and the trained policies.

They live in the repository's top-level ``mission_configs/`` and ``policies/`` folders and
install as ``acr_flight.mission_configs`` and ``acr_flight.policies``, so a checkout, an
editable install and a wheel all find them the same way, from any working folder.
"""

from __future__ import annotations

from importlib.resources import as_file, files
from pathlib import Path


def _path(package: str, name: str) -> Path:
    with as_file(files(package).joinpath(name)) as path:  # a real folder for every install kind here
        return Path(path)


def paper_config() -> Path:
    """The paper's mission (docs/model.md): ``mission_configs/paper.yaml``."""
    return _path("acr_flight.mission_configs", "paper.yaml")


def shipped_policy(scheme: str) -> Path:
    """The trained policy shipped for ``scheme``: ``policies/<scheme>.pt`` (its card beside it)."""
    return _path("acr_flight.policies", f"{scheme}.pt")


def shipped_policies() -> Path:
    """The folder of shipped policies, as ``acr evaluate --policies`` takes it."""
    return shipped_policy("proposed").parent
