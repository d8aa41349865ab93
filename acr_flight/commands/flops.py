"""``acr flops``: FLOPs per decision step beside the paper's Table III."""

from __future__ import annotations

import argparse
import json


def register(subparsers) -> None:
    p = subparsers.add_parser("flops", help="FLOPs per decision step of CommNet, DNN and the three schemes")
    p.add_argument("--config", default=None, help="mission config (default: the paper's)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--architecture",
        choices=("ours", "paper"),
        default="ours",
        help="ours: the shipped networks on the config's observation; paper: the network Table III fits "
        "(six 64-unit layers and the output, L = 5 communication layers, D = 1,081 inputs; docs/model.md)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from acr_flight import model
    from acr_flight.config import load_config
    from acr_flight.learn import flops

    params = model.MdpParams.from_config(load_config(args.config))
    if args.architecture == "paper":
        a = flops.PAPER_ARCHITECTURE
        table = flops.flops_table(
            a["obs_dim"], params.num_agents, a["hidden"], comm_layers=a["comm_layers"], dense_layers=a["dense_layers"]
        )
    else:
        table = flops.flops_table(model.obs_dim(params), params.num_agents)
    if args.json:
        print(json.dumps({**table, "paper": flops.PAPER}))
        return 0
    print(flops.__doc__.split("\n\n")[1].replace("\n", " ").strip())
    print(
        f"{args.architecture} architecture: obs dim {table['obs_dim']}, M = {table['num_agents']}, "
        f"hidden {table['hidden']}, {table['dense_layers']} dense layers, "
        f"{table['comm_layers']} communication layer(s)\n"
    )
    print(f"{'':10}{'ours':>12}{'paper':>12}{'ours/paper':>12}")
    for k in ("commnet", "dnn", "proposed", "comp1", "comp2"):
        print(f"{k:10}{table[k]:>12,}{flops.PAPER[k]:>12,}{table[k] / flops.PAPER[k]:>12.4f}")
    paper_ratio = flops.PAPER["commnet"] / flops.PAPER["dnn"]
    print(f"{'CommNet/DNN':10}{table['commnet_over_dnn']:>12.3f}{paper_ratio:>12.3f}")
    return 0
