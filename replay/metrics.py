"""Run metrics from the MCAP files of a SIL run folder, computed with pandas/numpy.

Everything here is read from ``plant.mcap`` and ``controller.mcap`` (plus the manifest the
launcher stores in them, or ``manifest.json`` next to them): truth from ``/plant/state``,
commands and guidance from ``/controller/*``. Never from in-memory state. The definitions
(formula, unit, channels) are in ``docs/metrics.md``; the names carry their unit
(``xte_rms_m``, ``heading_settle_s``, ``rudder_sat_frac``, ...). Angles are reported in
degrees, errors wrapped to +/-180 deg.

Entry points:

* :func:`compute` ``(run_dir) -> RunMetrics`` (``.values`` is the flat name -> float dict,
  ``.segments`` / ``.legs`` / ``.waypoints`` the per reference segment / per leg / per
  waypoint tables, ``.warnings`` what could not be evaluated),
* :func:`format_metrics` ``(results, fmt)``: table, markdown, json or csv, one column per run
  and differences against the first,
* :func:`parse_check`, :func:`load_limits`, :func:`check_limits`: ``--check`` / limits TOML.

The pure functions (``heading_*``, ``cross_track``, ``leg_metrics``, ``waypoint_metrics``,
``rudder_metrics``, ``mode_metrics``, ``observer_metrics``, ``link_metrics``) take
DataFrames with the channel column names, indexed by ``t_sim_s`` (s), and are vectorised
(no Python loop per sample; at most one per waypoint or segment).
"""

from __future__ import annotations

import json
import math
import operator
import os
import re
import tomllib
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

__all__ = [
    "LEG_METRICS",
    "METRICS",
    "SEGMENT_METRICS",
    "WAYPOINT_METRICS",
    "Limit",
    "MetricOptions",
    "MetricsError",
    "RunInputs",
    "RunMetrics",
    "check_limits",
    "compute",
    "compute_inputs",
    "cross_track",
    "format_metrics",
    "heading_error",
    "heading_metrics",
    "heading_segment_metrics",
    "leg_metrics",
    "link_metrics",
    "load_limits",
    "load_run",
    "match_times",
    "mode_metrics",
    "observer_metrics",
    "parse_check",
    "rudder_metrics",
    "segments_from_breakpoints",
    "segments_from_command",
    "settling_time",
    "waypoint_metrics",
    "wrap_rad",
]

DEG = 180.0 / math.pi
#: ``auvlog.Guidance.Mode`` numbers (auvlog/proto/auvlog.proto).
MODE_HEADING, MODE_LOS, MODE_CTE, MODE_DONE = 1, 2, 3, 4

#: Topics the metrics read (the raw ``/…/mavlink`` traffic and poses are not decoded).
TOPICS: tuple[str, ...] = (
    "/plant/state", "/plant/latency", "/plant/link", "/plant/events",
    "/controller/command", "/controller/guidance", "/controller/estimate",
    "/controller/mission", "/controller/link", "/controller/events",
)


class MetricsError(ValueError):
    """A run folder the metrics cannot be computed for; the message is one line."""


# --------------------------------------------------------------------------------------
# catalogue: name -> (unit, meaning). docs/metrics.md has the formulas and channels.

METRICS: dict[str, tuple[str, str]] = {
    # run
    "duration_s": ("s", "sim-time span of /plant/state used (common span of both files)"),
    "dt_s": ("s", "median plant step"),
    # heading
    "heading_err_rms_deg": ("deg", "RMS of wrap(psi_ref - psi)"),
    "heading_err_max_deg": ("deg", "max |wrap(psi_ref - psi)|"),
    "heading_iae_deg_s": ("deg s", "integral of |e| dt"),
    "heading_ise_deg2_s": ("deg^2 s", "integral of e^2 dt"),
    "heading_itae_deg_s2": ("deg s^2", "sum over segments of integral (t - t0) |e| dt"),
    "heading_overshoot_deg": ("deg", "largest overshoot over the step segments"),
    "heading_overshoot_pct": ("%", "largest overshoot over the step segments, % of the step"),
    "heading_settle_s": ("s", "largest settling time over the step segments (NaN: one "
                              "never settled)"),
    "heading_ss_err_deg": ("deg", "steady-state error (mean e over the last window) of the "
                                  "last segment"),
    "heading_segments": ("count", "reference segments"),
    # cross-track
    "xte_rms_m": ("m", "RMS truth cross-track error over the mission"),
    "xte_max_m": ("m", "max |cross-track error| over the mission"),
    "xte_mean_abs_m": ("m", "mean |cross-track error| over the mission"),
    "xte_p95_m": ("m", "95th percentile of |cross-track error| over the mission"),
    "xte_settled_rms_m": ("m", "RMS cross-track error after the first leg_settle_s of "
                               "each leg"),
    "xte_settled_max_m": ("m", "max |cross-track error| after the settling window"),
    "xte_settled_p95_m": ("m", "95th percentile of |xte| after the settling window"),
    "xte_guidance_rms_m": ("m", "RMS of the controller's own xte_m (measured position)"),
    # waypoints
    "wp_targets": ("count", "target waypoints (mission waypoints after the start point)"),
    "wp_reached": ("count", "target waypoints reached in order (inside the watch radius or "
                            "passed along the track)"),
    "wp_all_reached": ("bool", "1 when every target waypoint was reached in order"),
    "wp_inside_radius": ("count", "target waypoints whose watch circle the truth entered"),
    "wp_miss_max_m": ("m", "largest closest-approach distance over the targets"),
    "wp_miss_mean_m": ("m", "mean closest-approach distance over the targets"),
    "mission_complete": ("bool", "1 when the guidance reached DONE"),
    "mission_time_s": ("s", "arrival at the last waypoint - start of guidance"),
    "path_length_m": ("m", "truth path travelled during the mission"),
    "path_planned_m": ("m", "length of the waypoint polyline"),
    "path_ratio": ("-", "path_length_m / path_planned_m"),
    "orbit_legs": ("count", "legs flagged as orbiting (turn > orbit_turn_deg or time > "
                            "orbit_time_factor x nominal)"),
    # rudder
    "rudder_rms_deg": ("deg", "RMS of the actual rudder"),
    "rudder_max_deg": ("deg", "max |actual rudder|"),
    "rudder_limit_deg": ("deg", "rudder limit of the run (NaN: no saturation)"),
    "rudder_rate_limit_deg_s": ("deg/s", "rudder rate limit of the run (NaN: none)"),
    "rudder_sat_frac": ("-", "fraction of samples with |rudder| >= limit - sat_tol_deg"),
    "rudder_rate_lim_frac": ("-", "fraction of steps with |rudder rate| >= rate limit - "
                                  "rate_tol_deg_s"),
    "rudder_rate_max_deg_s": ("deg/s", "max |rudder rate|"),
    "rudder_tv_deg": ("deg", "total variation sum |delta_k - delta_k-1|"),
    "rudder_chatter_per_min": ("1/min", "sign changes of the rudder rate per minute"),
    "rudder_nominal_rms_deg": ("deg", "RMS of the nominal (equivalent/linear) part"),
    "rudder_nominal_max_deg": ("deg", "max |nominal part|"),
    "rudder_switching_rms_deg": ("deg", "RMS of the switching part"),
    "rudder_switching_max_deg": ("deg", "max |switching part|"),
    "rudder_switching_share": ("-", "sum |switching| / (sum |nominal| + sum |switching|)"),
    "rudder_cmd_max_deg": ("deg", "max |total command| (before saturation)"),
    # modes
    "mode_switches": ("count", "LOS <-> CTE switches"),
    "mode_los_time_s": ("s", "time in LOS"),
    "mode_cte_time_s": ("s", "time in CTE"),
    "mode_los_frac": ("-", "fraction of the mission time in LOS"),
    "mode_los_episodes": ("count", "LOS episodes"),
    "mode_cte_episodes": ("count", "CTE episodes"),
    "mode_los_dwell_mean_s": ("s", "mean LOS dwell"),
    "mode_los_dwell_max_s": ("s", "longest LOS dwell"),
    "mode_cte_dwell_mean_s": ("s", "mean CTE dwell"),
    "mode_cte_dwell_min_s": ("s", "shortest CTE dwell"),
    # observer
    "obs_v_err_rms_mps": ("m/s", "RMS of v - v_hat"),
    "obs_r_err_rms_deg_s": ("deg/s", "RMS of r - r_hat"),
    "obs_psi_err_rms_deg": ("deg", "RMS of wrap(psi - psi_hat)"),
    "obs_psi_err_max_deg": ("deg", "max |wrap(psi - psi_hat)|"),
    "obs_converge_s": ("s", "last time |psi - psi_hat| exceeds observer_band_deg (NaN: "
                            "still outside at the end)"),
    # link
    "link_plant_tx_packets": ("count", "MAVLink packets sent by the plant"),
    "link_plant_rx_packets": ("count", "MAVLink packets accepted by the plant"),
    "link_controller_tx_packets": ("count", "MAVLink packets sent by the controller"),
    "link_controller_rx_packets": ("count", "MAVLink packets accepted by the controller"),
    "link_lost_to_controller": ("count", "plant->controller packets lost (by sequence)"),
    "link_lost_to_plant": ("count", "controller->plant packets lost (by sequence)"),
    "link_bad_crc": ("count", "packets dropped for a bad CRC (both sides)"),
    "link_bad_signature": ("count", "packets dropped for a bad signature (both sides)"),
    "latency_p50_ms": ("ms", "median loop latency (realtime mode; NaN in lockstep)"),
    "latency_p99_ms": ("ms", "99th percentile loop latency"),
    "latency_max_ms": ("ms", "largest loop latency"),
    "sim_steps_per_s": ("1/s", "plant steps per wall second (/plant/state wall_time_ns)"),
    "realtime_factor": ("-", "sim seconds per wall second"),
}

