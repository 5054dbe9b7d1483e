"""The default Rerun blueprint of a replay: a map, the thesis' time series and the event log.

Layout (left to right): the map of each run (side by side for several runs) above the
run's overview pictures (the report's figures, :mod:`auvlog.replay.overview`) and the event
log; the time series on the right in tabs (Steering, Motion, Guidance, Link), one
full-width column per tab so the sim-time axis is labelled every minute. A time series
panel shows up only when some run has data for it (heading scenarios have no guidance
panels, only observer runs have the estimation error, the latency panel needs a realtime
run or measured link latency). With several runs each time series panel overlays the
runs (one colour shade per run) so nominal vs perturbed, or SMC vs observer-SMC, compare
on one plot.

Each panel mirrors a figure of the thesis (chapter 4):

==================  ==================================================  =============
panel key           shows                                               thesis figure
==================  ==================================================  =============
``map``             track, waypoints + watch circles, trajectory by     4-13, 4-17
                    LOS/CTE mode, vehicle arrow, active waypoint,
                    ocean current (m; x = east, y = north up)
``heading``         heading psi and its command (deg)                   4-1, 4-4, 4-14
``sway``            sway velocity v (m/s)                               4-2, 4-14
``yaw_rate``        yaw rate r (deg/s)                                  4-2, 4-14
``rudder_parts``    rudder total = linear (nominal) + switching (deg)   4-3
``rudder``          rudder actual vs commanded, +/- limit (deg)         4-3, 4-19
``sigma``           sliding surface sigma (rad/s)                       4-3, 4-15
``xte``             cross-track error (m)                               4-15, 4-18
``mode``            guidance mode (2 LOS, 3 CTE, 4 DONE)                4-15, 4-18
``waypoint``        index of the active target waypoint                 4-17
``observer``        estimation error psi - psi_hat (deg)                4-12
``internals``       a controller's own values (Command.internals)       -
``latency``         loop / link latency (ms)                            -
``loss``            lost and dropped MAVLink packets (count)            -
``events``          text log of both processes' events                  -
==================  ==================================================  =============
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import rerun as rr
import rerun.blueprint as rrb

__all__ = ["MAP", "TIME_SERIES", "MapBounds", "RunPanels", "build_blueprint", "label_step",
           "max_ticks", "nice_range"]

MAP = "map"
EVENTS = "events"

# The time series tabs. One column of plots per tab, as wide as the right-hand pane: the
# viewer labels a duration axis only every 10 min on a plot narrower than about 600 px
# (one "+0s" tick for a 9 min run in a 2-column grid), every minute on a wider one.
STEERING, MOTION, GUIDANCE, LINK = "Steering", "Motion", "Guidance", "Link"
TABS = (STEERING, MOTION, GUIDANCE, LINK)


@dataclass(frozen=True)
class Series:
    """A time series panel: title (with units and thesis figure) and y range hint."""

    key: str
    title: str
    y_range: tuple[float, float] | None = None
    tab: str = ""


TIME_SERIES: tuple[Series, ...] = (
    Series("heading", "Heading psi vs command [deg] (fig 4-1/4-4/4-14)", tab=STEERING),
    Series("rudder_parts", "Rudder: total = linear + switching [deg] (fig 4-3)", tab=STEERING),
    Series("rudder", "Rudder actual vs commanded, limit [deg] (fig 4-19)", tab=STEERING),
    Series("sigma", "Sliding surface sigma [rad/s] (fig 4-3/4-15)", tab=STEERING),
    Series("sway", "Sway velocity v [m/s] (fig 4-2/4-14)", tab=MOTION),
    Series("yaw_rate", "Yaw rate r [deg/s] (fig 4-2/4-14)", tab=MOTION),
    Series("observer", "Observer error psi - psi_hat [deg] (fig 4-12)", tab=MOTION),
    Series("internals", "Controller internals [the controller's units]", tab=MOTION),
    Series("xte", "Cross-track error [m] (fig 4-15/4-18)", tab=GUIDANCE),
    Series("mode", "Guidance mode 2=LOS 3=CTE 4=DONE (fig 4-15/4-18)", (0.5, 4.5), GUIDANCE),
    Series("waypoint", "Active waypoint index (fig 4-17)", tab=GUIDANCE),
    Series("latency", "Link latency [ms]", tab=LINK),
    Series("loss", "Link loss: lost / dropped packets [count]", tab=LINK),
)


#: The viewer (egui_plot) draws a time series' y grid at powers of ten and labels a step
#: only when its lines are at least about this far apart (px; measured on the
#: screenshots: 21 px unlabelled, 35 px labelled), so a range of 8 steps of 0.1 on a
#: 130 px panel got the label "0" alone (the sigma and cross-track panels of issue 30).
LABEL_PX = 32
#: A tab's plots share about this height (px) in a 1000 px high window (the top bar,
#: the tab bar and the collapsed time panel take the rest).
TAB_PX = 880
#: The data fill the range but for this share of their span each side (a trace on the
#: frame's edge hides under it).
PAD = 0.05


def max_ticks(plots_in_tab: int) -> int:
    """How many steps of the labelled power of ten a panel has room for (4 to 10)."""
    return max(4, min(10, TAB_PX // max(plots_in_tab, 1) // LABEL_PX))


def label_step(lo: float, hi: float, ticks: int) -> float:
    """The power of ten the viewer labels on [lo, hi] given room for ``ticks`` steps: the
    smallest one with at most ``ticks`` steps in the range."""
    return 10.0 ** math.ceil(math.log10((hi - lo) / ticks))


def nice_range(lo: float, hi: float, ticks: int = 6) -> tuple[float, float]:
    """A y range that holds [lo, hi] with :data:`PAD` each side and at least 3 labelled
    ticks: 3 multiples of :func:`label_step` inside it, widened to the nearest missing
    multiples when the data alone hold fewer, with the margin beyond them (the viewer
    labels no line on the edge). E.g. sigma in [-0.6, 0.2] rad/s with room for 6 steps:
    the labelled step is 1, only "0" is inside, so (-1.1, 1.1); with room for 10
    the step is 0.1 and the padded data range stays. Only the view is chosen: the data
    keep their resolution. ``ticks`` >= 4 (:func:`max_ticks`)."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return (-1.0, 1.0)
    lo, hi = min(lo, hi), max(lo, hi)
    span = hi - lo
    if span == 0.0:  # a constant: one step of its own magnitude each side, and the margin
        step = 10.0 ** math.floor(math.log10(abs(lo))) if lo else 1.0
        return (lo - (1 + 2 * PAD) * step, hi + (1 + 2 * PAD) * step)
    lo, hi = lo - PAD * span, hi + PAD * span
    step = label_step(lo, hi, ticks)
    k0, k1 = math.ceil(lo / step), math.floor(hi / step)
    # Fewer than 3 multiples inside means the range is under 3 steps: widened to 3, it
    # stays under 4 <= ticks steps, so the labelled step does not change.
    if k1 - k0 + 1 >= 3:
        return (lo, hi)
    while k1 - k0 + 1 < 3:  # widen to the nearer missing multiple
        if lo - (k0 - 1) * step <= (k1 + 1) * step - hi:
            k0 -= 1
        else:
            k1 += 1
    # The viewer labels no line on the plot's edge (seen in the browser: sigma on (-1, 1)
    # showed "0" alone), so the outer multiples get the margin too: 2.2 steps < 4 <= ticks.
    margin = PAD * (k1 - k0) * step
    return (min(lo, k0 * step - margin), max(hi, k1 * step + margin))


