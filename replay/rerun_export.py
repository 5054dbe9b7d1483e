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
from collections.abc import Callable, Iterable, Sequence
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
MODE_NAMES = {0: "UNSPECIFIED", 1: "HEADING", 2: "LOS", 3: "CTE", 4: "DONE"}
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
    """One run folder read for replay: both MCAP files plus what the manifest says."""

    path: Path
    label: str
    data: RunData
    manifest: dict[str, Any]

    @property
    def scenario(self) -> dict[str, Any]:
        """The resolved scenario content stored in the manifest ({} when unknown)."""
        sc = self.manifest.get("scenario")
        return sc if isinstance(sc, dict) else {}

    @property
    def warnings(self) -> list[str]:
        """Recovery notes of the reader (truncated file, undecodable messages)."""
        return self.data.warnings

    def topic(self, name: str) -> pd.DataFrame | None:
        """The topic's DataFrame, or None when absent or empty."""
        df = self.data.topics.get(name)
        return df if df is not None and len(df) else None

    def waypoints(self) -> np.ndarray | None:
        """Mission waypoints as an (N, 3) array [x_m north, y_m east, watch_radius_m]."""
        wps = self.scenario.get("mission", {}).get("waypoints") if self.scenario else None
        if wps:
            try:
                arr = np.asarray(wps, dtype=np.float64).reshape(-1, 3)
                if len(arr):
                    return arr
            except (TypeError, ValueError):
                pass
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


