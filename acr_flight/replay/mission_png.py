"""``mission.png``: one flown mission at a glance, in the replay's colours (``layout.PALETTE``)."""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from acr_flight.replay import layout as L  # noqa: E402

FAILED = tuple((L.FAILED / 255.0).tolist())
#: The events of an agent that left the mission without failing, and what the map says of it.
LEFT_WITHOUT_FAILING = {"battery": "home on its reserve", "taken_over": "with the pilot in command"}
#: An event's text that says a vehicle failed ("failsafe" is a warning, not a failure).
FAILURE_WORDS = re.compile(r"\bfail(ed|ure)\b")


def _rgb(i: int) -> tuple[float, float, float]:
    r, g, b = (L.PALETTE[i % len(L.PALETTE)] / 255.0).tolist()
    return (r, g, b)


def plot_mission(summary: dict, width_m: float, height_m: float, path: str | Path, flight=None) -> Path:
    """The agents' trails over the users (in the colour of the UAV that held them at the end),
    the non-agent UAVs, every failure where it happened (a red X; an agent that went home on its
    reserve or to the pilot in command is labelled so, in its colour), and support rate and
    batteries over t; a legend names each. ``flight`` (``tlog.read_mission_flight``): the
    vehicles' own tracks at telemetry rate, the non-agents' among them; without it the agents'
    positions per decision step are drawn."""
    xy = np.asarray(summary["agent_xy"], dtype=np.float64)  # (T, M, 2)
    m = xy.shape[1] if xy.ndim == 3 else 0
    fig, (ax_map, ax_t) = plt.subplots(1, 2, figsize=(12, 5), gridspec_kw={"width_ratios": [1, 1.25]})
    handles: list = []
    if summary.get("user_xy"):
        users = np.asarray(summary["user_xy"])
        holder = np.asarray(summary["holder"][-1]) if summary.get("holder") else np.full(len(users), -1)
        colours = [L.tint(L.PALETTE[h % len(L.PALETTE)]) / 255.0 if h >= 0 else L.UNHELD / 255.0 for h in holder]
        ax_map.scatter(users[:, 0], users[:, 1], s=16, marker="s", c=colours, edgecolor="0.4", lw=0.3, zorder=3)
        handles.append(Line2D([], [], ls="", marker="s", color="0.7", mec="0.4", label="user (holder's tint)"))
    tracks = {v.name: v for v in flight.vehicles} if flight is not None else {}
    alive = np.asarray(summary.get("agent_alive") or np.ones(xy.shape[:2], dtype=bool), dtype=bool)
    left = _left_without_failing(summary.get("events", []))
    agents_lost = False
    for i in range(m):
        name, c = f"uav_{i}", _rgb(i)
        track = tracks.get(name)
        line = track.xy_m if track is not None else xy[:, i]
        ax_map.plot(line[:, 0], line[:, 1], "-", lw=1.2, color=c, zorder=4)
        ax_map.plot(xy[:, i, 0], xy[:, i, 1], "o", ms=2.5, color=c, zorder=4)
        ax_map.scatter(*xy[-1, i], marker="*", s=140, color=c, edgecolor="k", zorder=6)
        handles.append(Line2D([], [], color=c, marker="*", mec="k", ms=9, label=name))
        if len(alive) and not alive[-1, i]:
            last = int(np.flatnonzero(alive[:, i])[-1]) if alive[:, i].any() else 0
            if name in left:
                label = f"{name} {left[name]}"
                ax_map.annotate(label, xy[last, i], xytext=(6, -12), textcoords="offset points", fontsize=7, color=c)
            else:
                _failure(ax_map, xy[last, i], f"{name} lost")
                agents_lost = True
    non_agents = [v for v in (flight.vehicles if flight is not None else []) if v.name.startswith("non_agent_")]
    failed_named = _failed_in_events(summary.get("events", []))
    for v in non_agents:
        c = _rgb(m + int(v.name.rsplit("_", 1)[1]))
        ax_map.plot(v.xy_m[:, 0], v.xy_m[:, 1], "-", lw=0.8, color=c, zorder=4)
        ax_map.scatter(*v.xy_m[-1], marker="^", s=130, color=c, edgecolor="k", zorder=5)
        handles.append(Line2D([], [], ls="", color=c, marker="^", mec="k", ms=7, label=L.short(v.name)))
        if v.failure is not None:
            _failure(ax_map, v.position_at(v.failure[0])[0], f"{L.short(v.name)} failed")
        elif v.name in failed_named:  # the mission saw it fail where its own log does not tell
            _failure(ax_map, v.xy_m[-1], f"{L.short(v.name)} failed")
    if failed_named or agents_lost or any(v.failure for v in non_agents):
        handles.append(Line2D([], [], ls="", marker="x", color=FAILED, mew=2.5, ms=9, label="failure"))
    ax_map.set(
        xlim=(0, width_m),
        ylim=(0, height_m),
        aspect="equal",
        title="flight: trails, users by final holder, failures",
        xlabel="x east [m]",
        ylabel="y north [m]",
    )
    ax_map.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    if failed_named and not non_agents:  # failures known only from the events: named under the map
        ax_map.text(0.0, -0.16, "failed: " + ", ".join(failed_named), transform=ax_map.transAxes, color=FAILED)
    t = np.arange(1, summary["steps"] + 1)
    ax_t.plot(t, summary["support_rate"], "k-", lw=2, label="support rate")
    ax_t.set(
        xlabel="t (decision step)", ylabel="support rate", ylim=(0, 1), title=f"{summary.get('scheme', '')} mission"
    )
    ax_b = ax_t.twinx()
    battery = np.asarray(summary["battery_wh"])
    for i in range(battery.shape[1] if battery.ndim == 2 else 0):
        ax_b.plot(t, battery[:, i], ":", lw=1.5, color=_rgb(i), label=f"uav_{i} battery")
    ax_b.set_ylabel("usable battery [Wh] (dotted)")
    lines = ax_t.get_legend_handles_labels()
    more = ax_b.get_legend_handles_labels()
    ax_t.legend(lines[0] + more[0], lines[1] + more[1], fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return Path(path)


def _failure(ax, xy, label: str) -> None:
    ax.scatter(*xy, marker="x", s=120, color=FAILED, linewidths=2.5, zorder=7)
    ax.annotate(label, xy, xytext=(6, -12), textcoords="offset points", fontsize=7, color=FAILED, zorder=7)


def _failed_in_events(events) -> list[str]:
    """The UAVs the mission's events call failed (strings, or records with a ``text``)."""
    names = []
    for e in events:
        text = e.get("text", "") if isinstance(e, dict) else str(e)
        uav = e.get("uav") if isinstance(e, dict) else None
        for word in ([uav] if uav else []) + text.replace(":", " ").split():
            if word and L.VEHICLE.fullmatch(word) and FAILURE_WORDS.search(text) and word not in names:
                names.append(word)
    return names


def _left_without_failing(events) -> dict[str, str]:
    """Agent name -> what the map says of an agent that left the mission without failing (records)."""
    return {
        e["uav"]: LEFT_WITHOUT_FAILING[e["kind"]]
        for e in events
        if isinstance(e, dict) and e.get("kind") in LEFT_WITHOUT_FAILING and e.get("uav")
    }
