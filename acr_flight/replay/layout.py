"""The replay's designed layout for rerun: what is drawn where, in which colour, and the blueprint.

Entity tree (map metres: x east, y north, origin at the map's south-west corner):

- ``map/geo/...``: the 2-D top-down map. rerun's 2-D views draw y down and ignore view
  coordinates, so ``map/geo`` carries a y flip (``Transform3D(scale=[1, -1, 1])``) and the view,
  rooted at ``/map``, shows north up.
- ``world/scene/...``: the 3-D view, z up, altitude exaggerated ``ALT_SCALE`` times (50-65 m
  over 2.4 km is flat at true scale).
- ``plots/<quantity>/<uav>``: one entity per UAV in its map colour, so a plot holds every UAV.
- ``actions/<agent>``, ``modes/<uav>``: state lanes; ``events`` (the bridge's) and
  ``events/vehicles`` (modes, STATUSTEXT, failures): the events log.

Two layers fill it. The decision steps (``log_steps``: users and who holds them, coverage,
support rate, resolution, battery, actions, the leader and its link) come once per step; the
flight (``log_flight``, from the vehicles' .tlogs: tracks, altitude, commanded waypoints, modes,
messages, battery, failures) comes at the rate the vehicles sent it. Timelines: ``sim_time``
(the vehicles' clock) for everything, ``step`` (the decision step a row belongs to) and
``wall_time`` (the logs' own clock) where known.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun.blueprint.encodings import TextLogColumn, TimelineColumn

from acr_flight.model import ACTION_NAMES

#: One colour per UAV index (agents first, then non-agents); red is kept for failures.
PALETTE = np.array(
    [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [188, 189, 34],
        [23, 190, 207],
        [127, 127, 127],
        [90, 60, 200],
    ],
    dtype=np.uint8,
)
UNHELD = np.array([190, 190, 190], dtype=np.uint8)
FAILED = np.array([220, 20, 20], dtype=np.uint8)
#: Users are drawn in a light tint of their holder's colour: a UAV's own colour on the map then
#: comes only from its marker, trail, coverage circle and waypoint (the browser test relies on it).
USER_TINT = 0.55
#: The 2-D map's background (the browser test finds the map view by it; the 3-D ground differs).
MAP_BG = (236, 240, 228)
GROUND_3D = (222, 228, 212)
ALT_SCALE = 10.0
#: Leader-link arrows and plot lines by what became of a member's embedding.
LINK_COLOURS = {"sent": (90, 90, 90), "received": (60, 60, 60), "late": (230, 170, 0), "missing": (220, 20, 20)}
#: Flight-mode lane colours (pymavlink's mode names, PX4 and ArduPilot); others get the viewer's.
MODE_COLOURS = {
    "TAKEOFF": (120, 170, 230),
    "LOITER": (120, 200, 120),
    "HOLD": (120, 200, 120),
    "POSHOLD": (120, 200, 120),
    "GUIDED": (70, 130, 180),
    "OFFBOARD": (70, 130, 180),
    "MISSION": (90, 160, 90),
    "AUTO": (90, 160, 90),
    "RTL": (255, 165, 0),
    "LAND": (200, 120, 60),
    "FAILED": tuple(FAILED),
}
TRAIL_EVERY_S = 1.0
#: The MDP's UAV names: agents ``uav_i``, non-agents ``non_agent_k``.
VEHICLE = re.compile(r"(uav|non_agent)_\d+")


def ui(points: float) -> float:
    """A size in UI points: the same on screen at every zoom (``rr.components.Radius.ui_points``:
    rerun reads a negative radius as UI points)."""
    return -abs(float(points))


def uav_names(num_agents: int, num_non_agents: int) -> list[str]:
    return [f"uav_{i}" for i in range(num_agents)] + [f"non_agent_{k}" for k in range(num_non_agents)]


def short(name: str) -> str:
    """The label drawn beside a marker: short enough to stay readable at the default zoom."""
    return name.replace("non_agent_", "na")


def tint(rgb: np.ndarray) -> np.ndarray:
    rgb = np.asarray(rgb, dtype=np.float64)
    return (rgb + (255.0 - rgb) * USER_TINT).round().astype(np.uint8)


def event_level(text: str) -> str:
    """The bridge's events by what they say: failures and losses are errors, fallbacks warnings."""
    t = text.lower()
    if any(w in t for w in ("fail", "lost", "emergency", "no agent left")):
        return "ERROR"
    if any(
        w in t for w in ("rtl", "late", "dropped", "not acknowledged", "timed out", "interrupt", "breach", "refused")
    ):
        return "WARN"
    return "INFO"


