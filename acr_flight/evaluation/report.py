"""``report.md`` of ``acr evaluate``: our figures beside the paper's, every controller, FLOPs.

The text is the Jinja2 template ``templates/report.md.j2``; this module computes what it shows.
"""

from __future__ import annotations

from functools import cache
from typing import Any

import jinja2
import numpy as np

from acr_flight.config import MissionConfig
from acr_flight.learn.networks import SCHEMES

#: Section IV-C: users surveilled on average over the test (Fig. 5 a-c), and the range the
#: total reward converges to in training (Fig. 4 a).
PAPER_USERS = {"proposed": (12, 15), "comp1": (12, 14), "comp2": (11, 13)}


PAPER_REWARD = {"proposed": (540, 580), "comp1": (540, 580), "comp2": (300, 580)}


def render_report(results: dict[str, Any], cfg: MissionConfig, meta: dict[str, Any], figures: dict[str, Any]) -> str:
    """report.md from the summaries ``evaluate`` adds to ``results`` and its ``meta``."""
    return _template().render(
        meta=meta,
        num_users=cfg.users.num_users,
        results=results,
        beside_paper=[_beside_paper(name, results.get(name)) for name in SCHEMES],
        through_mavlink=[_through_mavlink(name, r) for name, r in results.items() if "through_mavlink" in r],
        figures=figures,
        flops=_flops_rows(cfg),
    )


@cache
def _template() -> jinja2.Template:
    env = jinja2.Environment(
        loader=jinja2.PackageLoader("acr_flight.evaluation", "templates"),
        undefined=jinja2.StrictUndefined,  # a misspelt name fails the render instead of leaving a gap
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
        autoescape=False,  # markdown, not HTML
    )
    env.filters["fmt"] = format  # {{ x|fmt(".1f") }} is format(x, ".1f")
    env.filters["fraction"] = lambda v: "n/a" if v is None else format(v, ".2f")
    return env.get_template("report.md.j2")


def _beside_paper(name: str, result: dict[str, Any] | None) -> dict[str, Any]:
    """One row of "Ours beside the paper"; ``summary`` is None for a scheme that did not run."""
    row: dict[str, Any] = {"name": name, "paper_users": PAPER_USERS[name], "paper_reward": PAPER_REWARD[name]}
    if result is None:
        return row | {"summary": None}
    s = result["summary"]
    users = (s["users_surveilled_min"], s["users_surveilled_max"])
    reward = (s["total_reward_min"], s["total_reward_max"])
    return row | {
        "summary": s,
        "users_against_paper": _compare(users, PAPER_USERS[name], " users", s["users_surveilled_mean"]),
        "reward_against_paper": _compare(reward, PAPER_REWARD[name], "", s["total_reward_mean"]),
    }


def _through_mavlink(name: str, result: dict[str, Any]) -> dict[str, Any]:
    """One row of "Through MAVLink": the env's means beside the wire's, and their difference."""
    wire = result["through_mavlink"]
    diff = np.asarray(wire["support_rate_difference"])
    return {
        "name": name,
        "support_rate_env": float(np.mean(result["support_rate"])),
        "support_rate_wire": float(np.mean(wire["support_rate"])),
        "difference_mean": float(diff.mean()),
        "difference_largest": float(diff[np.argmax(np.abs(diff))]),
        "mean_resolution_env": float(np.mean(result["mean_resolution"])),
        "mean_resolution_wire": float(np.mean(wire["mean_resolution"])),
    }


def _flops_rows(cfg: MissionConfig) -> list[dict[str, Any]]:
    """Table III: ours and the paper's FLOPs per decision step."""
    from acr_flight import model
    from acr_flight.learn import flops

    ours = flops.flops_table(model.obs_dim(model.MdpParams.from_config(cfg)), cfg.fleet.num_agents)
    names = ("commnet", "dnn", "proposed", "comp1", "comp2")
    return [{"name": k, "ours": ours[k], "paper": flops.PAPER[k]} for k in names]


def _compare(ours: tuple[float, float], paper: tuple[float, float], unit: str, mean: float) -> str:
    """Where our range (and mean) lies against the paper's range, in words."""
    lo, hi = ours
    where = "inside" if paper[0] <= mean <= paper[1] else ("below" if mean < paper[0] else "above")
    if lo >= paper[0] and hi <= paper[1]:
        return "within the paper's range"
    if hi < paper[0]:
        return f"below it: our highest ({hi:.1f}) is {paper[0] - hi:.1f}{unit} under the paper's lowest"
    if lo > paper[1]:
        return f"above it: our lowest ({lo:.1f}) is {lo - paper[1]:.1f}{unit} over the paper's highest"
    ends = [f"{gap:.1f}{unit} {side}" for gap, side in ((paper[0] - lo, "below"), (hi - paper[1], "above")) if gap > 0]
    return f"overlaps it, reaching {' and '.join(ends)} it; our mean is {where} it"
