"""The map panel of one run (figs 4-13, 4-17): furniture, trajectory, vehicle, target.

Map frame: the data are NED (x north, y east). Rerun's 2D views have +x right and +y down,
so a map point is ``(east, -north)``: north is up, east is right, 1 unit = 1 m.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import rerun as rr

from auvlog.channels import MODE_VALUES
from auvlog.replay.batches import RGB, BatchWriter, _cat, _t, _wall
from auvlog.replay.blueprint import MAP, MapBounds

__all__ = ["HEADING_TRAJ_COLOR", "MODE_COLORS", "TRAJECTORY_PIECE", "MapPanel", "grid_step_m"]

# Guidance modes (auvlog.Guidance.Mode values, by name): colours of the trajectory.
MODE_COLORS: dict[int, RGB] = {0: (150, 150, 150), **{MODE_VALUES[n]: rgb for n, rgb in (
    ("HEADING", (44, 200, 90)), ("LOS", (255, 140, 20)), ("CTE", (40, 170, 255)),
    ("DONE", (170, 170, 170)))}}
HEADING_TRAJ_COLOR: RGB = (40, 170, 255)
#: Samples of /plant/state per piece of the map's trajectory (22 min at 50 Hz): the
#: entities ``map/trajectory/0``, ``/1``, ... (docs/replay.md, "Long runs").
TRAJECTORY_PIECE = 65536


def grid_step_m(extent_m: float) -> float:
    """Spacing of the map grid (m): 1, 2 or 5 x 10^k, about six lines across ``extent_m``."""
    raw = max(extent_m, 1e-9) / 6.0
    mag = 10.0 ** math.floor(math.log10(raw))
    return next(f * mag for f in (1.0, 2.0, 5.0, 10.0) if f * mag >= raw)


class MapPanel:
    """The map entities of one run, written to ``out``. Decided from the first data and
    not revised: :attr:`bounds` and the vehicle arrow's length (the live map is sized by
    the waypoints and the first trajectory points). The trajectory is static, in pieces of
    :data:`TRAJECTORY_PIECE` samples: a piece is sent once it is complete, the open one is
    re-sent at each :meth:`feed` that brings rows (each replaces the one before) when
    following a live run, once at the end (``final``) otherwise: a replay streamed chunk by
    chunk would else write it again with every chunk. ``extent_hint``: (2, 2) array of the
    low and high corners (map frame) of the whole trajectory, known before the first rows
    when the offline replay streams the run (:mod:`auvlog.replay.streaming`), so the map is sized
    as when it is fed the whole run at once."""

    def __init__(self, out: BatchWriter) -> None:
        self.out = out
        self.bounds: MapBounds | None = None
        self._map_ready = False
        self._wps: np.ndarray | None = None
        self._wps_logged = False
        self._extent = 10.0
        # the open piece of the trajectory (its first sample is the last of the piece
        # before) and the guidance rows its colours still need
        self._traj_t: list[np.ndarray] = []
        self._traj_xy: list[np.ndarray] = []
        self._gui_t: list[np.ndarray] = []
        self._gui_mode: list[np.ndarray] = []
        self._piece = 0
        self._last_active: int | None = None
        self.extent_hint: np.ndarray | None = None

    def feed(self, state: pd.DataFrame | None, gui: pd.DataFrame | None,
             mission: pd.DataFrame | None, final: bool = True) -> None:
        """Map (figs 4-13, 4-17): view x = east, view y = -north (north up)."""
        run = self.out.run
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
        while self._piece_done():
            self._close_piece()
        if run.live:
            if state is not None or (gui is not None and self._traj_t):
                self._trajectory()
        elif final and self._traj_t:
            self._trajectory()
        if not self._map_ready:
            pts = [a for a in ([] if wps is None else [np.column_stack([wps[:, 1], -wps[:, 0]])])]
            if xy is not None:
                pts.append(xy)
            if self.extent_hint is not None:
                pts.append(self.extent_hint)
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
                self.out.static("current", rr.Arrows2D(
                    origins=[origin], vectors=[vec], colors=[(0, 220, 220)], radii=[0.6],
                    labels=[f"current {spd:.2f} m/s towards {to_deg:.0f} deg"],
                    show_labels=True, draw_order=[25.0]))
            margin = 0.06 * extent
            self.bounds = MapBounds(x_range=(float(lo[0] - margin), float(hi[0] + margin)),
                                        y_range=(float(lo[1] - margin), float(hi[1] + margin)))
            self._grid(lo - margin, hi + margin, grid_step_m(extent))
            return
        self._map_rows(state, gui)

    def _map_rows(self, state: pd.DataFrame | None, gui: pd.DataFrame | None) -> None:
        if state is not None:
            self._vehicle(state, self._extent)
        if gui is not None and self._wps is not None:
            self._active_waypoint(gui, self._wps)

    def _grid(self, lo: np.ndarray, hi: np.ndarray, step: float) -> None:
        """The map's scale (static): grid lines every ``step`` m through the origin, labelled
        in metres east (bottom edge) and north (left edge)."""
        xs = np.arange(math.ceil(lo[0] / step), math.floor(hi[0] / step) + 1) * step
        ys = np.arange(math.ceil(lo[1] / step), math.floor(hi[1] / step) + 1) * step
        lines = ([np.array([[x, lo[1]], [x, hi[1]]]) for x in xs]
                 + [np.array([[lo[0], y], [hi[0], y]]) for y in ys])
        if not lines:
            return
        self.out.static("grid", rr.LineStrips2D(lines, colors=[(70, 78, 92)], radii=[0.08],
                                             draw_order=[1.0]))
        inset = 0.03 * float(max(hi - lo))  # labels inside the visible edges
        pos = [[x, hi[1] - inset] for x in xs] + [[lo[0] + inset, y] for y in ys]
        labels = [f"{x + 0.0:g} m E" for x in xs] + [f"{0.0 - y:g} m N" for y in ys]
        self.out.static("grid_labels", rr.Points2D(
            pos, labels=labels, colors=[(150, 158, 172)], radii=[0.01], show_labels=True,
            draw_order=[2.0]))

    def _furniture(self, wps: np.ndarray) -> None:
        """Track lines, watch circles and labelled waypoints (static)."""
        e, n, rad = wps[:, 1], wps[:, 0], wps[:, 2]
        xy = np.column_stack([e, -n])
        self.out.static("track", rr.LineStrips2D([xy], colors=[(160, 160, 160)], radii=[0.4],
                                              draw_order=[10.0]))
        ang = np.linspace(0, 2 * np.pi, 49)
        circles = [np.column_stack([x + r * np.cos(ang), y + r * np.sin(ang)])
                   for (x, y), r in zip(xy, rad, strict=True) if r > 0]
        if circles:
            self.out.static("watch_circles", rr.LineStrips2D(
                circles, colors=[(255, 215, 0, 200)], radii=[0.25], draw_order=[11.0]))
        self.out.static("waypoints", rr.Points2D(
            xy, labels=[str(k) for k in range(len(xy))], colors=[(255, 215, 0)],
            radii=[1.2], show_labels=True, draw_order=[20.0]))

    def _piece_done(self) -> bool:
        """The open piece has more than :data:`TRAJECTORY_PIECE` samples after its first, and the
        guidance rows that colour them have all come (or the run has no waypoints, so no
        guidance)."""
        n = sum(map(len, self._traj_t))
        if n <= TRAJECTORY_PIECE + 1:  # the piece after it gets two samples at least
            return False
        if self._wps is None:
            return True
        if not self._gui_t:
            return False
        t_end = _cat(self._traj_t)[TRAJECTORY_PIECE]
        return bool(self._gui_t[-1][-1] > t_end)

    def _close_piece(self) -> None:
        """Send the open piece's first TRAJECTORY_PIECE + 1 samples for good and open the
        next at its last one (the strips join); keep the guidance rows from the last one at
        or before it on."""
        t, xy = _cat(self._traj_t), _cat(self._traj_xy)
        k = TRAJECTORY_PIECE
        self._traj_t, self._traj_xy = [t[: k + 1]], [xy[: k + 1]]
        self._trajectory()
        self._piece += 1
        self._traj_t, self._traj_xy = [t[k:]], [xy[k:]]
        if self._gui_t:
            gt, gm = _cat(self._gui_t), _cat(self._gui_mode)
            j = max(int(np.searchsorted(gt, t[k], side="right")) - 1, 0)
            self._gui_t, self._gui_mode = [gt[j:]], [gm[j:]]

    def _trajectory(self) -> None:
        """The open piece of the trajectory (``trajectory/<piece>``), one strip per stretch
        of constant guidance mode (fig 4-17); static, so each call replaces the piece sent
        before. Pieces of :data:`TRAJECTORY_PIECE` samples keep the memory of a long run
        flat: a closed piece is sent once and forgotten."""
        t, xy = _cat(self._traj_t), _cat(self._traj_xy)
        self._traj_t, self._traj_xy = [t], [xy]
        leaf = f"trajectory/{self._piece}"
        if not self._gui_t:
            self.out.static(leaf, rr.LineStrips2D(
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
        self.out.static(leaf, rr.LineStrips2D(strips, colors=colors, radii=[0.35],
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
        self.out.columns(MAP, "vehicle", _t(state), _wall(state), cols, len(state), [style])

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
        self.out.columns(MAP, "active_waypoint", t, None if wall is None else wall[keep], cols,
                     len(t), [style])