@dataclass(frozen=True)
class MapBounds:
    """Visible map range in view coordinates (x = east m, y = -north m)."""

    x_range: tuple[float, float]
    y_range: tuple[float, float]


@dataclass
class RunPanels:
    """What one run contributes: its entity root and, per panel key, its entity paths."""

    label: str
    root: str
    panels: dict[str, list[str]] = field(default_factory=dict)
    map_bounds: MapBounds | None = None
    y_ranges: dict[str, tuple[float, float]] = field(default_factory=dict)
    """Per time series panel: (min, max) of its finite values, in the panel's units."""
    overviews: dict[str, str] = field(default_factory=dict)
    """Full-rate series path -> the path of its decimated overview (offline replay of a
    long enough run): the panel shows the overview, the full series hidden beside it."""
    pictures: list[str] = field(default_factory=list)
    """Entity paths of the run's overview pictures (:mod:`auvlog.replay.overview`)."""


def _map_view(run: RunPanels, multi: bool) -> rrb.Spatial2DView:
    """Map of one run (figs 4-13, 4-17): north up, east right, equal axes in metres."""
    bounds = None
    if run.map_bounds is not None:
        bounds = rrb.VisualBounds2D(x_range=run.map_bounds.x_range,
                                    y_range=run.map_bounds.y_range)
    what = "Map [m], east right, north up"
    if run.panels.get("mode"):
        what += "; trajectory: orange LOS, blue CTE"
    name = f"{run.label}: {what}" if multi else what
    return rrb.Spatial2DView(origin=f"{run.root}/{MAP}", name=name, visual_bounds=bounds,
                             background=[20, 24, 32])