class _RunBuilder:
    """Turns one :class:`ReplayRun` into batches and the panel map for the blueprint."""

    def __init__(self, run: ReplayRun, root: str, run_index: int, multi: bool) -> None:
        self.run, self.root, self.i, self.multi = run, root, run_index, multi
        self.batches: list[Batch] = []
        self.panels: dict[str, list[str]] = {}
        self.counts: dict[str, int] = {}

    # --- helpers -----------------------------------------------------------------------

    def _name(self, name: str) -> str:
        return f"{self.run.label}: {name}" if self.multi else name

    def _time_cols(self, t: np.ndarray, wall: np.ndarray | None) -> list[Any]:
        cols = [rr.TimeColumn(SIM_TIME, duration=np.asarray(t, dtype=np.float64))]
        if wall is not None:
            cols.append(rr.TimeColumn(WALL_TIME, timestamp=wall))
        return cols

    def series(self, panel: str, leaf: str, name: str, color: RGB, t: np.ndarray,
               values: np.ndarray, wall: np.ndarray | None = None, *, step: bool = False,
               width: float = 1.5) -> None:
        """One scalar time series: ``<root>/<panel>/<leaf>``, one sample per row."""
        path = f"{self.root}/{panel}/{leaf}"
        values = np.asarray(values, dtype=np.float64)
        style = rr.SeriesLines(colors=[_shade(color, self.i)], names=[self._name(name)],
                               widths=[width],
                               interpolation_mode="StepAfter" if step else None)
        self.batches.append(Batch(path, [style], self._time_cols(t, wall),
                                  rr.Scalars.columns(scalars=values), len(values)))
        self.panels.setdefault(panel, []).append(path)
        self.counts[path] = len(values)

    def static(self, leaf: str, *archetypes: Any) -> None:
        path = f"{self.root}/{MAP}/{leaf}"
        self.batches.append(Batch(path, list(archetypes)))
        self.panels.setdefault(MAP, []).append(path)
        self.counts[path] = 0

    def columns(self, panel: str, leaf: str, t: np.ndarray, wall: np.ndarray | None,
                columns: Any, rows: int, static: Iterable[Any] = ()) -> None:
        path = f"{self.root}/{panel}/{leaf}"
        self.batches.append(Batch(path, list(static), self._time_cols(t, wall), columns, rows))
        self.panels.setdefault(panel, []).append(path)
        self.counts[path] = rows

    # --- the panels --------------------------------------------------------------------

    def build(self) -> RunPanels:
        run = self.run
        state = run.topic("/plant/state")
        cmd = run.topic("/controller/command")
        gui = run.topic("/controller/guidance")
        bounds = self._map(state, gui)
        self._heading(state, cmd)
        self._states(state)
        self._rudder(state, cmd)
        self._guidance(gui, cmd)
        self._observer(run.topic("/controller/estimate"))
        self._link()
        self._events()
        return RunPanels(label=run.label, root=self.root, panels=self.panels, map_bounds=bounds)

    def _map(self, state: pd.DataFrame | None, gui: pd.DataFrame | None) -> MapBounds | None:
        """Map (figs 4-13, 4-17): view x = east, view y = -north (north up)."""
        run = self.run
        pts: list[np.ndarray] = []
        wps = run.waypoints()
        if wps is not None:
            e, n, rad = wps[:, 1], wps[:, 0], wps[:, 2]
            xy = np.column_stack([e, -n])
            pts.append(xy)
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
        if state is not None:
            n, e = state["x_m"].to_numpy(), state["y_m"].to_numpy()
            t = _t(state)
            xy = np.column_stack([e, -n])
            pts.append(xy)
            self._trajectory(t, xy, gui)
        if not pts:
            return None
        allxy = np.concatenate(pts)
        allxy = allxy[np.isfinite(allxy).all(axis=1)]
        if not len(allxy):
            return None
        lo, hi = allxy.min(axis=0), allxy.max(axis=0)
        extent = float(max(hi - lo).max()) if len(allxy) else 10.0
        extent = max(extent, 10.0)
        if state is not None:
            self._vehicle(state, extent)
        if gui is not None and wps is not None:
            self._active_waypoint(gui, wps)
        cur = run.current_ne_mps()
        if cur is not None:
            spd = math.hypot(*cur)
            scale = 0.15 * extent / spd
            origin = np.array([lo[0] + 0.08 * extent, lo[1] + 0.08 * extent])
            vec = np.array([cur[1], -cur[0]]) * scale
            to_deg = math.degrees(math.atan2(cur[1], cur[0])) % 360
            self.static("current", rr.Arrows2D(
                origins=[origin], vectors=[vec], colors=[(0, 220, 220)], radii=[0.6],
                labels=[f"current {spd:.2f} m/s towards {to_deg:.0f} deg"], show_labels=True,
                draw_order=[25.0]))
            pts.append(np.array([origin, origin + vec]))
        margin = 0.06 * extent
        return MapBounds(x_range=(float(lo[0] - margin), float(hi[0] + margin)),
                         y_range=(float(lo[1] - margin), float(hi[1] + margin)))

    def _trajectory(self, t: np.ndarray, xy: np.ndarray, gui: pd.DataFrame | None) -> None:
        """The whole trajectory, one strip per stretch of constant guidance mode (fig 4-17)."""
        if gui is None:
            self.static("trajectory", rr.LineStrips2D(
                [xy], colors=[HEADING_TRAJ_COLOR], radii=[0.35], draw_order=[30.0]))
            return
        gt, gm = _t(gui), gui["mode"].to_numpy()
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
        keep = np.concatenate([[True], idx[1:] != idx[:-1]])
        t, k = _t(gui)[keep], idx[keep]
        k = np.clip(k, 0, len(wps) - 1)
        pos = np.column_stack([wps[k, 1], -wps[k, 0]])
        wall = _wall(gui)
        cols = rr.Points2D.columns(positions=pos, labels=[f"WP {j}" for j in k])
        style = rr.Points2D.from_fields(colors=[(255, 0, 255)], radii=[2.5], show_labels=True,
                                        draw_order=[35.0])
        self.columns(MAP, "active_waypoint", t, None if wall is None else wall[keep], cols,
                     len(t), [style])

    def _heading(self, state: pd.DataFrame | None, cmd: pd.DataFrame | None) -> None:
        """Heading vs commanded heading, deg (figs 4-1, 4-4, 4-14). Both continuous: psi is
        unwrapped and the command is drawn as psi + wrap(psi_ref - psi)."""
        psi_u = None
        if state is not None:
            ts = _t(state)
            psi_u = np.unwrap(state["psi_rad"].to_numpy())
            self.series("heading", "psi_deg", "psi", (31, 119, 255), ts, np.degrees(psi_u),
                        _wall(state), width=2.0)
        if cmd is not None:
            tc = _t(cmd)
            ref = cmd["psi_ref_rad"].to_numpy()
            if psi_u is not None and len(psi_u):
                near = np.interp(tc, _t(state), psi_u)  # type: ignore[arg-type]
                ref = near + _wrap(ref - near)
            self.series("heading", "psi_cmd_deg", "psi command", (255, 127, 14), tc,
                        np.degrees(ref), _wall(cmd))

    def _states(self, state: pd.DataFrame | None) -> None:
        """Sway velocity v (m/s) and yaw rate r (deg/s) (figs 4-2, 4-14)."""
        if state is None:
            return
        t, w = _t(state), _wall(state)
        self.series("sway", "v_mps", "v", (44, 200, 90), t, state["v_mps"].to_numpy(), w)
        self.series("yaw_rate", "r_degps", "r", (214, 39, 40), t,
                    np.degrees(state["r_radps"].to_numpy()), w)

    def _rudder(self, state: pd.DataFrame | None, cmd: pd.DataFrame | None) -> None:
        """Rudder parts (fig 4-3) and rudder actual vs commanded with the limit, deg."""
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
        if lim is not None and spans:
            t0 = min(float(s[0]) for s in spans)
            t1 = max(float(s[-1]) for s in spans)
            te = np.array([t0, t1])
            for leaf, sign in (("limit_pos_deg", 1.0), ("limit_neg_deg", -1.0)):
                self.series("rudder", leaf, f"limit {sign * math.degrees(lim):+.1f}",
                            (214, 39, 40), te, np.full(2, sign * math.degrees(lim)), width=1.0)

    def _guidance(self, gui: pd.DataFrame | None, cmd: pd.DataFrame | None) -> None:
        """Cross-track error (m), sigma (rad/s), LOS/CTE mode and waypoint index
        (figs 4-15, 4-18)."""
        if cmd is not None:
            self.series("sigma", "heading_sigma", "sigma (heading SMC)", (23, 190, 207),
                        _t(cmd), cmd["sigma"].to_numpy(), _wall(cmd))
        if gui is None:
            return
        t, w = _t(gui), _wall(gui)
        self.series("xte", "xte_m", "cross-track error", (170, 110, 230), t,
                    gui["xte_m"].to_numpy(), w)
        gs = gui["sigma"].to_numpy()
        same = cmd is not None and len(cmd) == len(gs) and np.allclose(
            cmd["sigma"].to_numpy(), gs, equal_nan=True)
        if not same:  # the heading SMC usually runs on the guidance surface itself
            self.series("sigma", "guidance_sigma", "sigma (guidance)", (188, 189, 34), t, gs, w)
        for panel, name, col, rgb in (("mode", "mode (2 LOS, 3 CTE, 4 DONE)", "mode",
                                       (255, 140, 20)),
                                      ("waypoint", "active waypoint", "wp_index",
                                       (174, 199, 232))):
            v = gui[col].to_numpy()
            keep = np.concatenate([[True], v[1:] != v[:-1]])
            keep[-1] = True
            self.series(panel, col, name, rgb, t[keep], v[keep].astype(np.float64),
                        None if w is None else w[keep], step=True)

    def _observer(self, est: pd.DataFrame | None) -> None:
        """Observer estimation error psi - psi_hat, deg (fig 4-12)."""
        if est is None:
            return
        self.series("observer", "psi_err_deg", "psi - psi_hat", (227, 119, 194), _t(est),
                    np.degrees(est["psi_err_rad"].to_numpy()), _wall(est), width=2.0)

    def _link(self) -> None:
        """Link latency (ms) and loss counters (cumulative counts)."""
        lat = self.run.topic("/plant/latency")
        if lat is not None:
            self.series("latency", "loop_ms", "loop latency (plant)", (140, 86, 75), _t(lat),
                        lat["latency_s"].to_numpy() * 1e3, _wall(lat))
        for side, rgb in (("plant", (255, 127, 14)), ("controller", (31, 119, 255))):
            ls = self.run.topic(f"/{side}/link")
            if ls is None:
                continue
            t, w = _t(ls), _wall(ls)
            last = ls["latency_last_s"].to_numpy()
            if lat is None and np.isfinite(last).any():
                self.series("latency", f"{side}_last_ms", f"{side} link latency", rgb, t,
                            last * 1e3, w)
            self.series("loss", f"{side}_lost", f"{side} lost (sequence)", rgb, t,
                        ls["lost_by_sequence"].to_numpy(), w, step=True)
            dropped = sum(ls[c].to_numpy().astype(np.float64) for c in (
                "bad_crc", "bad_signature", "unsigned_rejected", "rejected_values", "oversize",
                "unknown_msgid") if c in ls)
            self.series("loss", f"{side}_dropped", f"{side} dropped (crc/sig/values)",
                        _shade(rgb, 1), t, np.asarray(dropped, dtype=np.float64), w, step=True)

    def _events(self) -> None:
        """Events of both processes (foxglove.Log) and the replay's own warnings."""
        for side in ("plant", "controller"):
            ev = self.run.topic(f"/{side}/events")
            if ev is None:
                continue
            levels = [LOG_LEVELS.get(int(v), "INFO") for v in ev["level"].to_numpy()]
            text = [str(m) for m in ev["message"].to_numpy()]
            wall = _wall(ev, "timestamp")
            self.columns("events", side, _t(ev), wall,
                         rr.TextLog.columns(text=text, level=levels), len(ev))
        if self.run.warnings:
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
