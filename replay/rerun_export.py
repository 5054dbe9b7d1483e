"""Replay finished (or crashed) SIL runs to Rerun: an ``.rrd`` file and/or a live viewer.

Both MCAP files of a run are read with :func:`auvlog.mcaplog.read_run` and lined up on sim
time (the ``t_sim_s`` index; both files share ``run_epoch_ns``). Every series goes to Rerun
through one ``send_columns`` call per entity (never a loop of ``rr.log`` per sample); the
static map furniture (track lines, waypoints, watch circles, trajectory, current) is logged
once as static data. A default blueprint (see :mod:`replay.blueprint`) comes with the data.

Timelines: ``sim_time`` (duration, s since the run's start; all runs of a comparison share
it) and ``wall_time`` (timestamp, from each message's ``wall_time_ns``; the wall clock of
the events for the event log).

Entity tree: every run lives under ``/runs/<label>/`` (label: the run folder's name, made
unique), so several runs go side by side in one recording. See ``docs/replay.md``.

Map frame: the data are NED (x north, y east). Rerun's 2D views have +x right and +y down,
so a map point is ``(east, -north)``: north is up, east is right, 1 unit = 1 m.

Angles stay in radians in the data; they are converted to degrees here, at the plotting
edge only (entities whose name ends in ``_deg``).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
import time
import uuid
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import pandas as pd
import rerun as rr

from auvlog.mcaplog import McapReadWarning, RunData, read_run
from replay.blueprint import MAP, MapBounds, RunPanels, build_blueprint

__all__ = [
    "APP_ID",
    "SIM_TIME",
    "WALL_TIME",
    "ReplayResult",
    "ReplayRun",
    "load_run",
    "replay",
    "run_labels",
    "write_rrd",
]

APP_ID = "auvlog_replay"
SIM_TIME = "sim_time"
"""Main timeline: sim time since the run's start (Rerun duration, s)."""
WALL_TIME = "wall_time"
"""Second timeline: the wall clock of each sample (Rerun timestamp, from wall_time_ns)."""

DEFAULT_RRD_NAME = "replay.rrd"
COMPARE_RRD_NAME = "replay-compare.rrd"

RGB = tuple[int, int, int]

# Guidance modes (auvlog.Guidance.Mode): colours of the trajectory on the map.
MODE_COLORS: dict[int, RGB] = {
    0: (150, 150, 150), 1: (44, 200, 90), 2: (255, 140, 20), 3: (40, 170, 255),
    4: (170, 170, 170),
}
HEADING_TRAJ_COLOR: RGB = (40, 170, 255)

# foxglove.Log.Level -> Rerun TextLogLevel.
LOG_LEVELS = {0: "INFO", 1: "DEBUG", 2: "INFO", 3: "WARN", 4: "ERROR", 5: "CRITICAL"}


# --------------------------------------------------------------------------------------
# runs


@dataclass
class ReplayRun:
    """One run folder read for replay: both MCAP files plus what the manifest says.

    ``data`` is None for a run followed live (:mod:`replay.live`): its rows come poll by
    poll, and ``notes`` holds the follower's warnings."""

    path: Path
    label: str
    data: RunData | None
    manifest: dict[str, Any]
    live: bool = False
    notes: list[str] = field(default_factory=list)

    @property
    def scenario(self) -> dict[str, Any]:
        """The resolved scenario content stored in the manifest ({} when unknown)."""
        sc = self.manifest.get("scenario")
        return sc if isinstance(sc, dict) else {}

    @property
    def warnings(self) -> list[str]:
        """Recovery notes of the reader (truncated file, undecodable messages)."""
        return self.data.warnings if self.data is not None else self.notes

    def topic(self, name: str) -> pd.DataFrame | None:
        """The topic's DataFrame, or None when absent or empty."""
        df = self.data.topics.get(name) if self.data is not None else None
        return df if df is not None and len(df) else None

    def waypoints(self, mission: pd.DataFrame | None = None) -> np.ndarray | None:
        """Mission waypoints as an (N, 3) array [x_m north, y_m east, watch_radius_m]: from
        the manifest's scenario, else the last ``/controller/mission`` message (of
        ``mission`` when given, else of the run's data)."""
        wps = self.scenario.get("mission", {}).get("waypoints") if self.scenario else None
        if wps:
            try:
                arr = np.asarray(wps, dtype=np.float64).reshape(-1, 3)
                if len(arr):
                    return arr
            except (TypeError, ValueError):
                pass
        if mission is None or not len(mission):
            mission = self.topic("/controller/mission")
        if mission is not None:
            rows = mission["waypoints"].iloc[-1]
            try:
                arr = np.array([[w["x_m"], w["y_m"], w.get("watch_radius_m", 0.0)]
                                for w in rows], dtype=np.float64).reshape(-1, 3)
                return arr if len(arr) else None
            except (TypeError, KeyError, ValueError):
                return None
        return None

    def rudder_limit_rad(self) -> float | None:
        """The actuator's rudder limit (rad), None without saturation or when unknown."""
        if not self.scenario:
            return None
        act = self.scenario.get("actuator", {}) or {}
        if not act.get("saturation", True):
            return None
        if "rudder_limit_deg" in act:
            try:
                return math.radians(float(act["rudder_limit_deg"]))
            except (TypeError, ValueError):
                return None
        from sim.model import DEFAULT_RUDDER_LIMIT_RAD

        return DEFAULT_RUDDER_LIMIT_RAD

    def current_ne_mps(self) -> tuple[float, float] | None:
        """The ocean current (north, east) in m/s from the scenario, None when absent/zero."""
        env = self.scenario.get("environment", {}) or {}
        try:
            cn = float(env.get("current_north_mps", 0.0))
            ce = float(env.get("current_east_mps", 0.0))
        except (TypeError, ValueError):
            return None
        return (cn, ce) if math.hypot(cn, ce) > 0 else None