def _series_view(s: Series, paths: list[str], data: tuple[float, float] | None,
                 ticks: int, overviews: dict[str, str]) -> rrb.TimeSeriesView:
    """A panel's view: the whole run on x; on y the panel's fixed range, else a
    :func:`nice_range` of its data (labelled ticks and the whole trace visible). A series
    with a decimated overview shows the overview; its full-rate entity is in the view,
    hidden (the eye icon in the blueprint panel shows it, e.g. to zoom in on samples)."""
    rng = s.y_range or (nice_range(*data, ticks) if data is not None else None)
    hidden = [p for p in paths if p in overviews]
    contents = [overviews.get(p, p) for p in paths] + hidden
    axis = rrb.ScalarAxis(range=rng) if rng else None
    whole_run = rrb.TimeAxis(
        view_range=rr.TimeRange(start=rrb.TimeRangeBoundary.infinite(),
                                end=rrb.TimeRangeBoundary.infinite()),
        link="Independent",
    )
    return rrb.TimeSeriesView(
        origin="/", contents=contents, name=s.title, axis_x=whole_run, axis_y=axis,
        plot_legend=rrb.PlotLegend(corner="RightBottom", visible=True),
        overrides={p: rrb.EntityBehavior(visible=False) for p in hidden} or None,
    )


def panel_keys(runs: Sequence[RunPanels]) -> list[str]:
    """Time series panel keys shown for these runs, in layout order."""
    have = {k for r in runs for k, v in r.panels.items() if v}
    return [s.key for s in TIME_SERIES if s.key in have]


def _data_range(runs: Sequence[RunPanels], key: str) -> tuple[float, float] | None:
    got = [r.y_ranges[key] for r in runs if key in r.y_ranges]
    return (min(g[0] for g in got), max(g[1] for g in got)) if got else None


def _tabs(runs: Sequence[RunPanels]) -> rrb.Tabs:
    """The time series, one tab per group that has data, one full-width column each."""
    keys = panel_keys(runs)
    overviews = {k: v for r in runs for k, v in r.overviews.items()}
    tabs = []
    for tab in TABS:
        shown = [s for s in TIME_SERIES if s.tab == tab and s.key in keys]
        views = [_series_view(s, [p for r in runs for p in r.panels.get(s.key, [])],
                              _data_range(runs, s.key), max_ticks(len(shown)), overviews)
                 for s in shown]
        if views:
            tabs.append(rrb.Vertical(*views, name=tab))
    return rrb.Tabs(*tabs, active_tab=0)


def build_blueprint(runs: Sequence[RunPanels]) -> rrb.Blueprint:
    """The default blueprint for one run, or several side by side."""
    multi = len(runs) > 1
    maps = [_map_view(r, multi) for r in runs if r.panels.get(MAP)]
    series = panel_keys(runs)
    event_paths = [f"{r.root}/{EVENTS}/**" for r in runs if r.panels.get(EVENTS)]
    left: list[rrb.Container | rrb.View] = []
    if maps:
        left.append(maps[0] if len(maps) == 1 else rrb.Horizontal(*maps))
    # the report's figures as pictures: drawn with the map, long before the series views
    # under software rendering (docs/replay.md)
    pictures = [rrb.Spatial2DView(origin=p, name=f"{r.label}: {p.rsplit('/', 1)[1]} (picture)"
                                  if multi else f"Overview: {p.rsplit('/', 1)[1]} (picture)")
                for r in runs for p in r.pictures]
    if pictures:
        left.append(rrb.Horizontal(*pictures))
    if event_paths:
        left.append(rrb.TextLogView(origin="/", contents=event_paths, name="Events"))
    columns: list[rrb.Container | rrb.View] = []
    if left:
        shares = {1: [1.0], 2: [3.0, 1.0], 3: [3.0, 1.5, 1.0]}[len(left)]
        columns.append(rrb.Vertical(*left, row_shares=shares))
    if series:
        columns.append(_tabs(runs))
    if not columns:  # nothing known: let the viewer pick
        return rrb.Blueprint(auto_layout=True, auto_views=True)
    shares = [2.0, 3.0] if len(columns) == 2 else [1.0]
    if multi and len(maps) > 1 and len(columns) == 2:
        shares = [1.0 * len(maps), 3.0]
    return rrb.Blueprint(
        rrb.Horizontal(*columns, column_shares=shares),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline="sim_time", play_state="paused"),
        auto_layout=False, auto_views=False,
    )
