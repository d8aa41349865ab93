"""The CommNet and DNN policies of section III-C, the three schemes, and policy files.

Both networks are six dense layers, ReLU on the first five, Xavier init (section IV-B):

    encode       layer 1   obs (D) -> h1 (64), ReLU       h1 is the agent's message
    communicate  layer 2   h2 = ReLU(H h1 + C comm)       eq. 14; the DNN has no C term
    head         layers 3-6  64 -> 64 -> 64 -> 64 -> A    ReLU on 3-5, layer 6 linear

``comm`` is eq. 15: the mean of the other agents' messages h1. There is one
communication step (L = 1), so a UAV needs one 64-float message per decision
step over the radio. The mean is taken over live senders only; a dead agent
neither sends nor receives, and an agent with no live sender receives a zero
message (its CommNet then acts on its own observation alone).

Schemes (section IV): ``proposed`` - one leader per episode runs the CommNet on
the mean of the other agents' DNN embeddings h1, the others run the DNN;
``comp1`` - every agent runs the CommNet on the mean of the others' CommNet
messages; ``comp2`` - every agent runs the DNN. One set of parameters per
network type, shared by every agent that runs it.

The bridge calls, per UAV: ``load_policy(path, cfg)``, ``policy.message(obs)``
to get what it sends, and ``policy.act_agent(obs, mean, leader=...)`` with the
mean it received (or ``net.encode / net.communicate / net.head`` directly).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from acr_flight import mdp
from acr_flight.config import ConfigError, load_config

SCHEMES = ("proposed", "comp1", "comp2")
HIDDEN = 64
#: Size of the message h1 a UAV sends to the leader (or to everyone, in comp1).
EMBED_DIM = HIDDEN
POLICY_FORMAT = "acr-policy/1"


class PolicyMismatch(ConfigError):
    """A policy file that does not fit the mission config it is loaded for."""


class PolicyNet(nn.Module):
    """The DNN (``communicates=False``) or CommNet (``True``) network, in three pieces."""

    def __init__(self, obs_dim: int, out_dim: int = mdp.NUM_ACTIONS, communicates: bool = False,
                 hidden: int = HIDDEN):
        super().__init__()
        self.communicates = communicates
        self.encoder = nn.Sequential(nn.Linear(obs_dim, hidden), nn.ReLU())
        self.hidden_layer = nn.Linear(hidden, hidden)
        self.comm_layer = nn.Linear(hidden, hidden, bias=False) if communicates else None
        self.comm_act = nn.ReLU()
        self.head_layers = nn.Sequential(
            nn.Linear(hidden, hidden), nn.ReLU(),
            nn.Linear(hidden, hidden), nn.ReLU(),
            nn.Linear(hidden, hidden), nn.ReLU(),
            nn.Linear(hidden, out_dim),
        )
        for mod in self.modules():
            if isinstance(mod, nn.Linear):
                nn.init.xavier_uniform_(mod.weight)
                if mod.bias is not None:
                    nn.init.zeros_(mod.bias)

    def encode(self, obs: torch.Tensor) -> torch.Tensor:
        """Layer 1: the hidden state h1, which is also the message this agent sends."""
        return self.encoder(obs)

    def communicate(self, hidden: torch.Tensor, comm: torch.Tensor | None = None) -> torch.Tensor:
        """Layer 2, eq. 14: h2 = ReLU(H h1 + C comm). The DNN ignores ``comm``."""
        z = self.hidden_layer(hidden)
        if self.comm_layer is not None and comm is not None:
            z = z + self.comm_layer(comm)
        return self.comm_act(z)

    def head(self, hidden: torch.Tensor) -> torch.Tensor:
        """Layers 3-6: action logits (actor) or Q values (critic)."""
        return self.head_layers(hidden)

    def forward(self, obs: torch.Tensor, comm: torch.Tensor | None = None) -> torch.Tensor:
        return self.head(self.communicate(self.encode(obs), comm))


def mean_of_others(messages: torch.Tensor, senders: torch.Tensor) -> torch.Tensor:
    """Eq. 15 with a sender mask: for each agent, the mean of the other live senders' messages.

    ``messages`` (B, M, E), ``senders`` (B, M) bool. An agent with no other live
    sender gets zeros.
    """
    s = senders.to(messages.dtype).unsqueeze(-1)
    total = (messages * s).sum(1, keepdim=True) - messages * s
    count = s.sum(1, keepdim=True) - s
    return total / count.clamp(min=1.0)


def scheme_forward(nets: nn.ModuleDict, scheme: str, obs: torch.Tensor, alive: torch.Tensor,
                   leader: torch.Tensor) -> torch.Tensor:
    """Every agent's output (B, M, out) under a scheme, batched over B*M agents.

    ``alive`` (B, M) bool is the two-sided mask: dead agents send nothing and
    receive a zero message. ``leader`` (B,) int is used by ``proposed`` only.
    """
    if scheme == "comp2":
        return nets["dnn"](obs)
    recv = alive.unsqueeze(-1).to(obs.dtype)
    if scheme == "comp1":
        net = nets["commnet"]
        h = net.encode(obs)
        return net.head(net.communicate(h, mean_of_others(h, alive) * recv))
    dnn, commnet = nets["dnn"], nets["commnet"]
    b, m = alive.shape
    rows = torch.arange(b).unsqueeze(1)
    # Each world's agents in the order leader, then the members; each net runs only on its own rows.
    order = (leader.unsqueeze(1) + torch.arange(m)) % m  # (B, M) agent index at each position
    members = order[:, 1:]
    h = dnn.encode(obs[rows, members])  # the members' embeddings, which they send
    member_out = dnn.head(dnn.communicate(h))
    s = alive[rows, members].to(obs.dtype).unsqueeze(-1)
    comm = (h * s).sum(1) / s.sum(1).clamp(min=1.0)  # the leader's mean of the others' embeddings
    comm = comm * recv[rows[:, 0], leader]
    lead_out = commnet.head(commnet.communicate(commnet.encode(obs[rows[:, 0], leader]), comm))
    out = torch.cat([lead_out.unsqueeze(1), member_out], 1)  # by position
    back = order.argsort(1).unsqueeze(-1).expand(-1, -1, out.shape[-1])  # position of each agent
    return out.gather(1, back)


def build_nets(scheme: str, obs_dim: int, out_dim: int = mdp.NUM_ACTIONS, hidden: int = HIDDEN) -> nn.ModuleDict:
    """The network types a scheme runs: proposed both, comp1 CommNet, comp2 DNN."""
    if scheme not in SCHEMES:
        raise ValueError(f"unknown scheme {scheme!r}; choose one of {', '.join(SCHEMES)}")
    nets = {}
    if scheme in ("proposed", "comp2"):
        nets["dnn"] = PolicyNet(obs_dim, out_dim, communicates=False, hidden=hidden)
    if scheme in ("proposed", "comp1"):
        nets["commnet"] = PolicyNet(obs_dim, out_dim, communicates=True, hidden=hidden)
    return nn.ModuleDict(nets)


class Policy:
    """A trained actor: the nets of one scheme plus what it was trained on."""

    def __init__(self, scheme: str, nets: nn.ModuleDict, obs_dim: int, num_agents: int,
                 meta: dict[str, Any] | None = None):
        self.scheme = scheme
        self.nets = nets.eval()
        self.obs_dim = obs_dim
        self.num_agents = num_agents
        self.meta = dict(meta or {})

    # ---------------------------------------------------------- batched, for env rollouts

    @torch.no_grad()
    def act(self, obs: np.ndarray, alive: np.ndarray, leader: np.ndarray) -> np.ndarray:
        """Greedy actions (B, M) from observations (B, M, D): argmax of the softmax (section III-C)."""
        logits = scheme_forward(self.nets, self.scheme, torch.as_tensor(obs), torch.as_tensor(alive),
                                torch.as_tensor(leader))
        return logits.argmax(-1).numpy()

    # ---------------------------------------------------------- one agent, for the bridge

    def _net_for(self, leader: bool) -> PolicyNet:
        if self.scheme == "comp1" or (self.scheme == "proposed" and leader):
            return self.nets["commnet"]
        return self.nets["dnn"]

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


# ---------------------------------------------------------------- policy files


def save_policy(path: str | Path, scheme: str, nets: nn.ModuleDict, params: mdp.MdpParams,
                meta: dict[str, Any] | None = None) -> None:
    """Write the actor's float32 state_dicts and its layout (kilobytes; no optimizer state)."""
    blob = {
        "format": POLICY_FORMAT,
        "scheme": scheme,
        "obs_layout_version": mdp.OBS_LAYOUT_VERSION,
        "obs_dim": mdp.obs_dim(params),
        "num_agents": params.num_agents,
        "num_actions": mdp.NUM_ACTIONS,
        "hidden": nets[next(iter(nets))].hidden_layer.in_features,
        "state_dicts": {k: {n: t.detach().float().clone() for n, t in v.state_dict().items()} for k, v in nets.items()},
        "meta": dict(meta or {}),
    }
    tmp = Path(str(path) + ".tmp")
    torch.save(blob, tmp)
    tmp.replace(path)