def _manifest(run_dir: Path, data: RunData) -> dict[str, Any]:
    """manifest.json, else the ``auvlog.manifest`` metadata record of the MCAP files."""
    p = run_dir / "manifest.json"
    try:
        m = json.loads(p.read_text())
        if isinstance(m, dict):
            return m
    except (OSError, ValueError):
        pass
    rec = data.plant.metadata.get("auvlog.manifest") or data.controller.metadata.get(
        "auvlog.manifest") or {}
    out: dict[str, Any] = {}
    for k, v in rec.items():
        try:
            out[k] = json.loads(v)
        except ValueError:
            out[k] = v
    return out


def _safe_part(text: str) -> str:
    s = "".join(c if c.isalnum() or c in "-_." else "_" for c in text).strip("._")
    return s or "run"


def run_labels(paths: Sequence[Path], scenario_names: Sequence[str | None] = ()) -> list[str]:
    """Unique entity-path-safe labels: the folder names; on a clash the scenario names
    (when those are unique), else the folder name with ``_2``, ``_3``... appended."""
    base = [_safe_part(p.resolve().name) for p in paths]
    if len(set(base)) == len(base):
        return base
    names = [_safe_part(n) if n else b for n, b in
             zip(list(scenario_names) + [None] * len(paths), base, strict=False)]
    if len(set(names)) == len(names):
        return names
    out: list[str] = []
    for b in base:
        lab, k = b, 2
        while lab in out:
            lab, k = f"{b}_{k}", k + 1
        out.append(lab)
    return out


def load_run(run_dir: str | os.PathLike[str], label: str | None = None) -> ReplayRun:
    """Read a run folder for replay.

    Raises what :func:`auvlog.mcaplog.read_run` raises: ``RunFileMissingError`` (missing
    folder or file), ``McapFormatError`` (empty or not MCAP). A truncated file is read up to
    the break; the notes are in :attr:`ReplayRun.warnings` (the ``McapReadWarning``\\ s are
    not re-issued).
    """
    path = Path(run_dir)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", McapReadWarning)
        data = read_run(path)
    return ReplayRun(path, label or _safe_part(path.resolve().name), data, _manifest(path, data))


LONG_REPLAY_BYTES = 48 * 2**20
"""Total MCAP size from which :func:`replay` shows progress by default (``progress=None``)."""


def check_run_folder(run_dir: str | os.PathLike[str]) -> int:
    """Cheap checks before any reading: the folder and both files exist, are non-empty and
    start with the MCAP magic. Returns the files' total size (bytes).

    Raises ``RunFileMissingError`` / ``McapFormatError`` (one-line messages), so a bad run
    among several fails before anything is printed or written.
    """
    from auvlog.mcaplog import MAGIC, RUN_FILES, McapFormatError, RunFileMissingError

    run = Path(run_dir)
    if not run.is_dir():
        raise RunFileMissingError(f"{run}: no such run folder")
    total = 0
    for name in RUN_FILES:
        f = run / name
        if not f.is_file():
            raise RunFileMissingError(f"{run}: run folder lacks {name}")
        with f.open("rb") as fh:
            head = fh.read(len(MAGIC))
        if not head:
            raise McapFormatError(f"{f}: empty file, not MCAP")
        if head != MAGIC:
            raise McapFormatError(f"{f}: not an MCAP file (no MCAP magic)")
        total += f.stat().st_size
    return total


def _load_runs(run_dirs: Sequence[str | os.PathLike[str]],
               prog: Callable[[str], None] | None = None) -> list[ReplayRun]:
    runs = []
    for k, p in enumerate(run_dirs, 1):
        if prog is not None:
            prog(f"reading run {k}/{len(run_dirs)}: {p}")
        runs.append(load_run(p))
    labels = run_labels([r.path for r in runs],
                        [r.manifest.get("scenario_name") for r in runs])
    for r, lab in zip(runs, labels, strict=True):
        r.label = lab
    return runs


# --------------------------------------------------------------------------------------
# building the batches (pure: numpy -> Rerun column batches)


def _t(df: pd.DataFrame) -> np.ndarray:
    return df.index.to_numpy(dtype=np.float64)


def _wall(df: pd.DataFrame, col: str = "wall_time_ns") -> np.ndarray | None:
    if col not in df:
        return None
    w = df[col].to_numpy()
    if w.dtype.kind not in "iu":
        return None
    return w.astype(np.int64).astype("datetime64[ns]")


