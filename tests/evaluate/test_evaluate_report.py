"""report.md, rendered from its template on a small real evaluation: the key lines carry results.json's numbers."""

import json

from acr_flight import model
from acr_flight.config import load_config
from acr_flight.evaluation.baselines import BASELINES
from acr_flight.evaluation.evaluate import evaluate
from acr_flight.evaluation.report import PAPER_USERS
from acr_flight.learn import flops
from helpers import write_policy


def test_report_lines_carry_the_results(tmp_path):
    cfg = load_config(None, episode__num_steps=4)
    for scheme in ("proposed", "comp2"):  # comp1 left out: its row says so and a warning is listed
        write_policy(tmp_path / f"{scheme}.pt", scheme, cfg)
    _, meta = evaluate(cfg, tmp_path, episodes=2, out=tmp_path / "out", progress=False)
    results = json.loads((tmp_path / "out" / "results.json").read_text())
    text = (tmp_path / "out" / "report.md").read_text()
    lines = text.splitlines()

    assert lines[0] == "# acr evaluate: the paper's section IV"
    assert lines[2].startswith(
        f"Test protocol: 2 episodes on one fixed world (layout seed {cfg.protocol.layout_seed}), "
        f"T = 4, N = 25, M = 4, K = 3; seed 0; config digest {meta['config_digest']}. Wall time "
    )
    assert f"- comp1: no {tmp_path / 'comp1.pt'}; scheme skipped" in lines
    assert "| comp1 | not run (no policy) | 12-14 | | | [540, 580] | |" in lines
    s = results["proposed"]["summary"]
    lo, hi = PAPER_USERS["proposed"]
    assert any(
        line.startswith(
            f"| proposed | {s['users_surveilled_min']:.1f}-{s['users_surveilled_max']:.1f} "
            f"(mean {s['users_surveilled_mean']:.1f}) | {lo}-{hi} | "
        )
        for line in lines
    )
    for name in ("proposed", "comp2", *BASELINES):
        s, f = results[name]["summary"], results[name]["fraction_of_planner_by_metric"]
        fraction = "n/a" if f["support_rate_mean"] is None else f"{f['support_rate_mean']:.2f}"
        row = f"| {name} | {s['support_rate_mean']:.3f} | {fraction} | {s['objective_per_episode']:.0f} |"
        assert any(line.startswith(row) for line in lines), name
    table = flops.flops_table(model.obs_dim(model.MdpParams.from_config(cfg)), cfg.fleet.num_agents)
    assert f"| commnet | {table['commnet']:,} | {flops.PAPER['commnet']:,} |" in text
    assert "- Training figure: no --training-runs given." in lines
    assert "## Through MAVLink" not in text  # only with --through-mavlink (tests/evaluate/test_evaluate_mavlink.py)
    headings = [line for line in lines if line.startswith("## ")]
    assert headings == [
        "## Ours beside the paper",
        "## Every controller, and its fraction of the planner",
        "## The baselines",
        "## Figures",
        "## FLOPs (Table III)",
    ]
    assert "{{" not in text and "{%" not in text and text.endswith("|\n")


def test_flops_table_counts_the_network_the_evaluated_policies_have(tmp_path):
    """A deeper, narrower network (7 Linear layers, L = 5, 32 units) is counted as it is, not as the default one."""
    cfg = load_config(None, episode__num_steps=2)
    for scheme in ("proposed", "comp1"):
        write_policy(tmp_path / f"{scheme}.pt", scheme, cfg, hidden=32, comm_layers=5, dense_layers=7)
    _, meta = evaluate(cfg, tmp_path, episodes=1, out=tmp_path / "out", progress=False)
    text = (tmp_path / "out" / "report.md").read_text()
    D = model.obs_dim(model.MdpParams.from_config(cfg))
    assert meta["architecture"] == {"obs_dim": D, "hidden": 32, "comm_layers": 5, "dense_layers": 7}
    assert (
        f"the evaluated policies have: D = {D} inputs, 32 units per hidden layer, 7 Linear layers, "
        "L = 5 communication layers." in text
    )
    deep = flops.flops_table(D, cfg.fleet.num_agents, hidden=32, comm_layers=5, dense_layers=7)
    assert deep["proposed"] != flops.flops_table(D, cfg.fleet.num_agents)["proposed"]
    assert f"| proposed | {deep['proposed']:,} | {flops.PAPER['proposed']:,} |" in text
