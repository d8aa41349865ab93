"""The CommNet and DNN networks of section III-C and how the three schemes run them.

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
"""

from __future__ import annotations

import torch
from torch import nn

from acr_flight.actor import SCHEME_NETS, SCHEMES
from acr_flight.model import NUM_ACTIONS

HIDDEN = 64


#: Size of the message h1 a UAV sends to the leader (or to everyone, in comp1).
EMBED_DIM = HIDDEN


class PolicyNet(nn.Module):
    """The DNN (``communicates=False``) or CommNet (``True``) network, in three pieces."""

    def __init__(self, obs_dim: int, out_dim: int = NUM_ACTIONS, communicates: bool = False, hidden: int = HIDDEN):
        super().__init__()
        self.communicates = communicates
        self.encoder = nn.Sequential(nn.Linear(obs_dim, hidden), nn.ReLU())
        self.hidden_layer = nn.Linear(hidden, hidden)
        self.comm_layer = nn.Linear(hidden, hidden, bias=False) if communicates else None
        self.comm_act = nn.ReLU()
        self.head_layers = nn.Sequential(
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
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


def scheme_forward(
    nets: nn.ModuleDict, scheme: str, obs: torch.Tensor, alive: torch.Tensor, leader: torch.Tensor
) -> torch.Tensor:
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


def build_nets(scheme: str, obs_dim: int, out_dim: int = NUM_ACTIONS, hidden: int = HIDDEN) -> nn.ModuleDict:
    """The network types a scheme runs: proposed both, comp1 CommNet, comp2 DNN."""
    if scheme not in SCHEMES:
        raise ValueError(f"unknown scheme {scheme!r}; choose one of {', '.join(SCHEMES)}")
    kinds = SCHEME_NETS[scheme]
    return nn.ModuleDict({k: PolicyNet(obs_dim, out_dim, communicates=k == "commnet", hidden=hidden) for k in kinds})