def _wrap(a: np.ndarray) -> np.ndarray:
    """Wrap angles (rad) to [-pi, pi)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


@dataclass
class Batch:
    """What one entity gets: static archetypes logged once, then (optionally) one
    ``send_columns`` call with its time columns."""

    path: str
    static: list[Any] = field(default_factory=list)
    indexes: list[Any] | None = None
    columns: Any = None
    rows: int = 0

    def send(self, rec: rr.RecordingStream) -> None:
        for arch in self.static:
            rec.log(self.path, arch, static=True)
        if self.columns is not None and self.rows:
            rec.send_columns(self.path, indexes=self.indexes or [], columns=self.columns)


def _shade(rgb: RGB, run_index: int) -> RGB:
    """The colour of a series for the run_index-th run of a comparison (0: unchanged)."""
    if run_index == 0:
        return rgb
    f = (0.45, 0.55, 0.7, 0.3)[(run_index - 1) % 4]
    if run_index % 2:  # darker
        return tuple(int(c * (1 - f)) for c in rgb)  # type: ignore[return-value]
    return tuple(int(c + (255 - c) * f) for c in rgb)  # type: ignore[return-value]


Topics = Mapping[str, pd.DataFrame]


def _rows(topics: Topics, name: str) -> pd.DataFrame | None:
    df = topics.get(name)
    return df if df is not None and len(df) else None


def _cat(parts: list[np.ndarray]) -> np.ndarray:
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


class _Pending:
    """Rows of one series held back until they can be sent (time, values, wall clock)."""

    def __init__(self) -> None:
        self.t: list[np.ndarray] = []
        self.v: list[np.ndarray] = []
        self.w: list[np.ndarray | None] = []

    def add(self, t: np.ndarray, v: np.ndarray, w: np.ndarray | None) -> None:
        self.t.append(np.asarray(t, dtype=np.float64))
        self.v.append(np.asarray(v))
        self.w.append(w)

    def __len__(self) -> int:
        return sum(len(t) for t in self.t)

    def take(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        t, v = _cat(self.t), _cat(self.v)
        w = None if any(x is None for x in self.w) else _cat(self.w)  # type: ignore[arg-type]
        self.t, self.v, self.w = [], [], []
        return t, v, w


class _RunBuilder:
    """Turns one run into batches and the panel map for the blueprint.

    Incremental: :meth:`feed` takes the rows that are new since the previous call (topic ->
    DataFrame, as :class:`auvlog.mcaplog.McapTail` returns them) and appends the batches
    that send them to :attr:`batches`; ``final=True`` marks the last call. The offline
    replay makes one call with the whole run (:meth:`build`), the live follower one per
    poll; both use the same per-channel code and entity paths, and the same number of rows
    per entity. What needs the whole run is handled by state kept here: psi is unwrapped
    across calls; the commanded heading waits for the plant state around it; the step
    series (mode, waypoint) send their last sample at the end; the rudder limit lines get
    their end point at the end; the guidance sigma and the link-stats latency are held
    back until it is known whether they are shown. Decided from the first data and not
    revised: the map bounds and the vehicle arrow's length (the live map is sized by the
    waypoints and the first trajectory points).
    """

    def __init__(self, run: ReplayRun, root: str, run_index: int, multi: bool) -> None:
        self.run, self.root, self.i, self.multi = run, root, run_index, multi
        self.batches: list[Batch] = []
        self.panels: dict[str, list[str]] = {}
        self.counts: dict[str, int] = {}
        self.map_bounds: MapBounds | None = None
        self._styled: set[str] = set()
        # map
        self._map_ready = False
        self._wps: np.ndarray | None = None
        self._wps_logged = False
        self._extent = 10.0
        self._traj_t: list[np.ndarray] = []
        self._traj_xy: list[np.ndarray] = []
        self._gui_t: list[np.ndarray] = []
        self._gui_mode: list[np.ndarray] = []
        self._last_active: int | None = None
        # heading
        self._psi_last: tuple[float, float, float] | None = None  # t, raw psi, unwrapped
        self._ref_t = np.empty(0)  # plant state (t, unwrapped psi) the commands still need
        self._ref_u = np.empty(0)
        self._cmd_pending = _Pending()
        # rudder limit
        self._t_first: float | None = None
        self._t_last: float | None = None
        self._limit_started = False
        # guidance sigma: undecided until it differs from the command's, or the end
        self._gsig_shown = False
        self._gsig_pending = _Pending()
        self._csig: list[np.ndarray] = []
        self._gsig: list[np.ndarray] = []
        self._sig_checked = 0
        self._sig_n = [0, 0]  # command rows, guidance rows seen
        # step series: last value and last row (t, value, wall, sent)
        self._step_last: dict[str, tuple[float, float, Any, bool]] = {}
        # link latency
        self._have_loop_latency = False
        self._link_last_on: dict[str, bool] = {}
        self._link_last_pending: dict[str, _Pending] = {}

    # --- helpers -----------------------------------------------------------------------

    def _name(self, name: str) -> str:
        return f"{self.run.label}: {name}" if self.multi else name

    def _time_cols(self, t: np.ndarray, wall: np.ndarray | None) -> list[Any]:
        cols = [rr.TimeColumn(SIM_TIME, duration=np.asarray(t, dtype=np.float64))]
        if wall is not None:
            cols.append(rr.TimeColumn(WALL_TIME, timestamp=wall))
        return cols

    def _styles(self, path: str, static: Iterable[Any]) -> list[Any]:
        """The entity's static style archetypes, only the first time."""
        if path in self._styled:
            return []
        self._styled.add(path)
        return list(static)

    def _register(self, panel: str, path: str, rows: int) -> None:
        paths = self.panels.setdefault(panel, [])
        if path not in paths:
            paths.append(path)
        self.counts[path] = self.counts.get(path, 0) + rows

    def series(self, panel: str, leaf: str, name: str, color: RGB, t: np.ndarray,
               values: np.ndarray, wall: np.ndarray | None = None, *, step: bool = False,
               width: float = 1.5) -> None:
        """One scalar time series: ``<root>/<panel>/<leaf>``, one sample per row."""
        path = f"{self.root}/{panel}/{leaf}"
        values = np.asarray(values, dtype=np.float64)
        if not len(values):
            return
        style = rr.SeriesLines(colors=[_shade(color, self.i)], names=[self._name(name)],
                               widths=[width],
                               interpolation_mode="StepAfter" if step else None)
        self.batches.append(Batch(path, self._styles(path, [style]), self._time_cols(t, wall),
                                  rr.Scalars.columns(scalars=values), len(values)))
        self._register(panel, path, len(values))

    def static(self, leaf: str, *archetypes: Any) -> None:
        """Static map furniture (logging it again replaces it)."""
        path = f"{self.root}/{MAP}/{leaf}"
        self.batches.append(Batch(path, list(archetypes)))
        self._register(MAP, path, 0)

    def columns(self, panel: str, leaf: str, t: np.ndarray, wall: np.ndarray | None,
                columns: Any, rows: int, static: Iterable[Any] = ()) -> None:
        if not rows:
            return
        path = f"{self.root}/{panel}/{leaf}"
        self.batches.append(Batch(path, self._styles(path, static), self._time_cols(t, wall),
                                  columns, rows))
        self._register(panel, path, rows)

    def take(self) -> list[Batch]:
        """The batches made since the last call (and forget them)."""
        out, self.batches = self.batches, []
        return out

    def run_panels(self) -> RunPanels:
        """What the blueprint needs of this run so far."""
        return RunPanels(label=self.run.label, root=self.root,
                         panels={k: list(v) for k, v in self.panels.items()},
                         map_bounds=self.map_bounds)

    # --- the panels --------------------------------------------------------------------

    def build(self) -> RunPanels:
        """The whole (finished) run in one go: the offline replay."""
        self.feed(self.run.data.topics if self.run.data is not None else {}, final=True)
        return self.run_panels()

    def feed(self, topics: Topics, *, final: bool = False) -> None:
        """Add the rows that are new since the last call; ``final``: no more will come."""
        state = _rows(topics, "/plant/state")
        cmd = _rows(topics, "/controller/command")
        gui = _rows(topics, "/controller/guidance")
        self._map(state, gui, _rows(topics, "/controller/mission"))
        self._heading(state, cmd, final)
        self._states(state)
        self._rudder(state, cmd, final)
        self._guidance(gui, cmd, final)
        self._observer(_rows(topics, "/controller/estimate"))
        self._link(topics, final)
        self._events(topics, final)

    def _map(self, state: pd.DataFrame | None, gui: pd.DataFrame | None,
             mission: pd.DataFrame | None) -> None:
        """Map (figs 4-13, 4-17): view x = east, view y = -north (north up)."""
        run = self.run
        if self._wps is None:
            self._wps = run.waypoints(mission)
        wps = self._wps
        xy = None
        if state is not None:
            n, e = state["x_m"].to_numpy(), state["y_m"].to_numpy()
            xy = np.column_stack([e, -n])
            self._traj_t.append(_t(state))
            self._traj_xy.append(xy)
        if gui is not None:
            self._gui_t.append(_t(gui))
            self._gui_mode.append(gui["mode"].to_numpy())
        if wps is not None and not self._wps_logged:
            self._wps_logged = True
            self._furniture(wps)
        if state is not None or (gui is not None and self._traj_t):
            self._trajectory()
        if not self._map_ready:
            pts = [a for a in ([] if wps is None else [np.column_stack([wps[:, 1], -wps[:, 0]])])]
            if xy is not None:
                pts.append(xy)
            if not pts:
                return
            allxy = np.concatenate(pts)
            allxy = allxy[np.isfinite(allxy).all(axis=1)]
            if not len(allxy):
                return
            self._map_ready = True
            lo, hi = allxy.min(axis=0), allxy.max(axis=0)
            self._extent = extent = max(float(max(hi - lo).max()), 10.0)
            cur = run.current_ne_mps()
            # (vehicle and active waypoint go first, below; the current arrow after them)
            self._map_rows(state, gui)
            if cur is not None:
                spd = math.hypot(*cur)
                scale = 0.15 * extent / spd
                origin = np.array([lo[0] + 0.08 * extent, lo[1] + 0.08 * extent])
                vec = np.array([cur[1], -cur[0]]) * scale
                to_deg = math.degrees(math.atan2(cur[1], cur[0])) % 360
                self.static("current", rr.Arrows2D(
                    origins=[origin], vectors=[vec], colors=[(0, 220, 220)], radii=[0.6],
                    labels=[f"current {spd:.2f} m/s towards {to_deg:.0f} deg"],
                    show_labels=True, draw_order=[25.0]))
            margin = 0.06 * extent
            self.map_bounds = MapBounds(x_range=(float(lo[0] - margin), float(hi[0] + margin)),
                                        y_range=(float(lo[1] - margin), float(hi[1] + margin)))
            return
        self._map_rows(state, gui)

    def _map_rows(self, state: pd.DataFrame | None, gui: pd.DataFrame | None) -> None:
        if state is not None:
            self._vehicle(state, self._extent)
        if gui is not None and self._wps is not None:
            self._active_waypoint(gui, self._wps)

    def _furniture(self, wps: np.ndarray) -> None:
        """Track lines, watch circles and labelled waypoints (static)."""
        e, n, rad = wps[:, 1], wps[:, 0], wps[:, 2]
        xy = np.column_stack([e, -n])
        self.static("track", rr.LineStrips2D([xy], colors=[(160, 160, 160)], radii=[0.4],
                                              draw_order=[10.0]))
        ang = np.linspace(0, 2 * np.pi, 49)
        circles = [np.column_stack([x + r * np.cos(ang), y + r * np.sin(ang)])
                   for (x, y), r in zip(xy, rad, strict=True) if r > 0]
        if circles:
            self.static("watch_circles", rr.LineStrips2D(
                circles, colors=[(255, 215, 0, 200)], radii=[0.25], draw_order=[11.0]))
        self.static("waypoints", rr.Points2D(
            xy, labels=[str(k) for k in range(len(xy))], colors=[(255, 215, 0)],
            radii=[1.2], show_labels=True, draw_order=[20.0]))

    def _trajectory(self) -> None:
        """The trajectory so far, one strip per stretch of constant guidance mode (fig 4-17);
        static, so each call replaces the previous one."""
        t, xy = _cat(self._traj_t), _cat(self._traj_xy)
        self._traj_t, self._traj_xy = [t], [xy]
        if not self._gui_t:
            self.static("trajectory", rr.LineStrips2D(
                [xy], colors=[HEADING_TRAJ_COLOR], radii=[0.35], draw_order=[30.0]))
            return
        gt, gm = _cat(self._gui_t), _cat(self._gui_mode)
        self._gui_t, self._gui_mode = [gt], [gm]
        k = np.clip(np.searchsorted(gt, t, side="right") - 1, 0, len(gt) - 1)
        mode = gm[k]
        cuts = np.flatnonzero(np.diff(mode)) + 1
        starts = np.concatenate([[0], cuts])
        ends = np.concatenate([cuts + 1, [len(xy)]])  # share the boundary point
        strips, colors = [], []
        for s, e in zip(starts, ends, strict=True):
            strips.append(xy[s:min(e, len(xy))])
            colors.append(MODE_COLORS.get(int(mode[s]), MODE_COLORS[0]))
        self.static("trajectory", rr.LineStrips2D(strips, colors=colors, radii=[0.35],
                                                  draw_order=[30.0]))

    def _vehicle(self, state: pd.DataFrame, extent: float) -> None:
        """The vehicle as an arrow along its heading, over time (length not to scale)."""
        n, e, psi = (state[c].to_numpy() for c in ("x_m", "y_m", "psi_rad"))
        length = max(3.0, 0.04 * extent)
        origins = np.column_stack([e, -n])
        vectors = np.column_stack([np.sin(psi), -np.cos(psi)]) * length
        cols = rr.Arrows2D.columns(origins=origins, vectors=vectors)
        style = rr.Arrows2D.from_fields(colors=[(255, 70, 70)], radii=[0.12 * length],
                                        draw_order=[40.0])
        self.columns(MAP, "vehicle", _t(state), _wall(state), cols, len(state), [style])

    def _active_waypoint(self, gui: pd.DataFrame, wps: np.ndarray) -> None:
        """The active target waypoint, sent when it changes (fig 4-17)."""
        idx = gui["wp_index"].to_numpy().astype(np.int64)
        prev = self._last_active
        keep = np.concatenate([[prev is None or idx[0] != prev], idx[1:] != idx[:-1]])
        self._last_active = int(idx[-1])
        t, k = _t(gui)[keep], idx[keep]
        if not len(t):
            return
        k = np.clip(k, 0, len(wps) - 1)
        pos = np.column_stack([wps[k, 1], -wps[k, 0]])
        wall = _wall(gui)
        cols = rr.Points2D.columns(positions=pos, labels=[f"WP {j}" for j in k])
        style = rr.Points2D.from_fields(colors=[(255, 0, 255)], radii=[2.5], show_labels=True,
                                        draw_order=[35.0])
        self.columns(MAP, "active_waypoint", t, None if wall is None else wall[keep], cols,
                     len(t), [style])

    def _heading(self, state: pd.DataFrame | None, cmd: pd.DataFrame | None,
                 final: bool) -> None:
        """Heading vs commanded heading, deg (figs 4-1, 4-4, 4-14). Both continuous: psi is
        unwrapped and the command is drawn as psi + wrap(psi_ref - psi). A command waits
        until the plant state at its time has been seen (or the end)."""
        if state is not None:
            ts = _t(state)
            raw = state["psi_rad"].to_numpy()
            if self._psi_last is None:
                psi_u = np.unwrap(raw)
                self._ref_t, self._ref_u = ts, psi_u
            else:
                _lt, lraw, lu = self._psi_last
                psi_u = np.unwrap(np.concatenate([[lraw], raw]))[1:] + (lu - lraw)
                self._ref_t = np.concatenate([self._ref_t, ts])
                self._ref_u = np.concatenate([self._ref_u, psi_u])
            self._psi_last = (float(ts[-1]), float(raw[-1]), float(psi_u[-1]))
            self.series("heading", "psi_deg", "psi", (31, 119, 255), ts, np.degrees(psi_u),
                        _wall(state), width=2.0)
        if cmd is not None:
            self._cmd_pending.add(_t(cmd), cmd["psi_ref_rad"].to_numpy(), _wall(cmd))
        if not len(self._cmd_pending) or (self._psi_last is None and not final):
            return
        tc, ref, wall = self._cmd_pending.take()
        if not final and self._psi_last is not None:
            ready = tc <= self._psi_last[0]
            if not ready.all():
                self._cmd_pending.add(tc[~ready], ref[~ready],
                                      None if wall is None else wall[~ready])
                tc, ref = tc[ready], ref[ready]
                wall = None if wall is None else wall[ready]
        if not len(tc):
            return
        if len(self._ref_u):
            near = np.interp(tc, self._ref_t, self._ref_u)
            ref = near + _wrap(ref - near)
            # Later commands come after tc[-1]: keep the state from just before it on.
            k = max(int(np.searchsorted(self._ref_t, tc[-1], side="right")) - 1, 0)
            self._ref_t, self._ref_u = self._ref_t[k:], self._ref_u[k:]
        self.series("heading", "psi_cmd_deg", "psi command", (255, 127, 14), tc,
                    np.degrees(ref), wall)

    def _states(self, state: pd.DataFrame | None) -> None:
        """Sway velocity v (m/s) and yaw rate r (deg/s) (figs 4-2, 4-14)."""
        if state is None:
            return
        t, w = _t(state), _wall(state)
        self.series("sway", "v_mps", "v", (44, 200, 90), t, state["v_mps"].to_numpy(), w)
        self.series("yaw_rate", "r_degps", "r", (214, 39, 40), t,
                    np.degrees(state["r_radps"].to_numpy()), w)

    def _rudder(self, state: pd.DataFrame | None, cmd: pd.DataFrame | None,
                final: bool) -> None:
        """Rudder parts (fig 4-3) and rudder actual vs commanded with the limit, deg. The
        limit lines run from the first to the last sample (the end point comes at the
        end)."""
        if cmd is not None:
            t, w = _t(cmd), _wall(cmd)
            for leaf, name, col, rgb in (
                ("total_deg", "total", "total_rad", (230, 230, 230)),
                ("nominal_deg", "linear (nominal)", "nominal_rad", (31, 119, 255)),
                ("switching_deg", "switching", "switching_rad", (255, 127, 14)),
            ):
                self.series("rudder_parts", leaf, name, rgb, t, np.degrees(cmd[col].to_numpy()),
                            w)
            self.series("rudder", "commanded_deg", "commanded (SMC total)", (255, 127, 14), t,
                        np.degrees(cmd["total_rad"].to_numpy()), w)
        if state is not None:
            self.series("rudder", "actual_deg", "actual", (31, 119, 255), _t(state),
                        np.degrees(state["rudder_rad"].to_numpy()), _wall(state), width=2.0)
        lim = self.run.rudder_limit_rad()
        spans = [_t(d) for d in (state, cmd) if d is not None]
        if lim is None:
            return
        if spans:
            t0 = min(float(s[0]) for s in spans)
            t1 = max(float(s[-1]) for s in spans)
            self._t_first = t0 if self._t_first is None else self._t_first
            self._t_last = t1 if self._t_last is None else max(self._t_last, t1)
        te: list[float] = []
        if not self._limit_started and self._t_first is not None:
            self._limit_started = True
            te.append(self._t_first)
        if final and self._t_last is not None:
            te.append(self._t_last)
        if te:
            for leaf, sign in (("limit_pos_deg", 1.0), ("limit_neg_deg", -1.0)):
                self.series("rudder", leaf, f"limit {sign * math.degrees(lim):+.1f}",
                            (214, 39, 40), np.array(te), np.full(len(te), sign * math.degrees(lim)),
                            width=1.0)

    def _guidance(self, gui: pd.DataFrame | None, cmd: pd.DataFrame | None,
                  final: bool) -> None:
        """Cross-track error (m), sigma (rad/s), LOS/CTE mode and waypoint index
        (figs 4-15, 4-18)."""
        if cmd is not None:
            self.series("sigma", "heading_sigma", "sigma (heading SMC)", (23, 190, 207),
                        _t(cmd), cmd["sigma"].to_numpy(), _wall(cmd))
        self._guidance_sigma(gui, cmd, final)
        if gui is not None:
            t, w = _t(gui), _wall(gui)
            self.series("xte", "xte_m", "cross-track error", (170, 110, 230), t,
                        gui["xte_m"].to_numpy(), w)
        for panel, name, col, rgb in (("mode", "mode (2 LOS, 3 CTE, 4 DONE)", "mode",
                                       (255, 140, 20)),
                                      ("waypoint", "active waypoint", "wp_index",
                                       (174, 199, 232))):
            self._step_changes(gui, panel, name, col, rgb, final)

    def _guidance_sigma(self, gui: pd.DataFrame | None, cmd: pd.DataFrame | None,
                        final: bool) -> None:
        """The guidance sigma, shown only when it differs from the heading SMC's (which
        usually runs on the guidance surface itself); held back while they agree."""
        leaf, name, rgb = "guidance_sigma", "sigma (guidance)", (188, 189, 34)
        if self._gsig_shown:
            if gui is not None:
                self.series("sigma", leaf, name, rgb, _t(gui), gui["sigma"].to_numpy(),
                            _wall(gui))
            return
        if cmd is not None:
            self._csig.append(cmd["sigma"].to_numpy())
            self._sig_n[0] += len(cmd)
        if gui is not None:
            self._gsig.append(gui["sigma"].to_numpy())
            self._sig_n[1] += len(gui)
            self._gsig_pending.add(_t(gui), gui["sigma"].to_numpy(), _wall(gui))
        if not self._sig_n[1]:
            return
        m = min(self._sig_n)
        same = True
        if m > self._sig_checked:  # compare the rows both have, then forget them
            c, g = _cat(self._csig), _cat(self._gsig)
            k = m - self._sig_checked
            same = bool(np.allclose(c[:k], g[:k], equal_nan=True))
            self._csig, self._gsig = [c[k:]], [g[k:]]
            self._sig_checked = m
        if final:
            same = same and self._sig_n[0] == self._sig_n[1]
        if not same:
            self._gsig_shown = True
            self._csig, self._gsig = [], []
            t, v, w = self._gsig_pending.take()
            self.series("sigma", leaf, name, rgb, t, v, w)

    def _step_changes(self, gui: pd.DataFrame | None, panel: str, name: str, col: str,
                      rgb: RGB, final: bool) -> None:
        """A step series sent at its changes, plus the last sample at the end."""
        last = self._step_last.get(col)
        if gui is not None:
            t, w = _t(gui), _wall(gui)
            v = gui[col].to_numpy().astype(np.float64)
            keep = np.concatenate([[last is None or v[0] != last[1]], v[1:] != v[:-1]])
            if final:
                keep[-1] = True
            self._step_last[col] = (float(t[-1]), float(v[-1]),
                                    None if w is None else w[-1:], bool(keep[-1]))
            self.series(panel, col, name, rgb, t[keep], v[keep],
                        None if w is None else w[keep], step=True)
        elif final and last is not None and not last[3]:
            self._step_last[col] = (*last[:3], True)
            self.series(panel, col, name, rgb, np.array([last[0]]), np.array([last[1]]),
                        last[2], step=True)

    def _observer(self, est: pd.DataFrame | None) -> None:
        """Observer estimation error psi - psi_hat, deg (fig 4-12)."""
        if est is None:
            return
        self.series("observer", "psi_err_deg", "psi - psi_hat", (227, 119, 194), _t(est),
                    np.degrees(est["psi_err_rad"].to_numpy()), _wall(est), width=2.0)

    def _link(self, topics: Topics, final: bool) -> None:
        """Link latency (ms) and loss counters (cumulative counts). The link stats' last
        latency is shown when there is no loop latency and it is finite somewhere (held
        back until then)."""
        lat = _rows(topics, "/plant/latency")
        if lat is not None:
            self._have_loop_latency = True
            self.series("latency", "loop_ms", "loop latency (plant)", (140, 86, 75), _t(lat),
                        lat["latency_s"].to_numpy() * 1e3, _wall(lat))
        if self.run.live and self.run.manifest.get("mode") == "realtime":
            self._have_loop_latency = True  # /plant/latency comes with every realtime step
        for side, rgb in (("plant", (255, 127, 14)), ("controller", (31, 119, 255))):
            ls = _rows(topics, f"/{side}/link")
            pend = self._link_last_pending.setdefault(side, _Pending())
            if ls is not None:
                t, w = _t(ls), _wall(ls)
                if not self._have_loop_latency:
                    pend.add(t, ls["latency_last_s"].to_numpy(), w)
            if self._have_loop_latency:
                if len(pend):
                    pend.take()
            elif len(pend):
                on = self._link_last_on.get(side, False) or bool(
                    np.isfinite(_cat(pend.v)).any())
                if on:
                    self._link_last_on[side] = True
                    lt, last, lw = pend.take()
                    self.series("latency", f"{side}_last_ms", f"{side} link latency", rgb, lt,
                                last * 1e3, lw)
                elif final:
                    pend.take()
            if ls is None:
                continue
            self.series("loss", f"{side}_lost", f"{side} lost (sequence)", rgb, t,
                        ls["lost_by_sequence"].to_numpy(), w, step=True)
            dropped = sum(ls[c].to_numpy().astype(np.float64) for c in (
                "bad_crc", "bad_signature", "unsigned_rejected", "rejected_values", "oversize",
                "unknown_msgid") if c in ls)
            self.series("loss", f"{side}_dropped", f"{side} dropped (crc/sig/values)",
                        _shade(rgb, 1), t, np.asarray(dropped, dtype=np.float64), w, step=True)

    def _events(self, topics: Topics, final: bool) -> None:
        """Events of both processes (foxglove.Log) and, at the end, the replay's own
        warnings."""
        for side in ("plant", "controller"):
            ev = _rows(topics, f"/{side}/events")
            if ev is None:
                continue
            levels = [LOG_LEVELS.get(int(v), "INFO") for v in ev["level"].to_numpy()]
            text = [str(m) for m in ev["message"].to_numpy()]
            wall = _wall(ev, "timestamp")
            self.columns("events", side, _t(ev), wall,
                         rr.TextLog.columns(text=text, level=levels), len(ev))
        if final and self.run.warnings:
            n = len(self.run.warnings)
            self.columns("events", "replay", np.zeros(n), None,
                         rr.TextLog.columns(text=list(self.run.warnings), level=["WARN"] * n),
                         n)


