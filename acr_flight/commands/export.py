"""``acr export POLICY --onnx DIR``: a policy's networks as ONNX graphs for torch-free onboard agents."""

from __future__ import annotations

import argparse
from pathlib import Path

from acr_flight.commands.common import check_output_dir


def register(sub) -> None:
    p = sub.add_parser(
        "export",
        help="write a policy's networks as ONNX graphs (commnet.onnx / dnn.onnx) for `acr agent` on onnxruntime",
    )
    p.add_argument("policy", help="policy file (.pt)")
    p.add_argument(
        "--onnx", required=True, metavar="DIR", help="folder for commnet.onnx and/or dnn.onnx and policy.onnx.json"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from acr_flight.actor import SIDECAR
    from acr_flight.learn.export import export_onnx

    check_output_dir(args.onnx, "--onnx")
    sidecar = export_onnx(args.policy, args.onnx)
    files = [str(Path(args.onnx) / n["file"]) for n in sidecar["nets"].values()] + [str(Path(args.onnx) / SIDECAR)]
    print(
        f"acr export: {sidecar['scheme']} (obs {sidecar['obs_dim']}, message {sidecar['embed_dim']}, "
        f"layout {sidecar['obs_layout_version']}) -> {', '.join(files)}"
    )
    return 0
