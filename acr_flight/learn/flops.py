"""FLOPs per decision step (section IV-C, Table III), counted from the actual modules.

Convention: a Linear layer costs 2*in*out (one multiply and one add per weight)
plus ``out`` for its bias; a ReLU one per element; the output softmax 3 per
action (exp, sum, divide). The CommNet adds, at each of its L communication
layers, the mean of eq. 15 over M-1 messages ((M-2)*E adds + E divides = (M-1)*E)
and the sum H h + C comm (E).
Only the actor runs at a decision step, so only the actor is counted. A
scheme's cost is the sum over its M agents: proposed = 1 CommNet + (M-1) DNN,
comp1 = M CommNet, comp2 = M DNN.
"""

from __future__ import annotations

import torch
from torch import nn

from acr_flight.learn.networks import DENSE_LAYERS, PolicyNet

#: Table III of the paper.
PAPER = {"commnet": 222_521, "dnn": 181_369, "proposed": 766_628, "comp1": 890_084, "comp2": 725_476}

#: The network Table III fits under this counting (docs/model.md, "Table III reconstructed"):
#: six 64-unit dense layers and the output layer, eqs. 14-15 at five layers, D = 1,081 inputs.
PAPER_ARCHITECTURE = {"obs_dim": 1081, "hidden": 64, "dense_layers": 7, "comm_layers": 5}


def policy_flops(net: PolicyNet, num_agents: int) -> int:
    """One agent's actor forward, counted by hooks on its Linear and ReLU modules."""
    count = [0]

    def on_linear(mod: nn.Linear, _inp, _out):
        count[0] += 2 * mod.in_features * mod.out_features + (mod.out_features if mod.bias is not None else 0)

    def on_relu(_mod, _inp, out):
        count[0] += out.numel()

    hooks = [
        m.register_forward_hook(on_linear if isinstance(m, nn.Linear) else on_relu)
        for m in net.modules()
        if isinstance(m, (nn.Linear, nn.ReLU))
    ]
    try:
        with torch.no_grad():
            obs = torch.zeros(1, net.obs_dim)
            out = net.rounds(obs, lambda _k, h: torch.zeros_like(h))
            embed = net.hidden_units
            extra = net.comm_layers * ((num_agents - 1) * embed + embed) if net.communicates else 0
    finally:
        for hk in hooks:
            hk.remove()
    return count[0] + extra + 3 * out.shape[-1]


def flops_table(
    obs_dim: int,
    num_agents: int,
    hidden: int = 64,
    num_actions: int = 10,
    comm_layers: int = 1,
    dense_layers: int = DENSE_LAYERS,
) -> dict[str, float]:
    """Per-policy and per-scheme FLOPs per decision step, plus the CommNet/DNN ratio."""
    nets = {
        kind: PolicyNet(obs_dim, num_actions, kind == "commnet", hidden, comm_layers, dense_layers)
        for kind in ("commnet", "dnn")
    }
    commnet, dnn = (policy_flops(nets[k], num_agents) for k in ("commnet", "dnn"))
    m = num_agents
    return {
        "commnet": commnet,
        "dnn": dnn,
        "proposed": commnet + (m - 1) * dnn,
        "comp1": m * commnet,
        "comp2": m * dnn,
        "commnet_over_dnn": round(commnet / dnn, 4),
        "obs_dim": obs_dim,
        "num_agents": m,
        "hidden": hidden,
        "comm_layers": comm_layers,
        "dense_layers": dense_layers,
    }