# --------------------------------------------------------------------------------------
# sending


@dataclass
class ReplayResult:
    """What :func:`replay` did: the .rrd written (if any), the viewer URL (if served),
    per-run entity sample counts, the reader's warnings, and the recording (keep it
    alive while serving)."""

    rrd: Path | None
    runs: list[RunPanels]
    counts: dict[str, int]
    warnings: list[str]
    recording: rr.RecordingStream | None = None
    viewer_url: str | None = None
    seconds: float = 0.0


class _Progress:
    def __init__(self, enabled: bool, out: TextIO | None = None) -> None:
        self.enabled, self.out, self.t0 = enabled, out or sys.stderr, time.perf_counter()

    def __call__(self, msg: str) -> None:
        if self.enabled:
            self.out.write(f"replay [{time.perf_counter() - self.t0:6.1f} s] {msg}\n")
            self.out.flush()


def _rerun_executable() -> str | None:
    cand = Path(sys.executable).parent / "rerun"
    return str(cand) if cand.exists() else shutil.which("rerun")


def default_rrd_path(run_dirs: Sequence[str | os.PathLike[str]]) -> Path:
    """RUN/replay.rrd for one run; FIRST_RUN/replay-compare.rrd for several."""
    first = Path(run_dirs[0])
    return first / (DEFAULT_RRD_NAME if len(run_dirs) == 1 else COMPARE_RRD_NAME)