#: Columns of :attr:`RunMetrics.segments` (also flattened as ``seg<i>.<name>``).
SEGMENT_METRICS: dict[str, tuple[str, str]] = {
    "t0_s": ("s", "segment start"),
    "t1_s": ("s", "segment end"),
    "ref_deg": ("deg", "reference at the segment start"),
    "step_deg": ("deg", "ref - psi at the segment start (the heading change to make)"),
    "band_deg": ("deg", "settling band max(settle_frac |step|, settle_min_deg)"),
    "err_rms_deg": ("deg", "RMS heading error"),
    "err_max_deg": ("deg", "max |heading error|"),
    "iae_deg_s": ("deg s", "integral |e| dt"),
    "ise_deg2_s": ("deg^2 s", "integral e^2 dt"),
    "itae_deg_s2": ("deg s^2", "integral (t - t0) |e| dt"),
    "overshoot_deg": ("deg", "max of (psi - ref) sign(step), >= 0 (constant segments)"),
    "overshoot_pct": ("%", "overshoot_deg / |step| (step segments)"),
    "settle_s": ("s", "settling time after t0 (constant segments)"),
    "ss_err_deg": ("deg", "mean e over the last ss_window_s of the segment"),
}

#: Columns of :attr:`RunMetrics.legs` (flattened as ``leg<i>.<name>``; leg i ends at wp i).
LEG_METRICS: dict[str, tuple[str, str]] = {
    "t_start_s": ("s", "leg start"),
    "duration_s": ("s", "leg duration"),
    "length_m": ("m", "leg length |wp_i - wp_i-1|"),
    "nominal_s": ("s", "length_m / u0"),
    "xte_rms_m": ("m", "RMS cross-track error"),
    "xte_max_m": ("m", "max |xte|"),
    "xte_mean_abs_m": ("m", "mean |xte|"),
    "xte_p95_m": ("m", "95th percentile |xte|"),
    "xte_settled_rms_m": ("m", "RMS xte after the first leg_settle_s"),
    "xte_settled_max_m": ("m", "max |xte| after the first leg_settle_s"),
    "xte_settled_p95_m": ("m", "95th percentile |xte| after the first leg_settle_s"),
    "turn_deg": ("deg", "max - min of the unwrapped heading during the leg"),
    "orbit": ("bool", "turn_deg > orbit_turn_deg or duration_s > orbit_time_factor nominal_s"),
}

#: Columns of :attr:`RunMetrics.waypoints` (flattened as ``wp<i>.<name>``).
WAYPOINT_METRICS: dict[str, tuple[str, str]] = {
    "reached": ("bool", "reached in order (inside the watch radius or passed along-track)"),
    "inside_radius": ("bool", "the truth position entered the watch circle"),
    "t_arrival_s": ("s", "first time inside the watch radius or past it along the track"),
    "miss_m": ("m", "closest approach of the truth position"),
    "t_closest_s": ("s", "time of the closest approach"),
    "t_advanced_s": ("s", "time the guidance moved past the waypoint"),
}


@dataclass(frozen=True)
class MetricOptions:
    """Tunable parts of the definitions (docs/metrics.md)."""

    settle_frac: float = 0.02
    """settling band as a fraction of |step|."""
    settle_min_deg: float = 0.5
    """lower bound of the settling band (deg): band = max(settle_frac |step|, this)."""
    ss_window_s: float = 5.0
    """steady-state error: mean over the last ss_window_s (s) of a segment."""
    leg_settle_s: float = 10.0
    """settled cross-track metrics skip the first leg_settle_s (s) of each leg."""
    orbit_turn_deg: float = 360.0
    """a leg whose heading turns more than this (deg) is an orbit."""
    orbit_time_factor: float = 3.0
    """... or that takes more than this times its nominal time."""
    sat_tol_deg: float = 0.01
    """saturated: |rudder| >= limit - sat_tol_deg (deg)."""
    rate_tol_deg_s: float = 0.01
    """rate-limited: |rudder rate| >= rate limit - rate_tol_deg_s (deg/s)."""
    chatter_rate_deg_s: float = 0.1
    """rudder rates below this (deg/s) have no sign: a held rudder, or the ~1e-3 deg
    wobble that float32 positions on the wire cause, is not chattering."""
    observer_band_deg: float = 0.01
    """observer converged once |psi - psi_hat| stays within this (deg)."""
    match_tol_s: float = 1e-6
    """two samples are "at the same t_sim_s" within this (s)."""


# --------------------------------------------------------------------------------------
# small vectorised helpers


def wrap_rad(a: Any) -> np.ndarray:
    """Angles (rad) wrapped to (-pi, pi] (vectorised)."""
    a = np.asarray(a, dtype=float)
    return math.pi - np.remainder(math.pi - a, 2 * math.pi)


