"""A policy's networks as ONNX graphs, for onboard agents that run onnxruntime instead of torch.

Each network the scheme runs becomes one graph with the onboard agent's interface: ``obs``
[batch, D] (and for the CommNet ``mean_message`` [batch, E], eq. 15) to ``logits`` [batch, 10] and
``message`` [batch, E], the embedding h1 the agent sends. ``acr_flight.actor.OnnxActor`` runs them.

torch's TorchScript exporter (``dynamo=False``) writes them: of torch's two exporters it needs only
the ``onnx`` package (the dynamo one also needs onnxscript), takes a fraction of a second per network
instead of seconds to minutes, and writes one self-contained file. torch 2.13 still has it, though
it warns that it is deprecated; should it go, ``dynamo=True`` writes the same graphs. Opset 18:
nothing newer is needed, and onnxruntime has run it since 1.14.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path

import torch
from torch import nn

from acr_flight import model
from acr_flight.actor import ONNX_FORMAT, SIDECAR
from acr_flight.learn.networks import EMBED_DIM, PolicyNet
from acr_flight.learn.policy import load_policy

OPSET = 18


class _AgentGraph(nn.Module):
    """One network as an agent runs it: (obs[, mean_message]) -> (logits, message)."""

    def __init__(self, net: PolicyNet):
        super().__init__()
        self.net = net

    def forward(self, obs: torch.Tensor, mean_message: torch.Tensor | None = None):
        message = self.net.encode(obs)
        return self.net.head(self.net.communicate(message, mean_message)), message


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _export_net(net: PolicyNet, path: Path) -> dict:
    import onnx  # torch's exporter needs it; imported first so that a missing one is named

    inputs = ["obs", "mean_message"] if net.communicates else ["obs"]
    outputs = ["logits", "message"]
    example = (torch.zeros(1, net.obs_dim),) + ((torch.zeros(1, EMBED_DIM),) if net.communicates else ())
    tmp = path.with_suffix(".onnx.tmp")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # the TorchScript exporter's notice, see above
        torch.onnx.export(
            _AgentGraph(net).eval(),
            example,
            str(tmp),
            dynamo=False,
            input_names=inputs,
            output_names=outputs,
            dynamic_axes={name: {0: "batch"} for name in inputs + outputs},
            opset_version=OPSET,
        )
    onnx.checker.check_model(str(tmp))
    tmp.replace(path)
    return {"file": path.name, "sha256": _sha256(path), "inputs": inputs, "outputs": outputs}


def export_onnx(policy_path: str | Path, out: str | Path) -> dict:
    """Write ``commnet.onnx`` and/or ``dnn.onnx`` and the sidecar ``policy.onnx.json`` to ``out``;
    returns the sidecar. The sidecar carries what ``load_actor`` checks against a mission config
    (observation layout version, D, fleet size), the shapes, checksums, and the policy's card."""
    policy_path, out = Path(policy_path), Path(out)
    policy = load_policy(policy_path)
    out.mkdir(parents=True, exist_ok=True)
    for stale in (out / f"{kind}.onnx" for kind in ("commnet", "dnn")):  # another scheme's, from an earlier export
        stale.unlink(missing_ok=True)
    card_path = policy_path.with_suffix(".json")  # policy.pt -> policy.json, proposed.pt -> proposed.json
    sidecar = {
        "format": ONNX_FORMAT,
        "scheme": policy.scheme,
        "obs_layout_version": policy.obs_layout_version,
        "obs_dim": policy.obs_dim,
        "embed_dim": EMBED_DIM,
        "num_agents": policy.num_agents,
        "num_actions": model.NUM_ACTIONS,
        "opset": OPSET,
        "exporter": f"torch {torch.__version__} torch.onnx.export(dynamo=False)",
        "policy": {"file": policy_path.name, "sha256": _sha256(policy_path)},
        "nets": {kind: _export_net(policy.nets[kind], out / f"{kind}.onnx") for kind in policy.scheme.nets},
        "card": json.loads(card_path.read_text()) if card_path.is_file() else None,
    }
    tmp = out / (SIDECAR + ".tmp")
    tmp.write_text(json.dumps(sidecar, indent=1) + "\n")
    tmp.replace(out / SIDECAR)
    return sidecar
