"""The CommNet and DNN networks of section III-C and how the three schemes run them.

Both networks are six dense layers, ReLU on the first five, Xavier init (section IV-B):

    encode       layer 1   obs (D) -> h1 (64), ReLU       h1 is the agent's message
    communicate  layer 2   h2 = ReLU(H h1 + C comm)       eq. 14; the DNN has no C term
    head         layers 3-6  64 -> 64 -> 64 -> 64 -> A    ReLU on 3-5, layer 6 linear

``comm`` is eq. 15: the mean of the other agents' messages h1. By default there is
one communication step (L = 1), so a UAV needs one 64-float message per decision
step over the radio. The mean is taken over live senders only; a dead agent
neither sends nor receives, and an agent with no live sender receives a zero
message (its CommNet then acts on its own observation alone).

``comm_layers`` L > 1 applies eqs. 14-15 at each of the first L hidden layers after
the encoder: layer l + 1 is ReLU(H_l h_l + C_l comm_l), comm_l the mean of the others'
h_l, so a decision takes L rounds of messages. ``dense_layers`` counts the Linear
layers, the output included (6 by default, as the paper says); L is at most
dense_layers - 2. The paper's Table III fits L = 5 with six 64-unit layers and an
output layer (``flops.PAPER_ARCHITECTURE``, docs/model.md). Networks with L > 1 run in
the env (``scheme_forward``); the bridge and ONNX export carry one message per step.

Schemes (section IV): ``proposed`` - one leader per episode runs the CommNet on
the mean of the other agents' DNN embeddings h1, the others run the DNN;
``comp1`` - every agent runs the CommNet on the mean of the others' CommNet
messages; ``comp2`` - every agent runs the DNN. One set of parameters per
network type, shared by every agent that runs it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import torch
from torch import nn

from acr_flight.actor import Scheme
from acr_flight.learn.args import DENSE_LAYERS
from acr_flight.model import NUM_ACTIONS

HIDDEN = 64


_Layer = TypeVar("_Layer", bound=nn.Module)

#: Size of the message h1 a UAV sends to the leader (or to everyone, in comp1).
EMBED_DIM = HIDDEN


class PolicyNet(nn.Module):
    """The DNN (``communicates=False``) or CommNet (``True``) network, in three pieces."""

    communicates: bool
    comm_layers: int
    obs_dim: int
    hidden_units: int  # per hidden layer, and the message's length

    def __init__(
        self,
        obs_dim: int,
        out_dim: int = NUM_ACTIONS,
        communicates: bool = False,
        hidden: int = HIDDEN,
        comm_layers: int = 1,
        dense_layers: int = DENSE_LAYERS,
        layers_of: PolicyNet | None = None,
    ):
        """``layers_of``: a DNN whose layers this CommNet runs as its own (the same modules, trained
        together), so that only its C terms are its own; they then start at zero, the network at the DNN."""
        super().__init__()
        if not 1 <= comm_layers <= dense_layers - 2:
            raise ValueError(f"comm_layers must lie in 1..{dense_layers - 2} (dense_layers - 2), got {comm_layers}")
        if layers_of is not None and (not communicates or layers_of.communicates):
            raise ValueError("only a CommNet runs the layers of a DNN")
        self.communicates = communicates
        self.comm_layers = comm_layers
        self.obs_dim, self.hidden_units = obs_dim, hidden

        def layer(name: str, make: Callable[[], _Layer]) -> _Layer:
            """The DNN's layer ``name`` when this network runs ``layers_of``'s, else a new one."""
            return make() if layers_of is None else getattr(layers_of, name)

        # Made in this order, so that a seed gives the networks the documented sweeps trained.
        self.encoder = layer("encoder", lambda: nn.Sequential(nn.Linear(obs_dim, hidden), nn.ReLU()))
        self.hidden_layer = layer("hidden_layer", lambda: nn.Linear(hidden, hidden))
        self.comm_layer = nn.Linear(hidden, hidden, bias=False) if communicates else None
        self.comm_act = nn.ReLU()
        self.head_layers = layer(
            "head_layers",
            lambda: nn.Sequential(
                *(m for _ in range(dense_layers - 3) for m in (nn.Linear(hidden, hidden), nn.ReLU())),
                nn.Linear(hidden, out_dim),
            ),
        )
        #: C_l of the head's first L - 1 layers (eq. 14 at layers 3 .. L + 1); none for L = 1.
        self.comm_more = nn.ModuleList(
            nn.Linear(hidden, hidden, bias=False) for _ in range(comm_layers - 1 if communicates else 0)
        )
        for mod in self.modules() if layers_of is None else [self.comm_layer, *self.comm_more]:
            if isinstance(mod, nn.Linear):
                (nn.init.xavier_uniform_ if layers_of is None else nn.init.zeros_)(mod.weight)
                if mod.bias is not None:
                    nn.init.zeros_(mod.bias)

    @property
    def dense_layers(self) -> int:
        return 2 + sum(isinstance(m, nn.Linear) for m in self.head_layers)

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
        if self.comm_more:
            raise ValueError(f"a CommNet with comm_layers = {self.comm_layers} needs every layer's mean: use rounds()")
        return self.head_layers(hidden)

    def rounds(self, obs: torch.Tensor, mean: Callable[[int, torch.Tensor], torch.Tensor | None]) -> torch.Tensor:
        """Every layer in turn, eq. 14 at the first L hidden layers. ``mean(k, h_k)`` is called with
        this network's hidden state h_k for k = 1..L and gives the communicated mean comm_k
        (eq. 15), or None; the DNN ignores what it gives (its caller may keep the h_k)."""
        h = self.encode(obs)
        h = self.communicate(h, mean(1, h))
        k = 2
        for mod in self.head_layers:
            if not isinstance(mod, nn.Linear):  # the ReLU after a hidden layer
                h = mod(h)
                continue
            z = mod(h)
            if k <= self.comm_layers:
                comm = mean(k, h)
                if comm is not None and self.communicates:
                    z = z + self.comm_more[k - 2](comm)
            h, k = z, k + 1
        return h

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


class SchemeNets(nn.ModuleDict):
    """A scheme's networks by kind ("dnn", "commnet"), typed as the ``PolicyNet``s they are (the
    state dict is a plain ``ModuleDict``'s: policy files read the same)."""

    def __getitem__(self, kind: str) -> PolicyNet:
        net = super().__getitem__(kind)
        assert isinstance(net, PolicyNet)
        return net

    @property
    def first(self) -> PolicyNet:
        """Any of them: they share their shape by construction (``build_nets``)."""
        return self[next(iter(self))]