def match_times(
    t_left: Any, t_right: Any, tol_s: float = 1e-6
) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j) with ``|t_left[i] - t_right[j]| <= tol_s`` (nearest j).

    ``t_right`` must be sorted ascending. Rows of ``t_left`` without a partner are dropped.
    """
    tl = np.asarray(t_left, dtype=float)
    tr = np.asarray(t_right, dtype=float)
    if len(tl) == 0 or len(tr) == 0:
        e = np.zeros(0, dtype=np.intp)
        return e, e
    j = np.searchsorted(tr, tl)
    j0 = np.clip(j - 1, 0, len(tr) - 1)
    j1 = np.clip(j, 0, len(tr) - 1)
    pick = np.where(np.abs(tr[j1] - tl) < np.abs(tr[j0] - tl), j1, j0)
    ok = np.abs(tr[pick] - tl) <= tol_s
    return np.nonzero(ok)[0], pick[ok]


def _rms(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if len(x) else math.nan


def _absmax(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.max(np.abs(x))) if len(x) else math.nan


def _trapz(t: np.ndarray, f: np.ndarray) -> float:
    if len(t) < 2:
        return 0.0 if len(t) else math.nan
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t)))


def _hold_dt(t: np.ndarray) -> np.ndarray:
    """Per-sample durations for a zero-order hold: t[k+1] - t[k], the last one the median."""
    if len(t) == 0:
        return np.zeros(0)
    if len(t) == 1:
        return np.zeros(1)
    d = np.diff(t)
    return np.append(d, np.median(d))


def settling_time(
    t: np.ndarray, abs_err: np.ndarray, band: float, t0: float | None = None
) -> float:
    """Time after ``t0`` (s) from which ``abs_err`` stays within ``band``.

    The crossing after the last sample outside the band is interpolated linearly between
    that sample and the next. 0 when never outside, NaN when the last sample is outside.
    Used for the heading settling time and the observer convergence time.
    """
    t = np.asarray(t, dtype=float)
    a = np.asarray(abs_err, dtype=float)
    if len(t) == 0:
        return math.nan
    t0 = float(t[0]) if t0 is None else t0
    out = np.nonzero(a > band)[0]
    if len(out) == 0:
        return 0.0
    k = int(out[-1])
    if k == len(t) - 1:
        return math.nan
    frac = (a[k] - band) / (a[k] - a[k + 1]) if a[k] != a[k + 1] else 1.0
    return float(t[k] + frac * (t[k + 1] - t[k]) - t0)


# --------------------------------------------------------------------------------------
# heading


def heading_error(command: pd.DataFrame, state: pd.DataFrame, tol_s: float = 1e-6
                  ) -> pd.DataFrame:
    """Truth heading aligned to the command's reference on ``t_sim_s``.

    ``command``: /controller/command (``psi_ref_rad``); ``state``: /plant/state
    (``psi_rad``). Returns a frame indexed by t_sim_s (s) with ``psi_ref_rad``, ``psi_rad``
    and ``err_rad`` = wrap(psi_ref - psi) in (-pi, pi].
    """
    ic, js = match_times(command.index, state.index, tol_s)
    ref = command["psi_ref_rad"].to_numpy(float)[ic]
    psi = state["psi_rad"].to_numpy(float)[js]
    out = pd.DataFrame({"psi_ref_rad": ref, "psi_rad": psi, "err_rad": wrap_rad(ref - psi)},
                       index=pd.Index(command.index.to_numpy(float)[ic], name="t_sim_s"))
    return out[np.isfinite(out["psi_ref_rad"].to_numpy())]


SEG_COLUMNS = ["t0_s", "t1_s", "kind", "ref_deg", "ref_end_deg"]


def segments_from_breakpoints(
    breakpoints: Sequence[Sequence[float]], t_end_s: float, psi0_deg: float = 0.0,
    t_start_s: float = 0.0,
) -> pd.DataFrame:
    """Reference segments from the manifest's ``[[t_s, psi_deg], ...]`` breakpoints.

    Boundaries are the distinct breakpoint times (and ``t_start_s``); segment j runs from
    boundary j to the next (the last to ``t_end_s``). ``kind``: ``ramp`` when the
    reference changes inside it, ``step`` when it jumps at t0 (a repeated time, or at the
    start a reference away from the initial heading ``psi0_deg``), else ``hold``.
    Columns :data:`SEG_COLUMNS` (deg, s).
    """
    ts = np.array([float(p[0]) for p in breakpoints])
    ps = np.array([float(p[1]) for p in breakpoints])
    if len(ts) == 0:
        return pd.DataFrame(columns=SEG_COLUMNS)
    bounds = np.unique(np.concatenate([[t_start_s], ts[ts > t_start_s]]))
    bounds = bounds[bounds < t_end_s] if np.any(bounds < t_end_s) else bounds[:1]
    rows = []
    for j, t0 in enumerate(bounds):  # one iteration per segment
        t1 = float(bounds[j + 1]) if j + 1 < len(bounds) else float(t_end_s)
        upto = ps[ts <= t0]
        start = float(upto[-1]) if len(upto) else float(ps[0])
        at_t1 = ps[ts == t1]
        end = float(at_t1[0]) if j + 1 < len(bounds) and len(at_t1) else start
        at_t0 = ps[ts == t0]
        # just before t0: the initial heading at the start, else the left-hand value
        before = psi0_deg if j == 0 else (float(at_t0[0]) if len(at_t0) else start)
        jump = abs(float(wrap_rad((start - before) / DEG)) * DEG) > 1e-6
        kind = "ramp" if abs(end - start) > 1e-9 else ("step" if jump else "hold")
        rows.append((float(t0), t1, kind, start, end))
    return pd.DataFrame(rows, columns=SEG_COLUMNS)


def segments_from_command(
    command: pd.DataFrame, psi0_deg: float = 0.0, jump_deg: float = 1e-4,
    rate_tol_deg_s: float = 1e-6,
) -> pd.DataFrame:
    """Reference segments from changes of ``psi_ref_rad`` / ``psi_ref_rate_radps``.

    A new segment starts at a sample where the reference jumps by more than ``jump_deg``
    or its rate changes by more than ``rate_tol_deg_s``. Same columns as
    :func:`segments_from_breakpoints`.
    """
    t = command.index.to_numpy(float)
    if len(t) == 0:
        return pd.DataFrame(columns=SEG_COLUMNS)
    ref = command["psi_ref_rad"].to_numpy(float) * DEG
    if "psi_ref_rate_radps" in command:
        rate = np.nan_to_num(command["psi_ref_rate_radps"].to_numpy(float) * DEG)
    else:
        rate = np.zeros_like(ref)
    dref = np.abs(wrap_rad(np.diff(ref) / DEG) * DEG)
    drate = np.abs(np.diff(rate))
    starts = np.concatenate([[0], 1 + np.nonzero((dref > jump_deg + np.abs(rate[1:]) *
                                                  np.diff(t) * 1.5)
                                                 | (drate > rate_tol_deg_s))[0]])
    ends = np.append(starts[1:], len(t))
    t0 = t[starts]
    t1 = np.append(t[starts[1:]], t[-1])
    start_ref = ref[starts]
    end_ref = ref[ends - 1]
    # the previous sample carried forward along its own rate (a ramp ending is no step)
    prev = starts[1:] - 1
    before = np.concatenate([[psi0_deg], ref[prev] + rate[prev] * (t[starts[1:]] - t[prev])])
    jump = np.abs(wrap_rad((start_ref - before) / DEG) * DEG) > jump_deg
    ramp = np.abs(rate[starts]) > rate_tol_deg_s
    kind = np.where(ramp, "ramp", np.where(jump, "step", "hold"))
    return pd.DataFrame({"t0_s": t0, "t1_s": t1, "kind": kind, "ref_deg": start_ref,
                         "ref_end_deg": end_ref})


def _segment_ids(t: np.ndarray, t0: np.ndarray) -> np.ndarray:
    return np.searchsorted(np.asarray(t0, float) - 1e-9, t, side="right") - 1


def heading_segment_metrics(
    err: pd.DataFrame, segments: pd.DataFrame, opts: MetricOptions = MetricOptions()
) -> pd.DataFrame:
    """Per-segment heading metrics (:data:`SEGMENT_METRICS`) from :func:`heading_error`.

    e = wrap(psi_ref - psi) in deg; integrals by the trapezoid rule within a segment;
    overshoot/settling only on constant (step/hold) segments, measured from the boundary
    time t0 with band = max(settle_frac |step|, settle_min_deg), step = ref - psi at the
    segment's first sample.
    """
    cols = ["kind", *SEGMENT_METRICS]
    nseg = len(segments)
    if nseg == 0 or len(err) == 0:
        return pd.DataFrame(columns=cols)
    t = err.index.to_numpy(float)
    e = err["err_rad"].to_numpy(float) * DEG
    ae = np.abs(e)
    seg = _segment_ids(t, segments["t0_s"].to_numpy(float))
    keep = seg >= 0
    t, e, ae, seg = t[keep], e[keep], ae[keep], seg[keep]
    first = np.searchsorted(seg, np.arange(nseg), side="left")
    last = np.searchsorted(seg, np.arange(nseg), side="right") - 1
    has = last >= first
    t0 = segments["t0_s"].to_numpy(float)
    kinds = segments["kind"].to_numpy()
    step = np.full(nseg, np.nan)
    step[has] = e[first[has]]
    const = kinds != "ramp"
    band = np.maximum(opts.settle_frac * np.abs(step), opts.settle_min_deg)

    rms, emax, over, iae, ise, itae, settle, ss = (np.full(nseg, np.nan) for _ in range(8))
    for j in np.nonzero(has)[0]:  # one iteration per segment, vectorised inside
        sl = slice(first[j], last[j] + 1)
        tj, ej, aj = t[sl], e[sl], ae[sl]
        rms[j] = _rms(ej)
        emax[j] = float(aj.max())
        over[j] = max(0.0, float(np.max(-ej * np.sign(step[j]))))
        iae[j] = _trapz(tj, aj) if len(tj) > 1 else 0.0
        ise[j] = _trapz(tj, ej * ej) if len(tj) > 1 else 0.0
        itae[j] = _trapz(tj, (tj - t0[j]) * aj) if len(tj) > 1 else 0.0
        settle[j] = settling_time(tj, aj, band[j], t0[j])
        ss[j] = float(np.mean(ej[tj >= tj[-1] - opts.ss_window_s - 1e-9]))

    nan = np.full(nseg, np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        pct = np.where(kinds == "step", 100.0 * over / np.abs(step), nan)
    out = pd.DataFrame({
        "kind": kinds,
        "t0_s": t0,
        "t1_s": segments["t1_s"].to_numpy(float),
        "ref_deg": segments["ref_deg"].to_numpy(float),
        "step_deg": np.where(const, step, nan),
        "band_deg": np.where(const, band, nan),
        "err_rms_deg": rms,
        "err_max_deg": emax,
        "iae_deg_s": np.where(has, iae, nan),
        "ise_deg2_s": np.where(has, ise, nan),
        "itae_deg_s2": np.where(has, itae, nan),
        "overshoot_deg": np.where(const & has, over, nan),
        "overshoot_pct": pct,
        "settle_s": np.where(const & has, settle, nan),
        "ss_err_deg": ss,
    })
    out.index.name = "segment"
    return out


def heading_metrics(
    err: pd.DataFrame, segments: pd.DataFrame | None, opts: MetricOptions = MetricOptions()
) -> tuple[dict[str, float], pd.DataFrame]:
    """Run-level heading metrics (``heading_*``) and the per-segment table.

    Over the whole run: RMS, max |e|, IAE, ISE (trapezoid over all samples); ITAE is the
    sum of the segments' ITAE (time from each segment start). Overshoot and settling are
    the largest over the ``step`` segments; the steady-state error is the last segment's.
    """
    t = err.index.to_numpy(float)
    e = err["err_rad"].to_numpy(float) * DEG
    vals: dict[str, float] = {
        "heading_err_rms_deg": _rms(e),
        "heading_err_max_deg": _absmax(e),
        "heading_iae_deg_s": _trapz(t, np.abs(e)),
        "heading_ise_deg2_s": _trapz(t, e * e),
    }
    segs = (heading_segment_metrics(err, segments, opts) if segments is not None
            else pd.DataFrame(columns=["kind", *SEGMENT_METRICS]))
    steps = segs[segs["kind"] == "step"] if len(segs) else segs
    vals["heading_itae_deg_s2"] = (float(segs["itae_deg_s2"].sum()) if len(segs)
                                   else math.nan)
    vals["heading_segments"] = float(len(segs))
    if len(steps):
        vals["heading_overshoot_deg"] = float(steps["overshoot_deg"].max())
        vals["heading_overshoot_pct"] = float(steps["overshoot_pct"].max())
        st = steps["settle_s"].to_numpy(float)
        vals["heading_settle_s"] = math.nan if np.isnan(st).any() else float(st.max())
    else:
        vals.update(heading_overshoot_deg=math.nan, heading_overshoot_pct=math.nan,
                    heading_settle_s=math.nan)
    vals["heading_ss_err_deg"] = float(segs["ss_err_deg"].iloc[-1]) if len(segs) else math.nan
    return vals, segs


# --------------------------------------------------------------------------------------
# waypoint missions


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
    rows = []
    done_at = t[np.argmax(mode == MODE_DONE)] if np.any(mode == MODE_DONE) else math.nan
    for i in range(1, len(wp)):  # one iteration per waypoint
        a = int(np.searchsorted(wi, i, side="left"))
        b = int(np.searchsorted(wi, i + 2, side="left"))
        adv = int(np.searchsorted(wi, i + 1, side="left"))
        t_adv = float(t[adv]) if adv < len(t) else (done_at if i == len(wp) - 1 else math.nan)
        if b <= a:
            rows.append((i, *wp[i], False, "", False, math.nan, math.nan, math.nan, t_adv))
            continue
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
        rows.append((i, *wp[i], bool(len(hit)), via, bool(inside.any()), t_arr, float(d[k]),
                     float(t[a + k]), t_adv))
    tab = pd.DataFrame(rows, columns=["wp", "x_m", "y_m", "watch_radius_m", "reached", "via",
                                      "inside_radius", "t_arrival_s", "miss_m", "t_closest_s",
                                      "t_advanced_s"])
    tab = tab.set_index("wp")
    if len(tab):
        arr = tab["t_arrival_s"].to_numpy(float)
        ok = tab["reached"].to_numpy(bool)
        prev_max = np.concatenate([[-np.inf], np.fmax.accumulate(np.where(ok, arr, np.inf))[:-1]])
        in_order = np.logical_and.accumulate(ok) & (arr >= prev_max)
        tab["reached"] = in_order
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
    stop = np.searchsorted(t, t_last_arr, side="right") if math.isfinite(t_last_arr) else len(t)
    path = float(np.sum(np.hypot(np.diff(x[:stop]), np.diff(y[:stop])))) if stop > 1 else 0.0
    planned = float(np.sum(np.hypot(np.diff(wp[:, 0]), np.diff(wp[:, 1])))) if len(wp) else 0.0
    vals["path_length_m"] = path
    vals["path_planned_m"] = planned
    vals["path_ratio"] = path / planned if planned > 0 else math.nan
    return vals, tab


# --------------------------------------------------------------------------------------
# rudder, modes, observer, link


def rudder_metrics(
    state: pd.DataFrame, command: pd.DataFrame | None, limit_rad: float | None,
    rate_limit_radps: float | None, opts: MetricOptions = MetricOptions(),
) -> dict[str, float]:
    """Rudder usage (``rudder_*``) from the actual rudder ``/plant/state rudder_rad`` and
    the parts of ``/controller/command`` (nominal = linear/equivalent, switching).

    Rate = diff(delta) / diff(t); chattering = sign changes of the rate (rates below
    ``chatter_rate_deg_s`` carry no sign) per minute of the span; saturation / rate-limit
    fractions are 0 without a limit.
    """
    t = state.index.to_numpy(float)
    d = state["rudder_rad"].to_numpy(float) * DEG
    vals: dict[str, float] = {"rudder_rms_deg": _rms(d), "rudder_max_deg": _absmax(d)}
    lim = limit_rad * DEG if limit_rad is not None else math.nan
    rl = rate_limit_radps * DEG if rate_limit_radps is not None else math.nan
    vals["rudder_limit_deg"] = lim
    vals["rudder_rate_limit_deg_s"] = rl
    vals["rudder_sat_frac"] = (float(np.mean(np.abs(d) >= lim - opts.sat_tol_deg))
                               if math.isfinite(lim) and len(d) else 0.0)
    dd = np.diff(d)
    dtt = np.diff(t)
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = dd / dtt
    vals["rudder_rate_max_deg_s"] = _absmax(rate) if len(rate) else math.nan
    vals["rudder_rate_lim_frac"] = (float(np.mean(np.abs(rate) >= rl - opts.rate_tol_deg_s))
                                    if math.isfinite(rl) and len(rate) else 0.0)
    vals["rudder_tv_deg"] = float(np.sum(np.abs(dd))) if len(dd) else 0.0
    s = np.sign(rate[np.abs(rate) > opts.chatter_rate_deg_s])
    changes = int(np.count_nonzero(s[1:] != s[:-1])) if len(s) > 1 else 0
    span = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    vals["rudder_chatter_per_min"] = changes / (span / 60.0) if span > 0 else math.nan
    if command is not None and len(command):
        nom = command["nominal_rad"].to_numpy(float) * DEG
        sw = command["switching_rad"].to_numpy(float) * DEG
        vals["rudder_nominal_rms_deg"] = _rms(nom)
        vals["rudder_nominal_max_deg"] = _absmax(nom)
        vals["rudder_switching_rms_deg"] = _rms(sw)
        vals["rudder_switching_max_deg"] = _absmax(sw)
        tot = np.nansum(np.abs(nom)) + np.nansum(np.abs(sw))
        vals["rudder_switching_share"] = float(np.nansum(np.abs(sw)) / tot) if tot > 0 else 0.0
        vals["rudder_cmd_max_deg"] = _absmax(command["total_rad"].to_numpy(float) * DEG)
    return vals


def mode_metrics(guidance: pd.DataFrame) -> dict[str, float]:
    """LOS/CTE activity from ``/controller/guidance mode`` (LOS = 2, CTE = 3, DONE = 4).

    Each sample lasts until the next (the last one the median step); an episode is a run
    of equal mode, its dwell the sum of its samples' durations. DONE samples are not part
    of the mission time; a switch is a change LOS -> CTE or CTE -> LOS.
    """
    t = guidance.index.to_numpy(float)
    m = guidance["mode"].to_numpy(np.int64)
    dt = _hold_dt(t)
    keep = m != MODE_DONE
    t, m, dt = t[keep], m[keep], dt[keep]
    vals: dict[str, float] = {}
    if len(m) == 0:
        return {k: math.nan for k in METRICS if k.startswith("mode_")}
    new = np.concatenate([[True], m[1:] != m[:-1]])
    run_id = np.cumsum(new) - 1
    run_mode = m[new]
    dwell = np.bincount(run_id, weights=dt)
    pair = np.stack([run_mode[:-1], run_mode[1:]], axis=1) if len(run_mode) > 1 else (
        np.zeros((0, 2), np.int64))
    sw = np.isin(pair[:, 0], (MODE_LOS, MODE_CTE)) & np.isin(pair[:, 1], (MODE_LOS, MODE_CTE))
    vals["mode_switches"] = float(np.count_nonzero(sw))
    total = float(dt.sum())
    for name, code in (("los", MODE_LOS), ("cte", MODE_CTE)):
        dw = dwell[run_mode == code]
        vals[f"mode_{name}_time_s"] = float(dw.sum())
        vals[f"mode_{name}_episodes"] = float(len(dw))
        vals[f"mode_{name}_dwell_mean_s"] = float(dw.mean()) if len(dw) else math.nan
        vals[f"mode_{name}_dwell_max_s"] = float(dw.max()) if len(dw) else math.nan
        vals[f"mode_{name}_dwell_min_s"] = float(dw.min()) if len(dw) else math.nan
    vals["mode_los_frac"] = vals["mode_los_time_s"] / total if total > 0 else math.nan
    return {k: v for k, v in vals.items() if k in METRICS}


def observer_metrics(
    estimate: pd.DataFrame, state: pd.DataFrame, opts: MetricOptions = MetricOptions()
) -> dict[str, float]:
    """Estimation errors ``/plant/state`` truth minus ``/controller/estimate`` on t_sim_s.

    v - v_hat (m/s), r - r_hat (deg/s), wrap(psi - psi_hat) (deg); convergence time =
    :func:`settling_time` of |psi - psi_hat| with band ``observer_band_deg`` from the first
    estimate sample.
    """
    ie, js = match_times(estimate.index, state.index, opts.match_tol_s)
    t = estimate.index.to_numpy(float)[ie]
    ev = state["v_mps"].to_numpy(float)[js] - estimate["v_hat_mps"].to_numpy(float)[ie]
    er = (state["r_radps"].to_numpy(float)[js]
          - estimate["r_hat_radps"].to_numpy(float)[ie]) * DEG
    ep = wrap_rad(state["psi_rad"].to_numpy(float)[js]
                  - estimate["psi_hat_rad"].to_numpy(float)[ie]) * DEG
    return {
        "obs_v_err_rms_mps": _rms(ev),
        "obs_r_err_rms_deg_s": _rms(er),
        "obs_psi_err_rms_deg": _rms(ep),
        "obs_psi_err_max_deg": _absmax(ep),
        "obs_converge_s": settling_time(t, np.abs(ep), opts.observer_band_deg)
        if len(t) else math.nan,
    }


def link_metrics(
    plant_link: pd.DataFrame | None, controller_link: pd.DataFrame | None,
    latency: pd.DataFrame | None, state: pd.DataFrame | None,
) -> dict[str, float]:
    """Link counters (last ``/plant/link`` and ``/controller/link`` sample), loop latency
    percentiles (``/plant/latency``, ms) and plant steps per wall second (``/plant/state``
    ``wall_time_ns``: (n - 1) / (last - first))."""
    nan = math.nan

    def last(df: pd.DataFrame | None, col: str) -> float:
        if df is None or len(df) == 0 or col not in df:
            return nan
        return float(df[col].iloc[-1])

    vals: dict[str, float] = {
        "link_plant_tx_packets": last(plant_link, "tx_packets"),
        "link_plant_rx_packets": last(plant_link, "rx_packets"),
        "link_controller_tx_packets": last(controller_link, "tx_packets"),
        "link_controller_rx_packets": last(controller_link, "rx_packets"),
        "link_lost_to_controller": last(controller_link, "lost_by_sequence"),
        "link_lost_to_plant": last(plant_link, "lost_by_sequence"),
        "link_bad_crc": float(np.nansum([last(plant_link, "bad_crc"),
                                         last(controller_link, "bad_crc")])),
        "link_bad_signature": float(np.nansum([last(plant_link, "bad_signature"),
                                               last(controller_link, "bad_signature")])),
    }
    lat = (latency["latency_s"].to_numpy(float) if latency is not None and len(latency)
           else np.zeros(0))
    lat = lat[np.isfinite(lat)] * 1e3
    vals["latency_p50_ms"] = float(np.percentile(lat, 50)) if len(lat) else nan
    vals["latency_p99_ms"] = float(np.percentile(lat, 99)) if len(lat) else nan
    vals["latency_max_ms"] = float(lat.max()) if len(lat) else nan
    if state is not None and len(state) > 1 and "wall_time_ns" in state:
        w = state["wall_time_ns"].to_numpy(np.int64)
        span_w = (int(w.max()) - int(w.min())) / 1e9
        t = state.index.to_numpy(float)
        vals["sim_steps_per_s"] = (len(w) - 1) / span_w if span_w > 0 else nan
        vals["realtime_factor"] = (t[-1] - t[0]) / span_w if span_w > 0 else nan
    else:
        vals["sim_steps_per_s"] = vals["realtime_factor"] = nan
    return vals


# --------------------------------------------------------------------------------------
# reading a run folder


@dataclass
class RunInputs:
    """What the metrics read from one run folder.

    ``topics``: topic -> DataFrame (as :func:`auvlog.mcaplog.read_run`, only
    :data:`TOPICS`); ``manifest``: the run manifest (from the files' ``auvlog.manifest``
    metadata record, else ``manifest.json``; {} when neither); ``warnings``: reader notes.
    """

    path: Path
    topics: dict[str, pd.DataFrame]
    manifest: dict[str, Any]
    warnings: list[str] = field(default_factory=list)
    complete: dict[str, bool] = field(default_factory=dict)

    def get(self, topic: str) -> pd.DataFrame | None:
        """The topic's frame, or None when absent or empty."""
        df = self.topics.get(topic)
        return df if df is not None and len(df) else None


