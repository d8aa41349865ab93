"""A trained policy's card (``policy.json`` beside ``policy.pt``): what it was trained on, by what,
for how long, how it was selected, and what it scores, as a typed record.

``PolicyCard.record()`` is the JSON written; its keys are the ones the shipped cards, ``acr sweep``
and the benchmarks read (docs/interfaces.md). ``LATE_FROM_T``'s window (t = 20..T) is the one the
paper reports, hence the ``_t20_40`` names.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any


@dataclass(frozen=True)
class HeldOutFigure:
    """The selected actor on random worlds that no run's selection saw."""

    worlds: int
    seed: int
    value: float
    note: str = "random worlds used by no run's selection, never the test world"


@dataclass(frozen=True)
class TestProtocol:
    """The paper's test protocol (one fixed world, 25 episodes) for the selected actor: the
    protocol's settings, then its figures (``model.protocol.rollout``'s keys)."""

    episodes: int
    seed: int
    fixed_layout: bool
    layout_seed: int
    figures: dict[str, Any]
    support_rate_mean_t20_40: float

    def record(self) -> dict[str, Any]:
        head = {k: v for k, v in asdict(self).items() if k not in ("figures", "support_rate_mean_t20_40")}
        return {**head, **self.figures, "support_rate_mean_t20_40": self.support_rate_mean_t20_40}


@dataclass(frozen=True)
class PolicyCard:
    scheme: str
    config: str
    config_digest: str
    training_config_digest: str
    trained_config_digests: list[str]
    obs_layout_version: int
    obs_dim: int
    num_agents: int
    algorithm: str
    trained_by: str
    iterations: int
    iteration_definition: str
    seed: int
    training_wall_time_s: float
    torch_threads: int
    hyperparameters: dict[str, Any]
    selected_iteration: int
    selection: str
    validation_support_rate_mean_t20_40: float
    heldout_validation_support_rate_mean_t20_40: HeldOutFigure
    trained_at_commit: str | None
    final_actor_test_support_rate_mean_t20_40: float
    exploration: str
    test_protocol: TestProtocol
    target_update: str | None = None  # Algorithm 1's soft target update; MAPPO has none

    def record(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if isinstance(value, TestProtocol):
                value = value.record()
            elif isinstance(value, HeldOutFigure):
                value = asdict(value)
            elif name == "target_update" and value is None:
                continue
            out[name] = value
        return out
