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

from auvlog.replay.metrics.catalogue import DEG, LEG_METRICS, MODE_DONE, MetricOptions
from auvlog.replay.metrics.signals import _hold_dt, _rms, match_times


def _mission_frame(state: pd.DataFrame, guidance: pd.DataFrame, tol_s: float) -> pd.DataFrame:
    """Truth state rows with the guidance (wp_index, mode, xte_m) of the same t_sim_s."""
    ig, js = match_times(guidance.index, state.index, tol_s)
    t = guidance.index.to_numpy(float)[ig]
    cols: dict[str, np.ndarray] = {
        "wp_index": np.maximum.accumulate(guidance["wp_index"].to_numpy(np.int64)[ig])
        if len(ig) else np.zeros(0, np.int64),
        "mode": guidance["mode"].to_numpy(np.int64)[ig],
        "xte_guid_m": guidance["xte_m"].to_numpy(float)[ig] if "xte_m" in guidance
        else np.full(len(ig), np.nan),
    }
    for c in ("x_m", "y_m", "psi_rad"):
        cols[c] = state[c].to_numpy(float)[js]
    return pd.DataFrame(cols, index=pd.Index(t, name="t_sim_s"))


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
    mf = _mission_frame(state, guidance, tol_s)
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


def _abs_stats(x: np.ndarray, prefix: str) -> dict[str, float]:
    """``<prefix>_rms_m``, ``_max_m``, ``_mean_abs_m``, ``_p95_m`` of |x| (finite samples;
    NaN when there are none)."""
    a = np.abs(x[np.isfinite(x)])
    if len(a) == 0:
        return {f"{prefix}_rms_m": math.nan, f"{prefix}_max_m": math.nan,
                f"{prefix}_mean_abs_m": math.nan, f"{prefix}_p95_m": math.nan}
    return {f"{prefix}_rms_m": float(np.sqrt(np.mean(a * a))), f"{prefix}_max_m": float(a.max()),
            f"{prefix}_mean_abs_m": float(a.mean()),
            f"{prefix}_p95_m": float(np.percentile(a, 95))}


def leg_metrics(
    xt: pd.DataFrame, waypoints: np.ndarray, u0_mps: float,
    opts: MetricOptions = MetricOptions(),
) -> tuple[dict[str, float], pd.DataFrame]:
    """Cross-track metrics over the mission (``xte_*``) and per leg (:data:`LEG_METRICS`).

    ``xt`` from :func:`cross_track`. Durations use a zero-order hold (each sample lasts
    until the next; the last one the median step). Percentiles are numpy's linear
    interpolation. "Settled" drops the first ``leg_settle_s`` of each leg.
    """
    wp = np.asarray(waypoints, dtype=float).reshape(-1, 3)
    t = xt.index.to_numpy(float)
    x = xt["xte_m"].to_numpy(float)
    leg = xt["wp_index"].to_numpy(np.int64)
    vals = _abs_stats(x, "xte")
    if len(t) == 0:
        vals.update(xte_settled_rms_m=math.nan, xte_settled_max_m=math.nan,
                    xte_settled_p95_m=math.nan, xte_guidance_rms_m=math.nan,
                    orbit_legs=math.nan)
        return vals, pd.DataFrame(columns=list(LEG_METRICS))
    dt = _hold_dt(t)
    # a leg's duration runs until the next leg's first sample
    legs, first = np.unique(leg, return_index=True)
    t_start = t[first]
    nxt = np.append(t[first[1:]], t[-1] + dt[-1])
    duration = nxt - t_start
    pos = np.searchsorted(legs, leg)
    since = t - t_start[pos]
    settled = since >= opts.leg_settle_s - 1e-9
    s_stats = _abs_stats(x[settled], "xte_settled")
    vals.update({k: s_stats[k] for k in ("xte_settled_rms_m", "xte_settled_max_m",
                                         "xte_settled_p95_m")})
    vals["xte_guidance_rms_m"] = _rms(xt["xte_guid_m"].to_numpy(float))

    ax = np.abs(x)
    psi_u = np.unwrap(xt["psi_rad"].to_numpy(float)) * DEG
    df = pd.DataFrame({"leg": leg, "ax": ax, "ax2": ax * ax, "psi": psi_u,
                       "sax": np.where(settled, ax, np.nan)})
    g = df.groupby("leg", sort=True)
    length = np.hypot(wp[legs, 0] - wp[legs - 1, 0], wp[legs, 1] - wp[legs - 1, 1])
    nominal = length / u0_mps if u0_mps > 0 else np.full(len(legs), np.nan)
    turn = (g["psi"].max() - g["psi"].min()).to_numpy()
    sax = g["sax"]
    out = pd.DataFrame({
        "t_start_s": t_start,
        "duration_s": duration,
        "length_m": length,
        "nominal_s": nominal,
        "xte_rms_m": np.sqrt(g["ax2"].mean().to_numpy()),
        "xte_max_m": g["ax"].max().to_numpy(),
        "xte_mean_abs_m": g["ax"].mean().to_numpy(),
        "xte_p95_m": g["ax"].quantile(0.95).to_numpy(),
        "xte_settled_rms_m": np.sqrt(
            df.assign(s2=df["sax"] ** 2).groupby("leg")["s2"].mean().to_numpy()),
        "xte_settled_max_m": sax.max().to_numpy(),
        "xte_settled_p95_m": sax.quantile(0.95).to_numpy(),
        "turn_deg": turn,
    }, index=pd.Index(legs, name="leg"))
    out["orbit"] = ((out["turn_deg"] > opts.orbit_turn_deg)
                    | (out["duration_s"] > opts.orbit_time_factor * out["nominal_s"])
                    ).astype(float)
    vals["orbit_legs"] = float(out["orbit"].sum())
    return vals, out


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
    wp = np.asarray(waypoints, dtype=float).reshape(-1, 3)
    mf = _mission_frame(state, guidance, tol_s)
    t = mf.index.to_numpy(float)
    x, y = mf["x_m"].to_numpy(float), mf["y_m"].to_numpy(float)
    wi = mf["wp_index"].to_numpy(np.int64)
    mode = mf["mode"].to_numpy(np.int64)
    n_targets = max(len(wp) - 1, 0)
    done_at = t[np.argmax(mode == MODE_DONE)] if np.any(mode == MODE_DONE) else math.nan
    rows = [_target_row(i, wp, t, x, y, wi, done_at)
            for i in range(1, len(wp))]  # one iteration per waypoint
    tab = pd.DataFrame(rows, columns=_WAYPOINT_COLUMNS).set_index("wp")
    if len(tab):
        tab["reached"] = _in_order(tab["reached"].to_numpy(bool),
                                   tab["t_arrival_s"].to_numpy(float))
    reached = int(tab["reached"].sum()) if len(tab) else 0
    vals: dict[str, float] = {
        "wp_targets": float(n_targets),
        "wp_reached": float(reached),
        "wp_all_reached": float(n_targets > 0 and reached == n_targets),
        "wp_inside_radius": float(tab["inside_radius"].sum()) if len(tab) else 0.0,
        "wp_miss_max_m": float(tab["miss_m"].max()) if len(tab) else math.nan,
        "wp_miss_mean_m": float(tab["miss_m"].mean()) if len(tab) else math.nan,
        "mission_complete": float(np.any(mode == MODE_DONE)),
    }
    t_first = float(t[0]) if len(t) else math.nan
    t_last_arr = (float(tab["t_arrival_s"].iloc[-1])
                  if len(tab) and bool(tab["reached"].iloc[-1]) else math.nan)
    vals["mission_time_s"] = t_last_arr - t_first
    vals.update(_path_values(t, x, y, wp, t_last_arr))
    return vals, tab