def scheme_forward(
    nets: SchemeNets, scheme: str, obs: torch.Tensor, alive: torch.Tensor, leader: torch.Tensor
) -> torch.Tensor:
    """Every agent's output (B, M, out) under a scheme, batched over B*M agents.

    ``alive`` (B, M) bool is the two-sided mask: dead agents send nothing and
    receive a zero message. ``leader`` (B,) int is used by ``proposed`` only.
    """
    if scheme == Scheme.COMP2:
        return nets["dnn"](obs)
    recv = alive.unsqueeze(-1).to(obs.dtype)
    if nets["commnet"].comm_layers > 1:
        return _scheme_rounds(nets, scheme, obs, alive, leader, recv)
    if scheme == Scheme.COMP1:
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


def _scheme_rounds(nets, scheme, obs, alive, leader, recv) -> torch.Tensor:
    """``scheme_forward`` for CommNets with L > 1: the communicated mean at every layer l is
    over the other live agents' h_l, the members' DNN h_l for the proposed scheme's leader."""
    if scheme == Scheme.COMP1:
        return nets["commnet"].rounds(obs, lambda k, h: mean_of_others(h, alive) * recv)
    dnn, commnet = nets["dnn"], nets["commnet"]
    b, m = alive.shape
    rows = torch.arange(b)
    member_h: dict[int, torch.Tensor] = {}

    def keep(k: int, h: torch.Tensor) -> None:
        member_h[k] = h
        return None

    out = dnn.rounds(obs, keep)  # every agent's DNN output and hidden states; the leader's row is replaced
    senders = (alive & (torch.arange(m) != leader[:, None])).to(obs.dtype).unsqueeze(-1)

    def leader_mean(k: int, h: torch.Tensor) -> torch.Tensor:
        return (member_h[k] * senders).sum(1) / senders.sum(1).clamp(min=1.0) * recv[rows, leader]

    out = out.clone()
    out[rows, leader] = commnet.rounds(obs[rows, leader], leader_mean)
    return out


def build_nets(
    scheme: str,
    obs_dim: int,
    out_dim: int = NUM_ACTIONS,
    hidden: int = HIDDEN,
    comm_layers: int = 1,
    dense_layers: int = DENSE_LAYERS,
    leader_shares_layers: bool = False,
) -> SchemeNets:
    """The network types a scheme runs: proposed both, comp1 CommNet, comp2 DNN. With
    ``leader_shares_layers`` the proposed scheme's CommNet runs the DNN's layers (``layers_of``);
    the other schemes, with one network each, have no leader's network to share."""
    nets = SchemeNets()
    for k in Scheme.parse(scheme).nets:
        layers_of = nets["dnn"] if k == "commnet" and "dnn" in nets and leader_shares_layers else None
        nets[k] = PolicyNet(obs_dim, out_dim, k == "commnet", hidden, comm_layers, dense_layers, layers_of)
    return nets