@dataclass
class Layout:
    """Which UAVs a recording draws (names in palette order), over which area, with which layers."""

    names: list[str]
    is_agent: list[bool]
    width_m: float
    height_m: float
    has_steps: bool
    has_flight: bool

    def colour(self, name: str) -> np.ndarray:
        return PALETTE[self.names.index(name) % len(PALETTE)]

    def blueprint(self) -> rrb.Blueprint:
        w, h = self.width_m, self.height_m
        pad = 0.06 * max(w, h)
        # trails: every segment up to the time cursor, on either timeline
        trails = rrb.VisibleTimeRanges(
            [
                rr.VisibleTimeRange(
                    timeline, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative()
                )
                for timeline in ("sim_time", "step")
            ]
        )
        whole = rrb.TimeAxis(
            view_range=rr.TimeRange(start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite())
        )
        map2d = rrb.Spatial2DView(
            name="Map (north up)",
            origin="/map",
            background=list(MAP_BG),
            visual_bounds=rrb.VisualBounds2D(x_range=(-pad, w + pad), y_range=(-h - pad, pad)),
            overrides={f"/map/geo/trail/{n}": trails for n in self.names},
        )
        events = rrb.TextLogView(
            name="Events",
            origin="/events",
            columns=rrb.TextLogColumns(
                timeline_columns=[TimelineColumn("sim_time"), TimelineColumn("step", visible=False)],
                text_log_columns=[
                    TextLogColumn("LogLevel"),
                    TextLogColumn("Body"),
                    TextLogColumn("EntityPath", visible=False),
                ],
            ),
        )
        middle: list[rrb.View] = [events]
        if self.has_flight:
            cx, cy = w / 2, h / 2
            view3d = rrb.Spatial3DView(
                name=f"3-D (altitude x{ALT_SCALE:g})",
                origin="/world",
                line_grid=rrb.LineGrid3D(visible=False),
                eye_controls=rrb.EyeControls3D(
                    kind=rrb.Eye3DKind.Orbital,
                    position=(cx - 0.1 * w, cy - 1.1 * h, 0.95 * h),
                    look_target=(cx, cy, 0.0),
                    eye_up=(0, 0, 1),
                ),
                overrides={f"/world/scene/trail/{n}": trails for n in self.names},
            )
            middle = [view3d, events]
        tabs = []
        if self.has_steps:
            tabs += [
                rrb.TimeSeriesView(
                    name="Support rate & users held",
                    origin="/plots",
                    contents=["/plots/support_rate", "/plots/users_held"],
                    plot_legend=rrb.PlotLegend(corner="LeftTop"),
                    axis_x=whole,
                ),
                rrb.TimeSeriesView(name="Resolution [p]", origin="/plots/resolution_p", axis_x=whole),
                rrb.TimeSeriesView(name="Leader link per step", origin="/plots/link", axis_x=whole),
            ]
        if self.has_flight:
            tabs.append(rrb.TimeSeriesView(name="Altitude [m]", origin="/plots/altitude", axis_x=whole))
            if self.has_steps:
                tabs.append(rrb.TimeSeriesView(name="Battery reported [%]", origin="/plots/battery_pct", axis_x=whole))
            else:
                tabs.append(rrb.TimeSeriesView(name="Resolution [p]", origin="/plots/resolution_p", axis_x=whole))
                tabs.append(rrb.TimeSeriesView(name="Leader link per step", origin="/plots/link", axis_x=whole))
        battery = rrb.TimeSeriesView(
            name="Battery, usable [Wh]" if self.has_steps else "Battery [%]",
            origin="/plots/battery" if self.has_steps else "/plots/battery_pct",
            plot_legend=rrb.PlotLegend(corner="LeftBottom"),
            axis_x=whole,
        )
        lanes = [
            rrb.StateTimelineView(name=name, origin="/", contents=[f"/{root}/**"], time_view=whole)
            for name, root, wanted in (("Actions", "actions", self.has_steps), ("Flight modes", "modes", True))
            if wanted
        ]
        columns: list[rrb.Container | rrb.View] = [map2d, rrb.Vertical(*middle)]
        if tabs:  # a recording with neither steps nor a flight (a mission stopped before its first step) has no plots
            columns.append(
                rrb.Vertical(
                    battery, rrb.Tabs(*tabs, active_tab=0), rrb.Tabs(*lanes, active_tab=0), row_shares=[1, 1, 1.2]
                )
            )
        return rrb.Blueprint(
            rrb.Horizontal(*columns, column_shares=[5, 3, 4][: len(columns)]),
            # collapsed: the views get the height; following: a finished mission opens on its
            # last moment (full trails and plots), and a live one follows the newest data
            rrb.TimePanel(timeline="sim_time", state="collapsed", play_state="following"),
            collapse_panels=True,
        )

    def log_static(self, rec: rr.RecordingStream) -> None:
        """The map, the 3-D ground, and each UAV's colour and style, once."""
        w, h = float(self.width_m), float(self.height_m)
        rec.log("map/geo", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
        outline = np.array([[0, 0], [w, 0], [w, h], [0, h], [0, 0]])
        rec.log("map/geo/bounds", rr.LineStrips2D([outline], colors=[[60, 60, 60]], radii=ui(1.5)), static=True)
        spacing = 500.0
        grid = [[[x, 0], [x, h]] for x in np.arange(spacing, w, spacing)]
        grid += [[[0, y], [w, y]] for y in np.arange(spacing, h, spacing)]
        if grid:
            rec.log(
                "map/geo/grid",
                rr.LineStrips2D(grid, colors=[[205, 210, 200]], radii=ui(0.75), draw_order=0.5),
                static=True,
            )
        # labels are centred under their point: the extent goes above the map, not at its NE corner
        rec.log(
            "map/geo/corners",
            rr.Points2D(
                np.array([[0, 0], [w / 2, h + 0.05 * h]]),
                labels=["SW (0, 0)", f"{w:g} m x {h:g} m, north up"],
                colors=[[60, 60, 60]],
                radii=[ui(2), ui(0)],
            ),
            static=True,
        )
        rec.log(
            "plots/support_rate", rr.SeriesLines(colors=[20, 20, 20], names="support rate", widths=3.0), static=True
        )
        for kind, c in LINK_COLOURS.items():
            rec.log(f"plots/link/{kind}", rr.SeriesLines(colors=c, names=kind, widths=2.0), static=True)
        if self.has_flight:
            rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
            rec.log("world/scene", rr.Transform3D(scale=[1.0, 1.0, ALT_SCALE]), static=True)
            corners = np.array([[0, 0, 0], [w, 0, 0], [w, h, 0], [0, h, 0]])
            ground = rr.Mesh3D(
                vertex_positions=corners, triangle_indices=[[0, 1, 2], [0, 2, 3]], vertex_colors=[GROUND_3D] * 4
            )
            rec.log("world/scene/ground", ground, static=True)
            rec.log(
                "world/scene/bounds",
                rr.LineStrips3D([np.vstack([corners, corners[:1]])], colors=[[60, 60, 60]]),
                static=True,
            )
        for n, agent in zip(self.names, self.is_agent):
            self._log_uav_style(rec, n, agent)
        if self.has_steps:  # the decision steps' plots: every UAV in one entity, one series each
            agents = [n for n, a in zip(self.names, self.is_agent) if a and n.startswith("uav_")]
            self._log_series_style(rec, "plots/battery", agents)
            self._log_series_style(rec, "plots/users_held", self.step_uavs)
            self._log_series_style(rec, "plots/resolution_p", self.step_uavs)
            coverage = rr.Ellipses2D.from_fields(line_radii=[ui(1.0)], draw_order=10.0)
            rec.log("map/geo/coverage", coverage, static=True)

    @property
    def step_uavs(self) -> list[str]:
        """The UAVs of the decision steps: the MDP's agents and non-agents, in palette order."""
        return [n for n in self.names if VEHICLE.fullmatch(n)]

    def _log_series_style(self, rec: rr.RecordingStream, path: str, names: list[str]) -> None:
        widths = [2.0 if n.startswith("uav_") else 1.5 for n in names]
        rec.log(
            path,
            rr.SeriesLines(colors=[self.colour(n) for n in names], names=[short(n) for n in names], widths=widths),
            static=True,
        )

    def _log_uav_style(self, rec: rr.RecordingStream, n: str, agent: bool) -> None:
        c = self.colour(n)
        marker = ui(9.0 if agent else 7.0)
        label = [short(n)]
        rec.log(
            f"map/geo/uav/{n}",
            rr.Points2D.from_fields(colors=[c], radii=[marker], labels=label, draw_order=50.0, show_labels=True),
            static=True,
        )
        rec.log(
            f"map/geo/trail/{n}",
            rr.LineStrips2D.from_fields(colors=[c], radii=[ui(1.25)], draw_order=20.0),
            static=True,
        )
        if self.has_flight:
            rec.log(
                f"map/geo/waypoint/{n}",
                rr.Boxes2D.from_fields(colors=[c], radii=[ui(1.5)], draw_order=40.0),
                static=True,
            )
            rec.log(
                f"world/scene/uav/{n}",
                rr.Points3D.from_fields(colors=[c], radii=[marker], labels=label, show_labels=True),
                static=True,
            )
            rec.log(f"world/scene/trail/{n}", rr.LineStrips3D.from_fields(colors=[c], radii=[ui(1.0)]), static=True)
            rec.log(f"world/scene/stalk/{n}", rr.LineStrips3D.from_fields(colors=[c], radii=[ui(0.75)]), static=True)
            plots = ["altitude", "battery_pct"] + ([] if self.has_steps else ["resolution_p"])
            for plot in plots:
                width = 2.0 if agent else 1.5
                rec.log(f"plots/{plot}/{n}", rr.SeriesLines(colors=c, names=short(n), widths=width), static=True)
        states = list(MODE_COLOURS)
        rec.log(
            f"modes/{n}", rr.StateConfiguration(values=states, colors=[MODE_COLOURS[s] for s in states]), static=True
        )
        if agent and self.has_steps and n.startswith("uav_"):
            move, camera, out = tuple(int(v) for v in tint(c)), (250, 220, 120), (200, 200, 200)
            rec.log(
                f"actions/{n}",
                rr.StateConfiguration(values=[*ACTION_NAMES, "out"], colors=[*[move] * 8, camera, camera, out]),
                static=True,
            )


# ---------------------------------------------------------------- timelines


def times(rec: rr.RecordingStream, sim_s: float, step: int | None = None, wall_s: float | None = None) -> None:
    """Set the timelines a row belongs to, and only those (times are sticky per stream)."""
    rec.reset_time()
    rec.set_time("sim_time", duration=float(sim_s))
    if step is not None:
        rec.set_time("step", sequence=int(step))
    if wall_s is not None:
        rec.set_time("wall_time", timestamp=float(wall_s))


def indexes(sim_s: np.ndarray, step: np.ndarray | None = None, wall_s: np.ndarray | None = None) -> list:
    cols = [rr.TimeColumn("sim_time", duration=np.asarray(sim_s, dtype=np.float64))]
    if step is not None:
        cols.append(rr.TimeColumn("step", sequence=np.asarray(step, dtype=np.int64)))
    if wall_s is not None:
        cols.append(rr.TimeColumn("wall_time", timestamp=np.asarray(wall_s, dtype=np.float64)))
    return cols


def series(rec: rr.RecordingStream, path: str, values, sim_s, step=None, wall_s=None) -> None:
    """A time series in one call (never one ``rec.log`` per sample); 2-D ``values`` (T, S) are S
    series in one entity."""
    if len(sim_s):
        values = np.asarray(values, dtype=np.float64)
        cols = rr.Scalars.columns(scalars=values.ravel())
        if values.ndim == 2:
            cols = cols.partition(np.full(len(values), values.shape[1]))
        rec.send_columns(path, indexes=indexes(sim_s, step, wall_s), columns=cols)


def log_failure(rec: rr.RecordingStream, layout: Layout, name: str, xy, alt_m: float | None, why: str) -> None:
    """A red X where the UAV failed (and in 3-D), its lane turned FAILED, and an error event; the
    caller has set the time. The label sits south of the X: over the marker it would hide its colour."""
    x, y = float(xy[0]), float(xy[1])
    d = 0.02 * max(layout.width_m, layout.height_m)
    cross = [[[x - d, y - d], [x + d, y + d]], [[x - d, y + d], [x + d, y - d]]]
    rec.log(f"map/geo/failed/{name}", rr.LineStrips2D(cross, colors=[FAILED], radii=ui(2.5), draw_order=45.0))
    rec.log(
        f"map/geo/failed/{name}/label",
        rr.Points2D(
            [[x, y - 2.5 * d]], colors=[FAILED], labels=[f"{short(name)} FAILED"], radii=ui(0.5), show_labels=True
        ),
    )
    if layout.has_flight and alt_m is not None:
        rec.log(f"world/scene/failed/{name}", rr.Points3D([[x, y, alt_m]], colors=[FAILED], radii=ui(6.0)))
    rec.log(f"modes/{name}", rr.StateChange(state="FAILED"))
    rec.log("events/vehicles", rr.TextLog(f"{name}: FAILED: {why}", level="ERROR"))


# ---------------------------------------------------------------- the decision-step layer


@dataclass
class StepRecord:
    """One decision step as it ended (a World of one, flattened), with what the bridge decided."""

    t: int
    wall_s: float
    agent_xy: np.ndarray
    res_idx: np.ndarray
    battery_wh: np.ndarray
    agent_alive: np.ndarray
    non_agent_xy: np.ndarray
    non_agent_alive: np.ndarray
    user_xy: np.ndarray
    holder: np.ndarray
    support_rate: float
    leader: int | None
    actions: np.ndarray | None


def log_steps(rec, layout: Layout, params, steps: list[StepRecord], sim_s: np.ndarray, flight=None) -> None:
    """The decision-step layer at the steps' ends ``sim_s``; UAV positions too when no flight has them."""
    if not steps:
        return
    m, k = params.num_agents, params.num_non_agents
    names = uav_names(m, k)
    t = np.array([s.t for s in steps])
    wall = np.array([s.wall_s for s in steps]) if flight is not None else None
    alive = np.array([np.concatenate([s.agent_alive, s.non_agent_alive]) for s in steps])
    xy = np.array([np.concatenate([s.agent_xy, s.non_agent_xy]) for s in steps])  # (T, U, 2)
    held = np.array([np.bincount(s.holder[s.holder >= 0], minlength=m + k)[: m + k] for s in steps])
    series(rec, "plots/support_rate", [s.support_rate for s in steps], sim_s, t, wall)
    series(rec, "plots/users_held", held, sim_s, t, wall)
    series(rec, "plots/battery", [s.battery_wh for s in steps], sim_s, t, wall)
    resolution = [
        np.concatenate([params.resolutions_p[s.res_idx], np.full(k, params.non_agent_resolution_p)]) for s in steps
    ]
    series(rec, "plots/resolution_p", resolution, sim_s, t, wall)
    flown = {v.name for v in flight.vehicles} if flight is not None else set()
    was_alive = np.vstack([np.ones(m + k, dtype=bool), alive[:-1]])
    leader_before = None
    for j, s in enumerate(steps):
        times(rec, sim_s[j], s.t, None if wall is None else wall[j])
        colours = np.where((s.holder >= 0)[:, None], tint(PALETTE[np.maximum(s.holder, 0) % len(PALETTE)]), UNHELD)
        rec.log("map/geo/users", rr.Points2D(s.user_xy, colors=colours, radii=ui(4.0), draw_order=30.0))
        radius = np.concatenate([params.coverage_radius_m[s.res_idx], np.full(k, params.non_agent_radius_m)])
        on = alive[j]
        rec.log(
            "map/geo/coverage",
            rr.Ellipses2D.from_fields(
                centers=xy[j, on],
                half_sizes=np.repeat(radius[on, None], 2, 1),
                colors=PALETTE[np.flatnonzero(on) % len(PALETTE)],
            ),
        )
        for i, n in enumerate(names):
            if i < m and s.actions is not None:
                state = ACTION_NAMES[int(s.actions[i])] if was_alive[j, i] else "out"
                rec.log(f"actions/{n}", rr.StateChange(state=state))
            if n not in flown and (alive[j, i] or was_alive[j, i]):
                _log_step_position(rec, n, xy[j, i], xy[j - 1, i] if j else None)
            if was_alive[j, i] and not alive[j, i] and i >= m and not _flight_failure(flight, n):
                log_failure(rec, layout, n, xy[j - 1, i] if j else xy[j, i], None, f"non-agent failed at step {s.t}")
        if s.leader != leader_before:
            for i in range(m):
                label = [short(names[i]) + (" (leader)" if i == s.leader else "")]
                rec.log(f"map/geo/uav/{names[i]}", rr.Points2D.from_fields(labels=label))
                if layout.has_flight:
                    rec.log(f"world/scene/uav/{names[i]}", rr.Points3D.from_fields(labels=label))
            leader_before = s.leader
        _log_leader_link(rec, s, flight)


def _flight_failure(flight, name: str) -> bool:
    return flight is not None and any(v.name == name and v.failure is not None for v in flight.vehicles)


def _log_step_position(rec, n: str, xy: np.ndarray, before: np.ndarray | None) -> None:
    rec.log(f"map/geo/uav/{n}", rr.Points2D.from_fields(positions=[xy]))
    if before is not None:
        rec.log(f"map/geo/trail/{n}", rr.LineStrips2D.from_fields(strips=[[before, xy]]))


def _log_leader_link(rec, s: StepRecord, flight) -> None:
    """Arrows from each live member to the leader, coloured by what became of its embedding."""
    if s.leader is None:
        rec.log("map/geo/leader_link", rr.Clear(recursive=False))
        return
    members = [i for i in range(len(s.agent_xy)) if i != s.leader and s.agent_alive[i]]
    vectors = flight.link.vectors if flight is not None and flight.link is not None else {}
    status = [vectors.get((s.t, i), "received") for i in members]
    if not members:
        rec.log("map/geo/leader_link", rr.Clear(recursive=False))
        return
    origins = s.agent_xy[members]
    rec.log(
        "map/geo/leader_link",
        rr.Arrows2D(
            origins=origins,
            vectors=s.agent_xy[s.leader] - origins,
            colors=[LINK_COLOURS[x] for x in status],
            radii=ui(1.0),
            draw_order=45.0,
        ),
    )


def log_events(rec, events: list[tuple[float, int | None, float | None, str]]) -> None:
    """The bridge's events (sim time, step, wall time, text) in the events log."""
    for sim_s, step, wall_s, text in events:
        times(rec, sim_s, step, wall_s)
        rec.log("events", rr.TextLog(text, level=event_level(text)))


# ---------------------------------------------------------------- the flight layer


def step_of(sim_s: np.ndarray, step_end_s: np.ndarray | None, step_s: float) -> np.ndarray | None:
    """The decision step each flight row falls in: t while step t flies (it ends at
    ``step_end_s[t - 1]``), 0 before the first began, the last one after it."""
    if step_end_s is None or not len(step_end_s):
        return None
    sim_s = np.asarray(sim_s, dtype=np.float64)
    step = np.minimum(np.searchsorted(step_end_s, sim_s, side="left") + 1, len(step_end_s))
    return np.where(sim_s <= step_end_s[0] - step_s, 0, step)


def _trail_rows(t_s: np.ndarray) -> np.ndarray:
    """The first fix of every ``TRAIL_EVERY_S``: trail segments join these (every fix when sparser)."""
    bucket = np.floor(t_s / TRAIL_EVERY_S)
    keep = np.ones(len(t_s), dtype=bool)
    keep[1:] = bucket[1:] != bucket[:-1]
    return np.flatnonzero(keep)


def log_flight(rec, layout: Layout, flight, step_end_s: np.ndarray | None = None, step_s: float = 60.0) -> None:
    """Every vehicle's flight at the rate its log holds: track (2-D, 3-D, altitude), commanded
    waypoints beside it, modes and messages, battery, camera resolution, failure; and the
    leader-link traffic per step. Rows carry ``sim_time``, ``wall_time`` and (``step_end_s``
    given) the decision step they fall in."""
    texts = []
    for v in flight.vehicles:
        n = v.name
        idx = indexes(v.t_s, step_of(v.t_s, step_end_s, step_s), v.wall_s)
        xyz = np.column_stack([v.xy_m, v.alt_m]).astype(np.float32)
        rec.send_columns(
            f"map/geo/uav/{n}", indexes=idx, columns=rr.Points2D.columns(positions=v.xy_m.astype(np.float32))
        )
        rec.send_columns(f"world/scene/uav/{n}", indexes=idx, columns=rr.Points3D.columns(positions=xyz))
        rec.send_columns(f"plots/altitude/{n}", indexes=idx, columns=rr.Scalars.columns(scalars=v.alt_m))
        keep = _trail_rows(v.t_s)
        if len(keep) > 1:
            a, b = keep[:-1], keep[1:]
            tidx = indexes(v.t_s[b], step_of(v.t_s[b], step_end_s, step_s), v.wall_s[b])
            flat = np.stack([v.xy_m[a], v.xy_m[b]], axis=1).astype(np.float32)
            rec.send_columns(f"map/geo/trail/{n}", indexes=tidx, columns=rr.LineStrips2D.columns(strips=list(flat)))
            rec.send_columns(
                f"world/scene/trail/{n}",
                indexes=tidx,
                columns=rr.LineStrips3D.columns(strips=list(np.stack([xyz[a], xyz[b]], 1))),
            )
            ground = xyz[b].copy()
            ground[:, 2] = 0.0
            rec.send_columns(
                f"world/scene/stalk/{n}",
                indexes=tidx,
                columns=rr.LineStrips3D.columns(strips=list(np.stack([ground, xyz[b]], 1))),
            )
        series(rec, f"plots/battery_pct/{n}", v.battery_pct, v.battery_t_s, step_of(v.battery_t_s, step_end_s, step_s))
        if not layout.has_steps:
            series(rec, f"plots/resolution_p/{n}", v.resolution_p, v.resolution_t_s)
        if len(v.waypoint_t_s):
            widx = indexes(v.waypoint_t_s, step_of(v.waypoint_t_s, step_end_s, step_s))
            half = np.full((len(v.waypoint_t_s), 2), 0.012 * max(layout.width_m, layout.height_m), dtype=np.float32)
            rec.send_columns(
                f"map/geo/waypoint/{n}", indexes=widx,
                columns=rr.Boxes2D.columns(centers=v.waypoint_xy_m.astype(np.float32), half_sizes=half),
            )  # fmt: skip
        for t, w, mode in v.modes:
            times(rec, t, _one_step(t, step_end_s, step_s), w)
            rec.log(f"modes/{n}", rr.StateChange(state=mode))
        texts += [(t, w, level, f"{n}: {text}") for t, w, level, text in v.texts]
        if v.failure is not None:
            t, why = v.failure
            xy, alt = v.position_at(t)
            times(rec, t, _one_step(t, step_end_s, step_s))
            log_failure(rec, layout, n, xy, alt, why)
    if texts:
        texts.sort()
        tt = np.array([x[0] for x in texts])
        rec.send_columns(
            "events/vehicles",
            indexes=indexes(tt, step_of(tt, step_end_s, step_s), np.array([x[1] for x in texts])),
            columns=rr.TextLog.columns(text=[x[3] for x in texts], level=[x[2] for x in texts]),
        )
    link = flight.link
    if link is not None:
        lidx = indexes(link.t_s, link.step if step_end_s is not None else None)
        for kind in ("sent", "received", "late", "missing"):
            rec.send_columns(
                f"plots/link/{kind}",
                indexes=lidx,
                columns=rr.Scalars.columns(scalars=getattr(link, kind).astype(np.float64)),
            )
    if flight.users_xy is not None and not layout.has_steps:
        rec.log(
            "map/geo/users", rr.Points2D(flight.users_xy, colors=[UNHELD], radii=ui(4.0), draw_order=30.0), static=True
        )


def _one_step(t: float, step_end_s, step_s: float) -> int | None:
    s = step_of(np.array([t]), step_end_s, step_s)
    return None if s is None else int(s[0])