def replay(run_dirs: Sequence[str | os.PathLike[str]], *, rrd: str | os.PathLike[str] | None = None,
           spawn: bool = False, serve_web: bool = False, connect: str | None = None,
           progress: bool | None = False, web_port: int = 9090, grpc_port: int = 9876,
           bind: str = "127.0.0.1", progress_out: TextIO | None = None,
           on_loaded: Callable[[list[ReplayRun]], None] | None = None) -> ReplayResult:
    """Replay runs to an .rrd file and/or viewers; see the module docstring.

    ``rrd``: file to write (written to a temporary name, renamed when complete).
    ``spawn``: start a native viewer and stream to it; ``connect``: stream to a running
    viewer at this gRPC URL (``rerun+http://host:port/proxy``); ``serve_web``: host a gRPC
    server on ``bind:grpc_port`` and the web viewer on ``web_port`` (the caller keeps the
    process, and ``result.recording``, alive). Raises the reader's errors for bad runs
    before anything is written. ``progress``: lines on stderr (None: only for long
    replays, at least ``LONG_REPLAY_BYTES`` of MCAP).
    """
    if not run_dirs:
        raise ValueError("no run folders given")
    t_start = time.perf_counter()
    size = sum(check_run_folder(p) for p in run_dirs)
    prog = _Progress(size >= LONG_REPLAY_BYTES if progress is None else progress, progress_out)
    runs = _load_runs(run_dirs, prog)
    labels = [r.label for r in runs]
    if on_loaded is not None:
        on_loaded(runs)

    builders = []
    for k, r in enumerate(runs):
        b = _RunBuilder(r, f"/runs/{r.label}", k, len(runs) > 1)
        builders.append((b, b.build()))
    panels = [p for _, p in builders]
    blueprint = build_blueprint(panels)

    rec = rr.RecordingStream(APP_ID, recording_id=uuid.uuid4(), send_properties=True)
    sinks: list[Any] = []
    out: Path | None = None
    tmp: Path | None = None
    if rrd is not None:
        out = Path(rrd)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
        sinks.append(rr.FileSink(str(tmp)))
    url: str | None = None
    if spawn:
        rec.spawn(port=grpc_port, connect=False, executable_path=_rerun_executable())
        sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{grpc_port}/proxy"))
    if connect:
        sinks.append(rr.GrpcSink(connect))
    server: Any = None
    if serve_web:
        server = rr.GrpcServerSink(bind_ip=bind, port=grpc_port)
        sinks.append(server)
    rec.set_sinks(*sinks)
    if server is not None:
        uri = server.uri.replace("0.0.0.0", "127.0.0.1")
        rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=uri)
        host = "127.0.0.1" if bind in ("0.0.0.0", "") else bind
        from urllib.parse import quote

        url = f"http://{host}:{web_port}/?url={quote(uri, safe='')}"
    rec.send_blueprint(blueprint, make_active=True, make_default=True)
    name = labels[0] if len(labels) == 1 else " vs ".join(labels)
    rec.send_recording_name(name)
    epoch = runs[0].data.run_epoch_ns
    if epoch is not None:
        rec.send_recording_start_time_nanos(int(epoch))

    counts: dict[str, int] = {}
    for k, (b, _) in enumerate(builders, 1):
        total = sum(x.rows for x in b.batches)
        prog(f"sending run {k}/{len(builders)} ({b.run.label}): {len(b.batches)} entities, "
             f"{total} rows")
        for batch in b.batches:
            batch.send(rec)
        counts.update(b.counts)
    prog("flushing")
    rec.flush()
    if server is None:
        rec.disconnect()
    if tmp is not None and out is not None:
        os.replace(tmp, out)
        prog(f"wrote {out} ({out.stat().st_size / 2**20:.1f} MiB)")
    all_warn = [w for r in runs for w in r.warnings]
    return ReplayResult(out, panels, counts, all_warn, rec if server is not None else None,
                        url, time.perf_counter() - t_start)


def write_rrd(run_dirs: list[Path], out: Path, progress: bool = False) -> Path:
    """Replay ``run_dirs`` (one or several run folders, side by side) into the .rrd ``out``
    with the default blueprint; returns ``out``."""
    res = replay(run_dirs, rrd=out, progress=progress)
    assert res.rrd is not None
    return res.rrd