def load_policy(path: str | Path, config=None) -> Policy:
    """Load a policy file; with a config, refuse one trained on another layout or fleet size."""
    path = Path(path)
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise PolicyMismatch(f"{path}: no such policy file") from None
    except Exception as e:
        raise PolicyMismatch(f"{path}: not a policy file ({e.__class__.__name__})") from None
    if not isinstance(blob, dict) or blob.get("format") != POLICY_FORMAT:
        raise PolicyMismatch(f"{path}: not an {POLICY_FORMAT} policy file")
    if config is not None:
        p = mdp.MdpParams.from_config(load_config(config))
        want = {"obs_layout_version": mdp.OBS_LAYOUT_VERSION, "obs_dim": mdp.obs_dim(p), "num_agents": p.num_agents}
        have = {k: blob[k] for k in want}
        if have != want:
            fmt = lambda d: ", ".join(f"{k}={v}" for k, v in d.items())  # noqa: E731
            raise PolicyMismatch(f"{path}: policy trained for {fmt(have)} but the config needs {fmt(want)}")
    nets = build_nets(blob["scheme"], blob["obs_dim"], blob["num_actions"], blob["hidden"])
    for k, sd in blob["state_dicts"].items():
        nets[k].load_state_dict(sd)
    return Policy(blob["scheme"], nets, blob["obs_dim"], blob["num_agents"], blob["meta"])
