"""Waypoint missions: truth cross-track error per leg, the per-leg table (settled errors,
turn, orbit flag) and the waypoints reached in order with arrival times, miss distances,
mission time and path length.

Channels: ``/plant/state`` (``x_m``, ``y_m``, ``psi_rad``, ``u0_mps``),
``/controller/guidance`` (``wp_index``, ``mode``, ``xte_m``) and the mission waypoints;
docs/metrics.md, sections Cross-track and Waypoints.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from auvlog.replay.metrics.accumulate import ExactSum, Moments, OrderStats
from auvlog.replay.metrics.catalogue import DEG, LEG_METRICS, MODE_DONE, MetricOptions
from auvlog.replay.metrics.signals import match_times


def _mission_frame(state: pd.DataFrame, guidance: pd.DataFrame, tol_s: float,
                   wp_index_before: int | None = None) -> pd.DataFrame:
    """Truth state rows with the guidance (wp_index, mode, xte_m) of the same t_sim_s;
    ``wp_index`` is the running maximum (from ``wp_index_before``, the maximum of the rows
    before these)."""
    ig, js = match_times(guidance.index, state.index, tol_s)
    t = guidance.index.to_numpy(float)[ig]
    wi = guidance["wp_index"].to_numpy(np.int64)[ig]
    if wp_index_before is not None and len(wi):
        wi = np.maximum(wi, wp_index_before)
    cols: dict[str, np.ndarray] = {
        "wp_index": np.maximum.accumulate(wi) if len(ig) else np.zeros(0, np.int64),
        "mode": guidance["mode"].to_numpy(np.int64)[ig],
        "xte_guid_m": guidance["xte_m"].to_numpy(float)[ig] if "xte_m" in guidance
        else np.full(len(ig), np.nan),
    }
    for c in ("x_m", "y_m", "psi_rad"):
        cols[c] = state[c].to_numpy(float)[js]
    return pd.DataFrame(cols, index=pd.Index(t, name="t_sim_s"))


def _cross_track_of(mf: pd.DataFrame, waypoints: np.ndarray) -> pd.DataFrame:
    """:func:`cross_track` of a mission frame (:func:`_mission_frame`)."""
    wp = np.asarray(waypoints, dtype=float).reshape(-1, 3)
    i = mf["wp_index"].to_numpy()
    ok = (mf["mode"].to_numpy() != MODE_DONE) & (i >= 1) & (i < len(wp))
    mf = mf[ok]
    i = i[ok]
    p, q = wp[i - 1], wp[i]
    dx, dy = q[:, 0] - p[:, 0], q[:, 1] - p[:, 1]
    L = np.hypot(dx, dy)
    with np.errstate(invalid="ignore", divide="ignore"):
        xte = ((mf["y_m"].to_numpy() - p[:, 1]) * dx - (mf["x_m"].to_numpy() - p[:, 0]) * dy) / L
    mf = mf.copy()
    mf["xte_m"] = xte
    return mf


def cross_track(
    state: pd.DataFrame, guidance: pd.DataFrame, waypoints: np.ndarray, tol_s: float = 1e-6
) -> pd.DataFrame:
    """Truth cross-track error per sample of the mission (guidance mode not DONE).

    ``waypoints``: (N, 3) array [x_m north, y_m east, watch_radius_m]; leg i (= guidance
    ``wp_index``) runs from waypoint i-1 to waypoint i. xte = ((y - y_{i-1}) dx - (x -
    x_{i-1}) dy) / L, + to starboard of the track (as /controller/guidance xte_m), with
    (dx, dy) = wp_i - wp_{i-1}, L = |(dx, dy)|. Columns: wp_index, mode, x_m, y_m,
    psi_rad, xte_m (truth), xte_guid_m (the controller's), indexed by t_sim_s (s).
    """
    return _cross_track_of(_mission_frame(state, guidance, tol_s), waypoints)


class AbsStats:
    """RMS, max, mean and 95th percentile of |x| over the finite samples fed
    (``<prefix>_rms_m``, ``_max_m``, ``_mean_abs_m``, ``_p95_m``; NaN without any)."""

    def __init__(self) -> None:
        self.m = Moments()
        self.a1 = ExactSum()
        self.order = OrderStats()

    def add(self, x: np.ndarray) -> None:
        a = np.abs(self.m.add(x))
        self.a1.add(a)
        self.order.add(a)

    def values(self, prefix: str) -> dict[str, float]:
        n = self.m.n
        return {f"{prefix}_rms_m": self.m.rms, f"{prefix}_max_m": self.m.absmax,
                f"{prefix}_mean_abs_m": self.a1.value / n if n else math.nan,
                f"{prefix}_p95_m": self.order.percentile(95)}


class _Leg:
    """One leg's reductions: its cross-track error (all, settled), heading turn, start."""

    def __init__(self, t_start: float) -> None:
        self.t_start = t_start
        self.all, self.settled = AbsStats(), AbsStats()
        self.psi_max, self.psi_min = -math.inf, math.inf
        self.done: tuple[dict[str, float], dict[str, float]] | None = None

    def values(self) -> tuple[dict[str, float], dict[str, float]]:
        """The |xte| statistics, all and settled; from the first call on the leg is closed
        (its samples are let go: a mission of many legs holds only the open one's)."""
        if self.done is None:
            self.done = (self.all.values("a"), self.settled.values("s"))
            self.all = self.settled = AbsStats()
        return self.done


def _unwrap(p: np.ndarray, carry: tuple[float, float | None] | None
            ) -> tuple[np.ndarray, tuple[float, float | None]]:
    """``np.unwrap`` of a series fed in chunks, bit for bit: ``carry`` is (the last raw
    value, the running sum of the corrections) of the chunks before (None: none)."""
    q = p if carry is None else np.append(carry[0], p)
    dd = np.diff(q)
    ddmod = np.mod(dd + math.pi, 2 * math.pi) - math.pi
    np.copyto(ddmod, math.pi, where=(ddmod == -math.pi) & (dd > 0))
    ph = ddmod - dd
    np.copyto(ph, 0, where=np.abs(dd) < math.pi)
    c0 = None if carry is None else carry[1]
    cs = np.cumsum(ph) if c0 is None else np.cumsum(np.append(c0, ph))[1:]
    up = np.array(p, dtype=float)
    if carry is None:
        up[1:] = p[1:] + cs
    else:
        up = p + cs
    last_c = float(cs[-1]) if len(cs) else c0
    return up, (float(p[-1]), last_c)


class LegStats:
    """Cross-track metrics over the mission (``xte_*``) and per leg (:data:`LEG_METRICS`),
    fed :func:`cross_track` frames in time order (:meth:`add`); see :func:`leg_metrics`."""

    def __init__(self, waypoints: np.ndarray, opts: MetricOptions = MetricOptions()) -> None:
        self.wp = np.asarray(waypoints, dtype=float).reshape(-1, 3)
        self.opts = opts
        self.all, self.settled = AbsStats(), AbsStats()
        self.guid = Moments()
        self.dts = OrderStats()
        self.legs: dict[int, _Leg] = {}
        self.t_last: float | None = None
        self.unwrap: tuple[float, float | None] | None = None

    def add(self, xt: pd.DataFrame) -> None:
        if not len(xt):
            return
        t = xt.index.to_numpy(float)
        x = xt["xte_m"].to_numpy(float)
        leg = xt["wp_index"].to_numpy(np.int64)
        self.dts.add(np.diff(t if self.t_last is None else np.append(self.t_last, t)))
        self.t_last = float(t[-1])
        self.all.add(x)
        self.guid.add(xt["xte_guid_m"].to_numpy(float))
        psi, self.unwrap = _unwrap(xt["psi_rad"].to_numpy(float), self.unwrap)
        psi *= DEG
        new = np.nonzero(np.concatenate([[True], leg[1:] != leg[:-1]]))[0]
        for a, b in zip(new, [*new[1:], len(t)], strict=True):  # one iteration per leg
            k = int(leg[a])
            lg = self.legs.get(k)
            if lg is None:
                for old in self.legs.values():  # the guidance never goes back to a leg
                    old.values()
                lg = self.legs[k] = _Leg(float(t[a]))
            sl = slice(a, b)
            settled = t[sl] - lg.t_start >= self.opts.leg_settle_s - 1e-9
            lg.all.add(x[sl])
            lg.settled.add(x[sl][settled])
            self.settled.add(x[sl][settled])
            lg.psi_max = max(lg.psi_max, float(psi[sl].max()))
            lg.psi_min = min(lg.psi_min, float(psi[sl].min()))

    def result(self, u0_mps: float) -> tuple[dict[str, float], pd.DataFrame]:
        vals = self.all.values("xte")
        if self.t_last is None:
            vals.update(xte_settled_rms_m=math.nan, xte_settled_max_m=math.nan,
                        xte_settled_p95_m=math.nan, xte_guidance_rms_m=math.nan,
                        orbit_legs=math.nan)
            return vals, pd.DataFrame(columns=list(LEG_METRICS))
        s = self.settled.values("xte_settled")
        vals.update({k: s[k] for k in ("xte_settled_rms_m", "xte_settled_max_m",
                                       "xte_settled_p95_m")})
        vals["xte_guidance_rms_m"] = self.guid.rms
        # a leg lasts until the next leg's first sample, the last one a median step more
        last_dt = self.dts.median() if self.dts.n else 0.0
        legs = np.array(sorted(self.legs))
        t_start = np.array([self.legs[k].t_start for k in legs])
        duration = np.append(t_start[1:], self.t_last + last_dt) - t_start
        wp = self.wp
        length = np.hypot(wp[legs, 0] - wp[legs - 1, 0], wp[legs, 1] - wp[legs - 1, 1])
        nominal = length / u0_mps if u0_mps > 0 else np.full(len(legs), np.nan)
        per = [self.legs[k].values() for k in legs]
        out = pd.DataFrame({
            "t_start_s": t_start, "duration_s": duration, "length_m": length,
            "nominal_s": nominal,
            "xte_rms_m": [a["a_rms_m"] for a, _ in per],
            "xte_max_m": [a["a_max_m"] for a, _ in per],
            "xte_mean_abs_m": [a["a_mean_abs_m"] for a, _ in per],
            "xte_p95_m": [a["a_p95_m"] for a, _ in per],
            "xte_settled_rms_m": [b["s_rms_m"] for _, b in per],
            "xte_settled_max_m": [b["s_max_m"] for _, b in per],
            "xte_settled_p95_m": [b["s_p95_m"] for _, b in per],
            "turn_deg": [self.legs[k].psi_max - self.legs[k].psi_min for k in legs],
        }, index=pd.Index(legs, name="leg"))
        out["orbit"] = ((out["turn_deg"] > self.opts.orbit_turn_deg)
                        | (out["duration_s"] > self.opts.orbit_time_factor * out["nominal_s"])
                        ).astype(float)
        vals["orbit_legs"] = float(out["orbit"].sum())
        return vals, out


def leg_metrics(
    xt: pd.DataFrame, waypoints: np.ndarray, u0_mps: float,
    opts: MetricOptions = MetricOptions(),
) -> tuple[dict[str, float], pd.DataFrame]:
    """Cross-track metrics over the mission (``xte_*``) and per leg (:data:`LEG_METRICS`).

    ``xt`` from :func:`cross_track`. Durations use a zero-order hold (each sample lasts
    until the next; the last one the median step). Percentiles are numpy's linear
    interpolation, sums exact (:mod:`auvlog.replay.metrics.accumulate`). "Settled" drops
    the first ``leg_settle_s`` of each leg.
    """
    s = LegStats(waypoints, opts)
    s.add(xt)
    return s.result(u0_mps)


class _Target:
    """Target waypoint i within its window (:func:`waypoint_metrics`), fed in order."""

    def __init__(self, i: int, wp: np.ndarray) -> None:
        self.i = i
        self.x, self.y, self.r = (float(v) for v in wp[i])
        dx, dy = wp[i, 0] - wp[i - 1, 0], wp[i, 1] - wp[i - 1, 1]
        self.dx, self.dy, self.L = dx, dy, math.hypot(dx, dy)
        self.seen = False
        self.miss, self.t_closest = math.inf, math.nan
        self.inside = False
        self.t_arr, self.via = math.nan, ""
        self.t_adv = math.nan

    def add(self, t: np.ndarray, x: np.ndarray, y: np.ndarray) -> int | None:
        """The samples of the window; the index of the arrival among them, if it is one."""
        self.seen = True
        d = np.hypot(x - self.x, y - self.y)
        k = int(np.argmin(d))
        if d[k] < self.miss:
            self.miss, self.t_closest = float(d[k]), float(t[k])
        to_go = ((self.x - x) * self.dx + (self.y - y) * self.dy) / self.L if self.L > 0 else d
        inside = d <= self.r
        self.inside |= bool(inside.any())
        if math.isnan(self.t_arr):
            hit = np.nonzero(inside | (to_go <= 0.0))[0]
            if len(hit):
                self.t_arr = float(t[hit[0]])
                self.via = "radius" if inside[hit[0]] else "along-track"
                return int(hit[0])
        return None

    def row(self) -> tuple[object, ...]:
        if not self.seen:
            return (self.i, self.x, self.y, self.r, False, "", False, math.nan, math.nan,
                    math.nan, self.t_adv)
        return (self.i, self.x, self.y, self.r, not math.isnan(self.t_arr), self.via,
                self.inside, self.t_arr, self.miss, self.t_closest, self.t_adv)


class TargetStats:
    """The waypoints reached in order (:func:`waypoint_metrics`), fed mission frames
    (:func:`_mission_frame`) in time order."""

    def __init__(self, waypoints: np.ndarray) -> None:
        self.wp = wp = np.asarray(waypoints, dtype=float).reshape(-1, 3)
        self.targets = [_Target(i, wp) for i in range(1, len(wp))]
        self.t_first = self.done_at = math.nan
        self.path: ExactSum = ExactSum()
        self.path_at_last: ExactSum | None = None
        self.prev: tuple[float, float] | None = None
        self.advanced = 0  # targets whose advance time is known

    def add(self, mf: pd.DataFrame) -> None:
        if not len(mf):
            return
        t = mf.index.to_numpy(float)
        x, y = mf["x_m"].to_numpy(float), mf["y_m"].to_numpy(float)
        wi = mf["wp_index"].to_numpy(np.int64)
        mode = mf["mode"].to_numpy(np.int64)
        if math.isnan(self.t_first):
            self.t_first = float(t[0])
        done = np.nonzero(mode == MODE_DONE)[0]
        if len(done) and math.isnan(self.done_at):
            self.done_at = float(t[done[0]])
        xs, ys = (x, y) if self.prev is None else (np.append(self.prev[0], x),
                                                    np.append(self.prev[1], y))
        steps = np.hypot(np.diff(xs), np.diff(ys))  # steps[j] ends at sample j (+1 at first)
        off = 0 if self.prev is None else 1
        self.prev = (float(x[-1]), float(y[-1]))
        for tg in self.targets[self.advanced:]:  # moved past: the first sample beyond it
            adv = int(np.searchsorted(wi, tg.i + 1, side="left"))
            if adv >= len(t):
                break
            tg.t_adv = float(t[adv])
            self.advanced += 1
        arrived = None
        for tg in self.targets[max(int(wi[0]) - 2, 0):max(int(wi[-1]), 0)]:  # in a window
            a = int(np.searchsorted(wi, tg.i, side="left"))
            b = int(np.searchsorted(wi, tg.i + 2, side="left"))
            if b > a:
                k = tg.add(t[a:b], x[a:b], y[a:b])
                if k is not None and tg is self.targets[-1]:
                    arrived = a + k
        if arrived is not None:  # the path up to the last target's arrival, that sample in
            self.path_at_last = self.path.copy()
            self.path_at_last.add(steps[:arrived + off])
        self.path.add(steps)

    def result(self) -> tuple[dict[str, float], pd.DataFrame]:
        if self.targets and math.isnan(self.targets[-1].t_adv):
            self.targets[-1].t_adv = self.done_at  # the guidance never moves past the last
        rows = [tg.row() for tg in self.targets]
        tab = pd.DataFrame(rows, columns=_WAYPOINT_COLUMNS).set_index("wp")
        if len(tab):
            tab["reached"] = _in_order(tab["reached"].to_numpy(bool),
                                       tab["t_arrival_s"].to_numpy(float))
        n_targets = len(self.targets)
        reached = int(tab["reached"].sum()) if len(tab) else 0
        vals: dict[str, float] = {
            "wp_targets": float(n_targets),
            "wp_reached": float(reached),
            "wp_all_reached": float(n_targets > 0 and reached == n_targets),
            "wp_inside_radius": float(tab["inside_radius"].sum()) if len(tab) else 0.0,
            "wp_miss_max_m": float(tab["miss_m"].max()) if len(tab) else math.nan,
            "wp_miss_mean_m": float(tab["miss_m"].mean()) if len(tab) else math.nan,
            "mission_complete": float(not math.isnan(self.done_at)),
        }
        last_ok = len(tab) and bool(tab["reached"].iloc[-1])
        t_last_arr = float(tab["t_arrival_s"].iloc[-1]) if last_ok else math.nan
        vals["mission_time_s"] = t_last_arr - self.t_first
        path = (self.path_at_last if last_ok and self.path_at_last is not None
                else self.path).value
        wp = self.wp
        planned = float(np.sum(np.hypot(np.diff(wp[:, 0]), np.diff(wp[:, 1])))) if len(wp) \
            else 0.0
        vals.update({"path_length_m": path, "path_planned_m": planned,
                     "path_ratio": path / planned if planned > 0 else math.nan})
        return vals, tab


def waypoint_metrics(
    state: pd.DataFrame, guidance: pd.DataFrame, waypoints: np.ndarray, tol_s: float = 1e-6
) -> tuple[dict[str, float], pd.DataFrame]:
    """Waypoints reached in order, arrival times, miss distances, mission time, path.

    Target i (1..N-1; waypoint 0 is the start of the first track) is looked at from the
    first sample whose guidance ``wp_index`` >= i (leg i begins) up to the first sample
    with ``wp_index`` >= i+2 (end of leg i+1; the run's end for the last two). Within
    that window: ``miss_m`` = min truth distance |p - wp_i|, ``t_arrival_s`` = first time
    with distance <= watch radius or along-track distance to go S_i <= 0 (the guidance's
    acceptance rule, thesis eq. 3.41; ``via`` says which). Reached in order: reached and
    every earlier target reached no later. ``mission_time_s`` = arrival at the last
    target - first guidance sample; ``path_length_m`` sums the truth steps up to then
    (to the end when not reached); ``path_planned_m`` the polyline length.
    """
    s = TargetStats(waypoints)
    s.add(_mission_frame(state, guidance, tol_s))
    return s.result()


#: Columns of one target's row (``wp`` becomes the index of the waypoint table).
_WAYPOINT_COLUMNS = ["wp", "x_m", "y_m", "watch_radius_m", "reached", "via", "inside_radius",
                     "t_arrival_s", "miss_m", "t_closest_s", "t_advanced_s"]


def _in_order(ok: np.ndarray, arr: np.ndarray) -> np.ndarray:
    """Reached in order: reached (``ok``), every earlier target reached, and arrival
    (``arr``) no earlier than the latest arrival before it."""
    prev_max = np.concatenate([[-np.inf], np.fmax.accumulate(np.where(ok, arr, np.inf))[:-1]])
    return np.logical_and.accumulate(ok) & (arr >= prev_max)
