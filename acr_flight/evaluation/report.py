"""``report.md`` of ``acr evaluate`` (and of ``acr evaluate --sweep``, across seeds): our figures
beside the paper's, every controller, FLOPs.

The text is the Jinja2 templates ``templates/report.md.j2`` and ``templates/sweep_report.md.j2``
(the parts they share are included from their own files); this module computes what they show.
"""

from __future__ import annotations

from functools import cache
from typing import Any

import jinja2
import numpy as np

from acr_flight.actor import SCHEMES
from acr_flight.config import MissionConfig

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
        flops=_flops_rows(cfg, meta.get("architecture")),
    )


def render_sweep_report(
    results: dict[str, Any], cfg: MissionConfig, meta: dict[str, Any], figures: dict[str, Any]
) -> str:
    """report.md of ``acr evaluate --sweep``: each of the paper's figures beside ours, mean over
    seeds with the 95 % interval (``results`` as ``across_seeds.evaluate_sweep`` builds them)."""
    variants = {name: r for name, r in results.items() if "seeds" in r}
    return _template("sweep_report.md.j2").render(
        meta=meta,
        num_users=cfg.users.num_users,
        num_agents=cfg.fleet.num_agents,
        results=results,
        variants=variants,
        paper_users=PAPER_USERS,
        paper_reward=PAPER_REWARD,
        users_against_paper={
            name: _compare(
                (r["summary"]["users_surveilled_min"], r["summary"]["users_surveilled_max"]),
                PAPER_USERS[r["scheme"]],
                " users",
                r["summary"]["users_surveilled_mean"],
            )
            for name, r in variants.items()
        },
        orders={
            key: _order({name: r["summary_interval"].get(key) for name, r in variants.items()})
            for key in ("mean_resolution_final", "support_rate_first", "support_rate_final", "support_rate_mean")
        }
        | {"critic_loss": _order({name: r["training_final"].get("critic_loss") for name, r in variants.items()})},
        sessions=_sessions(meta["sweep_sessions"]),
        figures=figures,
        flops=_flops_rows(cfg, meta.get("architecture")),
    )


def _order(values: dict[str, list[float] | None]) -> str:
    """Variants from highest to lowest mean, e.g. ``proposed > comp1 ~ comp2``: ``~`` where the two
    neighbours' 95 % intervals overlap (the seeds cannot tell them apart)."""
    ranked = sorted(((v, name) for name, v in values.items() if v is not None), key=lambda x: -x[0][0])
    text = ""
    for i, (v, name) in enumerate(ranked):
        if i:
            above = ranked[i - 1][0]
            text += " ~ " if v[2] >= above[1] else " > "
        text += name
    return text or "n/a"


def _sessions(sessions: list[dict[str, Any]]) -> dict[str, Any]:
    """The sweep's wall time over its sessions (a resumed sweep has several) and the Ray versions."""
    return {
        "count": len(sessions),
        "wall_time_s": round(sum(s.get("wall_time_s", 0.0) for s in sessions), 1),
        "ray_versions": sorted({s["ray_version"] for s in sessions if "ray_version" in s}),
        "cpus": sorted({s["cpus"] for s in sessions if s.get("cpus")}),
    }


@cache
def _template(name: str = "report.md.j2") -> jinja2.Template:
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
    env.filters["ci"] = _interval_text
    return env.get_template(name)


def _interval_text(v: list[float] | None, spec: str = ".1f") -> str:
    """A mean with its 95 % interval over seeds: ``12.3 [11.8, 12.9]``."""
    if v is None:
        return "n/a"
    mean, lo, hi = v
    return f"{mean:{spec}} [{lo:{spec}}, {hi:{spec}}]"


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


def _flops_rows(cfg: MissionConfig, architecture: dict[str, int] | None = None) -> list[dict[str, Any]]:
    """Table III: ours and the paper's FLOPs per decision step, for the default network or the
    ``architecture`` (obs_dim, hidden, comm_layers, dense_layers) the evaluated policies have."""
    from acr_flight import model
    from acr_flight.learn import flops

    shape = architecture or {"obs_dim": model.obs_dim(model.MdpParams.from_config(cfg))}
    ours = flops.flops_table(num_agents=cfg.fleet.num_agents, **shape)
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