#: Columns of one :func:`_target_row` (``wp`` becomes the index of the waypoint table).
_WAYPOINT_COLUMNS = ["wp", "x_m", "y_m", "watch_radius_m", "reached", "via", "inside_radius",
                     "t_arrival_s", "miss_m", "t_closest_s", "t_advanced_s"]


def _target_row(
    i: int, wp: np.ndarray, t: np.ndarray, x: np.ndarray, y: np.ndarray, wi: np.ndarray,
    done_at: float,
) -> tuple[object, ...]:
    """Row :data:`_WAYPOINT_COLUMNS` of target ``i`` within its window of the mission frame
    (``t``, ``x``, ``y``, running-max ``wi`` = wp_index); ``reached`` is not yet in order.

    ``done_at``: first DONE sample (NaN: never), the advance time of the last target,
    which the guidance never moves past.
    """
    a = int(np.searchsorted(wi, i, side="left"))
    b = int(np.searchsorted(wi, i + 2, side="left"))
    adv = int(np.searchsorted(wi, i + 1, side="left"))
    t_adv = float(t[adv]) if adv < len(t) else (done_at if i == len(wp) - 1 else math.nan)
    if b <= a:
        return (i, *wp[i], False, "", False, math.nan, math.nan, math.nan, t_adv)
    xi, yi = x[a:b], y[a:b]
    d = np.hypot(xi - wp[i, 0], yi - wp[i, 1])
    k = int(np.argmin(d))
    dx, dy = wp[i, 0] - wp[i - 1, 0], wp[i, 1] - wp[i - 1, 1]
    L = math.hypot(dx, dy)
    to_go = ((wp[i, 0] - xi) * dx + (wp[i, 1] - yi) * dy) / L if L > 0 else d
    inside = d <= wp[i, 2]
    hit = np.nonzero(inside | (to_go <= 0.0))[0]
    t_arr = float(t[a + hit[0]]) if len(hit) else math.nan
    via = ("" if not len(hit) else "radius" if inside[hit[0]] else "along-track")
    return (i, *wp[i], bool(len(hit)), via, bool(inside.any()), t_arr, float(d[k]),
            float(t[a + k]), t_adv)


def _in_order(ok: np.ndarray, arr: np.ndarray) -> np.ndarray:
    """Reached in order: reached (``ok``), every earlier target reached, and arrival
    (``arr``) no earlier than the latest arrival before it."""
    prev_max = np.concatenate([[-np.inf], np.fmax.accumulate(np.where(ok, arr, np.inf))[:-1]])
    return np.logical_and.accumulate(ok) & (arr >= prev_max)


def _path_values(
    t: np.ndarray, x: np.ndarray, y: np.ndarray, wp: np.ndarray, t_last_arr: float
) -> dict[str, float]:
    """``path_length_m`` (truth steps up to the last arrival, to the end when NaN),
    ``path_planned_m`` (the waypoint polyline) and their ratio."""
    stop = np.searchsorted(t, t_last_arr, side="right") if math.isfinite(t_last_arr) else len(t)
    path = float(np.sum(np.hypot(np.diff(x[:stop]), np.diff(y[:stop])))) if stop > 1 else 0.0
    planned = float(np.sum(np.hypot(np.diff(wp[:, 0]), np.diff(wp[:, 1])))) if len(wp) else 0.0
    return {"path_length_m": path, "path_planned_m": planned,
            "path_ratio": path / planned if planned > 0 else math.nan}
