"""What one agent runs, without torch: the ``Actor`` an onboard agent holds, and how to load one.

Under each scheme (section IV) an agent runs one of two networks: the leader of ``proposed`` and
every ``comp1`` agent run the CommNet on the mean of the messages they received (eqs. 14-15),
the others the DNN. The onboard agent and the leader link ask an actor for two things only, numpy
in and numpy out: the message h1 it sends, and its greedy action. The torch ``Policy``
(``acr_flight.learn.policy``) is such an actor; so is ``OnnxActor``, which runs the networks that
``acr export --onnx`` writes on onnxruntime, for companion computers without torch.

Both refuse a policy made for another observation layout or fleet size than the mission config's.
Which of the two a ``--policy`` path holds is the commands' choice (``commands.common.load_actor``),
so that this module, below the trainer, never imports it.
"""

from __future__ import annotations

import hashlib
import json
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

from acr_flight import model
from acr_flight.config import ConfigError, load_config

if TYPE_CHECKING:
    from acr_flight.config import MissionConfig


class Scheme(str, Enum):
    """Section IV's three schemes. Members equal and print as their names, the strings that
    policy files, summaries and ``--scheme`` carry."""

    PROPOSED = "proposed"  #: the leader runs the CommNet on its members' messages, the members the DNN
    COMP1 = "comp1"  #: every agent runs the CommNet; the leader relays the means
    COMP2 = "comp2"  #: every agent runs the DNN: no messages and no leader

    def __str__(self) -> str:
        return self.value

    @classmethod
    def parse(cls, name: str) -> Scheme:
        """``name`` as a scheme, or a one-line ConfigError naming the three."""
        try:
            return cls(name)
        except ValueError:
            raise ConfigError(f"unknown scheme {name!r}; choose one of {', '.join(cls)}") from None

    @property
    def nets(self) -> tuple[str, ...]:
        """The networks it runs (one set of parameters per network, shared by the agents that run it)."""
        return {Scheme.PROPOSED: ("dnn", "commnet"), Scheme.COMP1: ("commnet",), Scheme.COMP2: ("dnn",)}[self]

    @property
    def has_leader(self) -> bool:
        """Whether one agent leads: it gathers the messages (proposed, comp1); comp2 sends none."""
        return self is not Scheme.COMP2

    def net_for(self, leader: bool) -> str:
        """The network an agent runs: the CommNet for every comp1 agent and the proposed scheme's leader."""
        return "commnet" if self is Scheme.COMP1 or (self is Scheme.PROPOSED and leader) else "dnn"


SCHEMES = tuple(Scheme)

#: The sidecar ``acr export --onnx`` writes beside ``commnet.onnx`` / ``dnn.onnx``.
ONNX_FORMAT = "acr-onnx/1"
SIDECAR = "policy.onnx.json"


class PolicyMismatch(ConfigError):
    """A policy file that does not fit the mission config it is loaded for."""


class Actor(Protocol):
    """One agent's policy as the onboard agent and the leader link call it."""

    scheme: Scheme

    def message(self, obs: np.ndarray, leader: bool = False) -> np.ndarray:
        """The embedding h1 (E floats) this agent sends, from its observation (D,)."""
        ...

    def act_agent(self, obs: np.ndarray, mean_message: np.ndarray | None = None, leader: bool = False) -> int:
        """The greedy action from the observation (D,) and the mean message received (E,), None for none."""
        ...


def check_fits(path: str | Path, made_for: dict, config: str | Path | MissionConfig) -> None:
    """Refuse, in one line naming both sides, a policy made for another observation layout or fleet."""
    p = model.MdpParams.from_config(load_config(config))
    want = {"obs_layout_version": model.OBS_LAYOUT_VERSION, "obs_dim": model.obs_dim(p), "num_agents": p.num_agents}
    have = {k: made_for.get(k) for k in want}
    if have != want:
        fmt = lambda d: ", ".join(f"{k}={v}" for k, v in d.items())  # noqa: E731
        raise PolicyMismatch(f"{path}: policy trained for {fmt(have)} but the config needs {fmt(want)}")


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


class OnnxActor:
    """The networks of an ``acr export --onnx`` folder on onnxruntime, one session per network.

    Each graph maps ``obs`` [batch, D] (and, for the CommNet, ``mean_message`` [batch, E]) to
    ``logits`` [batch, 10] and ``message`` [batch, E]. A companion computer decides for one agent
    at a time, so each session runs on one thread. With a config, one that does not fit it is refused.
    """

    def __init__(self, folder: str | Path, config: str | Path | MissionConfig | None = None, threads: int = 1):
        import onnxruntime as ort

        folder = Path(folder)
        sidecar_path = folder / SIDECAR
        try:
            sidecar = json.loads(sidecar_path.read_text())
        except FileNotFoundError:
            raise PolicyMismatch(f"{folder}: no {SIDECAR} (not an `acr export --onnx` folder)") from None
        except (OSError, ValueError) as e:
            raise PolicyMismatch(f"{sidecar_path}: unreadable ({e.__class__.__name__})") from None
        ours = isinstance(sidecar, dict) and sidecar.get("format") == ONNX_FORMAT and sidecar.get("scheme") in SCHEMES
        if not ours:
            raise PolicyMismatch(f"{sidecar_path}: not an {ONNX_FORMAT} sidecar")
        if config is not None:
            check_fits(folder, sidecar, config)
        self.sidecar = sidecar
        self.scheme = Scheme(sidecar["scheme"])
        self.obs_dim, self.embed_dim, self.num_agents = sidecar["obs_dim"], sidecar["embed_dim"], sidecar["num_agents"]
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        self.sessions = {}
        for kind in self.scheme.nets:
            entry = sidecar["nets"][kind]
            path = folder / entry["file"]
            if not path.is_file() or _sha256(path) != entry["sha256"]:
                raise PolicyMismatch(f"{path}: missing or not the file {SIDECAR} lists (export again)")
            self.sessions[kind] = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])

    def forward(
        self, obs: np.ndarray, mean_message: np.ndarray | None = None, leader: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """Logits (B, 10) and messages (B, E) of a batch of observations (B, D) for the agent's network."""
        kind = self.scheme.net_for(leader)
        obs = np.asarray(obs, np.float32).reshape(-1, self.obs_dim)
        feed = {"obs": obs}
        if kind == "commnet":
            if mean_message is None:  # no live sender: a zero message, as Policy.act_agent
                mean_message = np.zeros((len(obs), self.embed_dim), np.float32)
            feed["mean_message"] = np.asarray(mean_message, np.float32).reshape(-1, self.embed_dim)
        logits, message = self.sessions[kind].run(None, feed)
        return logits, message

    def message(self, obs: np.ndarray, leader: bool = False) -> np.ndarray:
        return self.forward(obs, None, leader)[1][0]

    def act_agent(self, obs: np.ndarray, mean_message: np.ndarray | None = None, leader: bool = False) -> int:
        return int(self.forward(obs, mean_message, leader)[0][0].argmax())
