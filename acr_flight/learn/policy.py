"""A trained actor (``Policy``) and its file: what the env rollouts and the bridge run.

The bridge calls, per UAV: ``policy.message(obs)`` to get what it sends, and
``policy.act_agent(obs, mean, leader=...)`` with the mean it received: ``Policy`` is an
``acr_flight.actor.Actor``, as the onnxruntime actor of an exported policy is.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

import numpy as np
import torch

from acr_flight import model
from acr_flight.actor import PolicyMismatch, Scheme, check_fits
from acr_flight.learn.args import DENSE_LAYERS
from acr_flight.learn.networks import PolicyNet, SchemeNets, build_nets, scheme_forward

POLICY_FORMAT = "acr-policy/1"


class Policy:
    """A trained actor: the nets of one scheme plus what it was trained on."""

    def __init__(
        self,
        scheme: str,
        nets: SchemeNets,
        obs_dim: int,
        num_agents: int,
        meta: dict[str, Any] | None = None,
        obs_layout_version: int = model.OBS_LAYOUT_VERSION,
    ):
        self.scheme = Scheme(scheme)
        self.nets = nets.eval()
        self.obs_dim = obs_dim
        self.num_agents = num_agents
        self.meta = dict(meta or {})
        self.obs_layout_version = obs_layout_version

    @property
    def architecture(self) -> dict[str, int]:
        """The network's shape as Table III counts it: inputs D, hidden width, Linear layers, communication
        layers L. A scheme's nets share their shape by construction (``build_nets``), so the first tells it."""
        net = self.nets.first
        return {
            "obs_dim": self.obs_dim,
            "hidden": net.hidden_units,
            "comm_layers": net.comm_layers,
            "dense_layers": net.dense_layers,
        }

    # ---------------------------------------------------------- batched, for env rollouts

    @torch.no_grad()
    def act(self, obs: np.ndarray, alive: np.ndarray, leader: np.ndarray) -> np.ndarray:
        """Greedy actions (B, M) from observations (B, M, D): argmax of the softmax (section III-C)."""
        logits = scheme_forward(
            self.nets, self.scheme, torch.as_tensor(obs), torch.as_tensor(alive), torch.as_tensor(leader)
        )
        return logits.argmax(-1).numpy()

    def act_leader_unheard(self, obs: np.ndarray, alive: np.ndarray, leader: np.ndarray) -> np.ndarray:
        """``act`` with the leader's received mean zeroed, its members unchanged: what the CommNet
        message is worth to the proposed scheme (issue 14's ablation). The leader is marked as
        receiving nothing, which ``scheme_forward`` turns into a zero message."""
        hears = alive & (np.arange(alive.shape[1]) != np.asarray(leader)[:, None])
        return self.act(obs, hears, leader)

    # ---------------------------------------------------------- one agent, for the bridge

    def _net_for(self, leader: bool) -> PolicyNet:
        return self.nets[self.scheme.net_for(leader)]

    @torch.no_grad()
    def message(self, obs: np.ndarray, leader: bool = False) -> np.ndarray:
        """The embedding h1 (EMBED_DIM floats) this agent sends: DNN h1 for a proposed-scheme
        member, CommNet h1 in comp1. comp2 agents send nothing but this still returns h1."""
        return self._net_for(leader).encode(torch.as_tensor(obs, dtype=torch.float32)).numpy()

    @torch.no_grad()
    def act_agent(self, obs: np.ndarray, mean_message: np.ndarray | None = None, leader: bool = False) -> int:
        """One agent's greedy action from its observation (D,) and the mean it received (EMBED_DIM,).

        ``mean_message`` None means no live sender (a zero message). Members of
        the proposed scheme and comp2 agents ignore it.
        """
        net = self._net_for(leader)
        h = net.encode(torch.as_tensor(obs, dtype=torch.float32))
        comm = None
        if net.communicates:
            comm = torch.zeros_like(h) if mean_message is None else torch.as_tensor(mean_message, dtype=torch.float32)
        return int(net.head(net.communicate(h, comm)).argmax(-1))


def common_architecture(policies: list[Policy]) -> dict[str, int] | None:
    """The one architecture all ``policies`` share, for a report's FLOPs table; None where they differ."""
    shapes = {tuple(p.architecture.items()) for p in policies}
    return dict(shapes.pop()) if len(shapes) == 1 else None


def save_policy(
    path: str | Path, scheme: str, nets: SchemeNets, params: model.MdpParams, meta: dict[str, Any] | None = None
) -> None:
    """Write the actor's float32 state_dicts and its layout (kilobytes; no optimizer state)."""
    blob = {
        "format": POLICY_FORMAT,
        "scheme": str(scheme),  # a plain string: torch's weights-only load takes no enums
        "obs_layout_version": model.OBS_LAYOUT_VERSION,
        "obs_dim": model.obs_dim(params),
        "num_agents": params.num_agents,
        "num_actions": model.NUM_ACTIONS,
        "hidden": nets.first.hidden_units,
        "comm_layers": nets.first.comm_layers,
        "dense_layers": nets.first.dense_layers,
        "state_dicts": {k: {n: t.detach().float().clone() for n, t in v.state_dict().items()} for k, v in nets.items()},
        "meta": dict(meta or {}),
    }
    tmp = Path(str(path) + ".tmp")
    torch.save(blob, tmp)
    tmp.replace(path)


#: What ``torch.load`` raises on a file that is not a checkpoint: text, an empty or cut-off file,
#: another pickle, a folder.
NOT_A_CHECKPOINT = (pickle.UnpicklingError, RuntimeError, EOFError, KeyError, OSError)


def load_policy(path: str | Path, config=None) -> Policy:
    """Load a policy file; with a config, refuse one trained on another layout or fleet size."""
    path = Path(path)
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise PolicyMismatch(f"{path}: no such policy file") from None
    except NOT_A_CHECKPOINT as e:
        raise PolicyMismatch(f"{path}: not a policy file ({e.__class__.__name__})") from None
    if not isinstance(blob, dict) or blob.get("format") != POLICY_FORMAT:
        raise PolicyMismatch(f"{path}: not an {POLICY_FORMAT} policy file")
    if config is not None:
        check_fits(path, blob, config)
    nets = build_nets(
        blob["scheme"],
        blob["obs_dim"],
        blob["num_actions"],
        blob["hidden"],
        blob.get("comm_layers", 1),  # files from before the option: one communication step
        blob.get("dense_layers", DENSE_LAYERS),
    )
    for k, sd in blob["state_dicts"].items():
        nets[k].load_state_dict(sd)
    return Policy(blob["scheme"], nets, blob["obs_dim"], blob["num_agents"], blob["meta"], blob["obs_layout_version"])