def _parse_manifest_record(rec: Mapping[str, str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in rec.items():
        try:
            out[k] = json.loads(v)
        except (ValueError, TypeError):
            out[k] = v
    return out


def load_run(run_dir: str | os.PathLike[str]) -> RunInputs:
    """Read the metric topics of a run folder (only those are decoded).

    Raises :class:`auvlog.mcaplog.RunFileMissingError` naming a missing ``plant.mcap`` /
    ``controller.mcap`` (or folder) and :class:`auvlog.mcaplog.McapFormatError` for a file
    that is not MCAP.
    """
    from auvlog.mcaplog import read_run

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # they are returned, and reported once by the caller
        data = read_run(run_dir, topics=TOPICS)
    run = data.path
    topics = data.topics
    notes = list(data.warnings)
    metas = [data.plant.metadata, data.controller.metadata]
    complete = {"plant.mcap": data.plant.complete, "controller.mcap": data.controller.complete}
    manifest: dict[str, Any] = {}
    mf = run / "manifest.json"
    if mf.is_file():
        try:
            manifest = json.loads(mf.read_text())
        except (OSError, ValueError) as exc:
            notes.append(f"{mf}: unreadable ({exc}); using the manifest in the MCAP files")
    for meta in metas:  # the copy inside the MCAP files wins: it is what the run used
        if "auvlog.manifest" in meta:
            manifest = {**manifest, **_parse_manifest_record(meta["auvlog.manifest"])}
            break
    return RunInputs(run, topics, manifest, notes, complete)


# --------------------------------------------------------------------------------------
# the whole run


@dataclass
class RunMetrics:
    """Metrics of one run.

    ``values``: flat metric name -> float (:data:`METRICS`; NaN when not computable);
    ``segments`` / ``legs`` / ``waypoints``: per reference segment / per leg / per target
    waypoint tables (empty when not applicable); ``info``: scenario, mode, controller;
    ``warnings``: what the files lacked; ``inputs``: the frames read (for plots).
    """

    path: Path
    name: str
    values: dict[str, float]
    segments: pd.DataFrame
    legs: pd.DataFrame
    waypoints: pd.DataFrame
    info: dict[str, Any]
    warnings: list[str]
    inputs: RunInputs | None = field(default=None, repr=False)

    def flat(self, per_leg: bool = False) -> dict[str, float]:
        """``values``, plus with ``per_leg`` ``seg<i>.*``, ``leg<i>.*`` and ``wp<i>.*``."""
        out = dict(self.values)
        if per_leg:
            for i, row in self.segments.iterrows():
                for k in SEGMENT_METRICS:
                    out[f"seg{i}.{k}"] = _num(row[k])
            for i, row in self.legs.iterrows():
                for k in LEG_METRICS:
                    out[f"leg{i}.{k}"] = _num(row[k])
            for i, row in self.waypoints.iterrows():
                for k in WAYPOINT_METRICS:
                    out[f"wp{i}.{k}"] = _num(row[k])
        return out


def _num(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _actuator_limits(scenario: Mapping[str, Any]) -> tuple[float | None, float | None]:
    """(rudder limit rad, rate limit rad/s) of a resolved scenario; None = unlimited."""
    from sim.model import DEFAULT_RUDDER_LIMIT_RAD, DEFAULT_RUDDER_RATE_RADPS

    act = scenario.get("actuator", {}) or {}
    if not act.get("saturation", True):
        return None, None
    lim = act.get("rudder_limit_deg", math.degrees(DEFAULT_RUDDER_LIMIT_RAD))
    rate = act.get("rudder_rate_deg_s", math.degrees(DEFAULT_RUDDER_RATE_RADPS))
    return (None if lim is None else math.radians(float(lim)),
            None if rate is None else math.radians(float(rate)))


def _mission_waypoints(inp: RunInputs) -> np.ndarray | None:
    ms = inp.get("/controller/mission")
    if ms is not None:
        wps = ms["waypoints"].iloc[-1]
        if wps:
            return np.array([[w["x_m"], w["y_m"], w["watch_radius_m"]] for w in wps], float)
    wps = (inp.manifest.get("scenario", {}) or {}).get("mission", {}).get("waypoints")
    if wps:
        return np.asarray(wps, dtype=float).reshape(-1, 3)
    return None


def _clip(df: pd.DataFrame | None, t_end: float) -> pd.DataFrame | None:
    if df is None:
        return None
    t = df.index.to_numpy(float)
    if len(t) and t[-1] > t_end + 1e-9:
        return df.iloc[: int(np.searchsorted(t, t_end + 1e-9, side="right"))]
    return df


def compute_inputs(inp: RunInputs, opts: MetricOptions = MetricOptions()) -> RunMetrics:
    """All metrics of a run from what :func:`load_run` read (see :class:`RunMetrics`)."""
    notes = list(inp.warnings)
    scen = inp.manifest.get("scenario", {}) or {}
    ctrl = (scen.get("controller", {}) or {}).get("type", "")
    info: dict[str, Any] = {
        "scenario": inp.manifest.get("scenario_name", scen.get("name", "")),
        "mode": inp.manifest.get("mode", ""),
        "controller": ctrl,
        "figures": scen.get("figures", []),
    }
    state = inp.get("/plant/state")
    cmd = inp.get("/controller/command")
    gd = inp.get("/controller/guidance")
    est = inp.get("/controller/estimate")
    empty = pd.DataFrame()
    if state is None:
        notes.append("no /plant/state in plant.mcap: truth metrics (heading, cross-track, "
                     "waypoints, rudder, observer) not computed")
    if cmd is None:
        notes.append("no /controller/command in controller.mcap: heading and rudder-part "
                     "metrics not computed")

    # common span of the two files (a cut file ends early)
    ends = {}
    if state is not None:
        ends["plant.mcap"] = float(state.index[-1])
    for topic in ("/controller/command", "/controller/guidance"):
        df = inp.get(topic)
        if df is not None:
            ends["controller.mcap"] = max(ends.get("controller.mcap", -math.inf),
                                          float(df.index[-1]))
    if len(ends) == 2:
        dt_guess = float(np.median(np.diff(state.index.to_numpy(float)[:1000]))) if (
            state is not None and len(state) > 1) else 0.0
        t_end = min(ends.values())
        if abs(ends["plant.mcap"] - ends["controller.mcap"]) > 1.5 * dt_guess + 1e-9:
            short = min(ends, key=ends.__getitem__)
            long_ = max(ends, key=ends.__getitem__)
            notes.append(f"{short} ends at t_sim={ends[short]:.3f} s, {long_} at "
                         f"{ends[long_]:.3f} s: metrics cover only 0..{t_end:.3f} s")
            state, cmd, gd, est = (_clip(state, t_end), _clip(cmd, t_end), _clip(gd, t_end),
                                   _clip(est, t_end))
    for fname, ok in inp.complete.items():
        if not ok:
            notes.append(f"{fname} is incomplete: link counters are the last sample before "
                         "the break, not the end of the run")

    vals: dict[str, float] = {}
    if state is not None:
        t = state.index.to_numpy(float)
        vals["duration_s"] = float(t[-1] - t[0]) if len(t) else math.nan
        vals["dt_s"] = float(np.median(np.diff(t))) if len(t) > 1 else math.nan

    segs = legs = wps = empty
    # heading
    if state is not None and cmd is not None and gd is None:
        err = heading_error(cmd, state, opts.match_tol_s)
        psi0 = float(err["psi_rad"].iloc[0]) * DEG if len(err) else 0.0
        t_end_s = float(err.index[-1]) if len(err) else 0.0
        bps = (scen.get("reference", {}) or {}).get("heading")
        t_start = float(err.index[0]) if len(err) else 0.0
        if bps:
            seg_def = segments_from_breakpoints(bps, t_end_s, psi0, t_start)
        else:
            seg_def = segments_from_command(cmd, psi0)
            notes.append("no reference breakpoints in the manifest: heading segments from "
                         "changes of psi_ref_rad in /controller/command")
        h, segs = heading_metrics(err, seg_def, opts)
        vals.update(h)
    elif state is not None and cmd is not None:
        err = heading_error(cmd, state, opts.match_tol_s)
        h, _ = heading_metrics(err, None, opts)
        vals.update({k: v for k, v in h.items() if k in (
            "heading_err_rms_deg", "heading_err_max_deg", "heading_iae_deg_s",
            "heading_ise_deg2_s")})

    # waypoint mission
    wp = _mission_waypoints(inp) if gd is not None else None
    if ctrl == "waypoint" and gd is None:
        notes.append("no /controller/guidance: cross-track, waypoint and mode metrics not "
                     "computed")
    if gd is not None and wp is None:
        notes.append("no mission waypoints (/controller/mission or manifest): cross-track "
                     "and waypoint metrics not computed")
    if state is not None and gd is not None and wp is not None:
        xt = cross_track(state, gd, wp, opts.match_tol_s)
        u0 = float(np.nanmedian(state["u0_mps"].to_numpy(float))) if "u0_mps" in state else (
            math.nan)
        x_vals, legs = leg_metrics(xt, wp, u0, opts)
        w_vals, wps = waypoint_metrics(state, gd, wp, opts.match_tol_s)
        vals.update(x_vals)
        vals.update(w_vals)
        missing = [int(i) for i in wps.index[~wps["reached"].to_numpy(bool)]]
        if missing and not all(inp.complete.values()):
            notes.append(f"waypoints {_ranges(missing)} not reached within the data read "
                         "(a file is cut short)")
    if gd is not None:
        vals.update(mode_metrics(gd))

    # rudder
    if state is not None:
        lim, rate = _actuator_limits(scen)
        vals.update(rudder_metrics(state, cmd, lim, rate, opts))

    # observer
    if est is not None and state is not None:
        vals.update(observer_metrics(est, state, opts))
    elif ctrl == "observer_smc":
        notes.append("no /controller/estimate: observer metrics not computed")

    vals.update(link_metrics(_clip(inp.get("/plant/link"), math.inf),
                             inp.get("/controller/link"), inp.get("/plant/latency"), state))
    ordered = {k: float(vals[k]) for k in METRICS if k in vals}
    return RunMetrics(inp.path, inp.path.name, ordered, segs, legs, wps, info, notes, inp)


def _ranges(ids: list[int]) -> str:
    """[3, 4, 5, 9] -> '3..5, 9'."""
    if not ids:
        return ""
    parts = []
    start = prev = ids[0]
    for i in [*ids[1:], None]:
        if i is not None and i == prev + 1:
            prev = i
            continue
        parts.append(f"{start}" if start == prev else f"{start}..{prev}")
        if i is not None:
            start = prev = i
    return ", ".join(parts)


def compute(run_dir: str | os.PathLike[str], opts: MetricOptions = MetricOptions()
            ) -> RunMetrics:
    """Read a run folder's MCAP files and compute all metrics (see :class:`RunMetrics`)."""
    return compute_inputs(load_run(run_dir), opts)


# --------------------------------------------------------------------------------------
# limits


_OPS: dict[str, Callable[[float, float], bool]] = {
    "<=": operator.le, ">=": operator.ge, "==": operator.eq, "!=": operator.ne,
    "<": operator.lt, ">": operator.gt,
}
_CHECK_RE = re.compile(r"^\s*([A-Za-z_][\w.]*)\s*(<=|>=|==|!=|<|>)\s*([-+0-9.eEinfINFnaN]+)\s*$")


@dataclass(frozen=True)
class Limit:
    """``name op value``, e.g. ``xte_rms_m < 0.5``."""

    name: str
    op: str
    value: float

    def holds(self, v: float) -> bool:
        """True when ``v op value``; a NaN metric never holds."""
        return math.isfinite(v) and _OPS[self.op](v, self.value) if not math.isnan(v) else (
            False)

    def __str__(self) -> str:
        return f"{self.name}{self.op}{self.value:g}"


def known_metric(name: str) -> bool:
    """A name of :data:`METRICS`, or ``seg<i>.``/``leg<i>.``/``wp<i>.`` + a table column."""
    if name in METRICS:
        return True
    m = re.fullmatch(r"(seg|leg|wp)(\d+)\.(\w+)", name)
    if not m:
        return False
    table = {"seg": SEGMENT_METRICS, "leg": LEG_METRICS, "wp": WAYPOINT_METRICS}[m.group(1)]
    return m.group(3) in table


def parse_check(expr: str) -> Limit:
    """``"xte_rms_m<0.5"`` -> :class:`Limit`; ValueError (one line) when malformed."""
    m = _CHECK_RE.match(expr)
    if not m:
        raise ValueError(f"bad check {expr!r}: expected NAME OP NUMBER, OP one of "
                         "< <= > >= == !=")
    name, op, num = m.groups()
    try:
        value = float(num)
    except ValueError:
        raise ValueError(f"bad check {expr!r}: {num!r} is not a number") from None
    if not known_metric(name):
        raise ValueError(f"bad check {expr!r}: unknown metric {name!r} (see docs/metrics.md)")
    return Limit(name, op, value)


def load_limits(path: str | os.PathLike[str]) -> list[Limit]:
    """Limits from a TOML file: ``name = {max = 0.5, min = 0}`` (inclusive) or
    ``name = "< 0.5"``, at the top level or under ``[limits]``. ValueError (one line)."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except OSError as exc:
        raise ValueError(f"{p}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{p}: not valid TOML ({exc})") from None
    table = data.get("limits", data)
    if not isinstance(table, dict):
        raise ValueError(f"{p}: [limits] must be a table")
    out: list[Limit] = []
    for name, spec in table.items():
        if not known_metric(name):
            raise ValueError(f"{p}: unknown metric {name!r} (see docs/metrics.md)")
        if isinstance(spec, str):
            try:
                out.append(parse_check(name + spec))
            except ValueError as exc:
                raise ValueError(f"{p}: {name}: {exc}") from None
        elif isinstance(spec, dict) and spec and set(spec) <= {"min", "max"}:
            for key, op in (("min", ">="), ("max", "<=")):
                if key in spec:
                    v = spec[key]
                    if isinstance(v, bool) or not isinstance(v, int | float):
                        raise ValueError(f"{p}: {name}.{key}: must be a number (got {v!r})")
                    out.append(Limit(name, op, float(v)))
        else:
            raise ValueError(f"{p}: {name}: expected {{min = .., max = ..}} or a string "
                             f"like \"< 0.5\" (got {spec!r})")
    return out


def check_limits(results: Sequence[RunMetrics], limits: Sequence[Limit]) -> list[str]:
    """One line per limit that fails for a run (empty when every limit holds)."""
    fails = []
    for r in results:
        vals = r.flat(per_leg=True)
        for lim in limits:
            v = vals.get(lim.name, math.nan)
            if not lim.holds(v):
                got = "not computed" if lim.name not in vals else f"{v:.6g}"
                fails.append(f"{r.name}: {lim} failed ({lim.name} = {got})")
    return fails


# --------------------------------------------------------------------------------------
# formatting


def _fmt(v: float) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if float(v).is_integer() and abs(v) < 1e12:
        return f"{int(v)}"
    return f"{v:.4g}" if abs(v) >= 1e4 or abs(v) < 1e-3 else f"{v:.4f}".rstrip("0").rstrip(".")


def _unit(name: str) -> str:
    base = name.split(".", 1)[1] if "." in name else name
    for table in (METRICS, SEGMENT_METRICS, LEG_METRICS, WAYPOINT_METRICS):
        if base in table and (name == base or table is not METRICS):
            return table[base][0]
    return ""


def run_labels(results: Sequence[RunMetrics]) -> list[str]:
    """Column labels: the folder names, the full paths when two share a name."""
    names = [r.name for r in results]
    if len(set(names)) < len(names):
        return [str(r.path) for r in results]
    return names


def metrics_rows(results: Sequence[RunMetrics], per_leg: bool = False
                 ) -> tuple[list[str], list[list[str]], list[str]]:
    """(header, rows, names) of the side-by-side table: metric, unit, one column per run,
    then ``d <run>`` = run - first run for every further run."""
    flats = [r.flat(per_leg) for r in results]
    names: list[str] = []
    seen: set[str] = set()
    for f in flats:
        for k in f:
            if k not in seen:
                seen.add(k)
                names.append(k)
    labels = run_labels(results)
    header = ["metric", "unit", *labels, *(f"d {lab}" for lab in labels[1:])]
    rows = []
    for k in names:
        vs = [f.get(k, math.nan) for f in flats]
        diffs = [v - vs[0] for v in vs[1:]]
        rows.append([k, _unit(k), *map(_fmt, vs), *map(_fmt, diffs)])
    return header, rows, names


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A GitHub-flavoured Markdown pipe table."""
    def esc(s: str) -> str:
        return str(s).replace("|", "\\|")
    lines = ["| " + " | ".join(map(esc, header)) + " |",
             "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(map(esc, r)) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def text_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A plain aligned table (first two columns left, the numbers right-aligned)."""
    widths = [max(len(str(c)) for c in col) for col in zip(header, *rows, strict=True)]

    def line(cells: Sequence[str]) -> str:
        return "  ".join(str(c).ljust(w) if i < 2 else str(c).rjust(w)
                         for i, (c, w) in enumerate(zip(cells, widths, strict=True))).rstrip()
    return "\n".join([line(header), line(["-" * w for w in widths]), *map(line, rows)]) + "\n"


def _json_num(v: Any) -> Any:
    if isinstance(v, bool | np.bool_):
        return bool(v)
    if isinstance(v, int | np.integer):
        return int(v)
    if isinstance(v, float | np.floating):
        return None if not math.isfinite(float(v)) else float(v)
    return v


def _records(df: pd.DataFrame, key: str) -> list[dict[str, Any]]:
    if df is None or len(df) == 0:
        return []
    d = df.reset_index()
    d = d.rename(columns={d.columns[0]: key})
    return [{k: _json_num(v) for k, v in rec.items()} for rec in d.to_dict("records")]


def format_metrics(results: Sequence[RunMetrics], fmt: str = "table", per_leg: bool = False
                   ) -> str:
    """Metrics of one or several runs as ``table``, ``markdown``, ``json`` or ``csv``.

    table/markdown/csv: a row per metric (``per_leg`` adds ``seg<i>.*``, ``leg<i>.*``,
    ``wp<i>.*``), a column per run and differences against the first run. json: every run
    with its metrics, tables, info and warnings, plus the differences.
    """
    if fmt == "json":
        labels = run_labels(results)
        flats = [r.flat(per_leg) for r in results]
        doc: dict[str, Any] = {"runs": []}
        for lab, r, f in zip(labels, results, flats, strict=True):
            entry: dict[str, Any] = {
                "name": lab, "path": str(r.path), "info": r.info,
                "metrics": {k: _json_num(v) for k, v in f.items()},
                "warnings": r.warnings,
            }
            if per_leg:
                entry["segments"] = _records(r.segments, "segment")
                entry["legs"] = _records(r.legs, "leg")
                entry["waypoints"] = _records(r.waypoints, "wp")
            doc["runs"].append(entry)
        if len(results) > 1:
            doc["differences"] = {
                lab: {k: _json_num(f.get(k, math.nan) - flats[0].get(k, math.nan))
                      for k in flats[0]}
                for lab, f in zip(labels[1:], flats[1:], strict=True)
            }
        doc["units"] = {k: _unit(k) for f in flats for k in f}
        return json.dumps(doc, indent=2, default=str) + "\n"
    header, rows, names = metrics_rows(results, per_leg)
    if fmt == "markdown":
        return markdown_table(header, rows)
    if fmt == "csv":
        import csv
        import io

        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(header)
        flats = [r.flat(per_leg) for r in results]
        for k in names:
            vs = [flats[i].get(k, math.nan) for i in range(len(results))]
            w.writerow([k, _unit(k), *(repr(v) if math.isfinite(v) else "" for v in vs),
                        *(repr(v - vs[0]) if math.isfinite(v - vs[0]) else "" for v in vs[1:])])
        return buf.getvalue()
    if fmt == "table":
        return text_table(header, rows)
    raise ValueError(f"unknown format {fmt!r} (table, markdown, json, csv)")
