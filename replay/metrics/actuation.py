"""Actuation and plumbing metric groups: rudder usage (saturation, rate limit, chatter,
nominal/switching parts), LOS/CTE guidance modes, observer estimation errors and the link
counters, loop latency and speed of the run.

Each group is one pure function of the channel frames; docs/metrics.md has a section each.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from auvlog.replay.metrics.catalogue import DEG, METRICS, MODE_CTE, MODE_DONE, MODE_LOS, MetricOptions
from auvlog.replay.metrics.signals import _absmax, _hold_dt, _rms, match_times, settling_time, wrap_rad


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


#: Metrics of a controller's own internal values: ``internal_<name>_<stat>``.
INTERNAL_PREFIX = "internal_"
_INTERNAL_STATS = {"rms": ("RMS over the run", _rms), "absmax": ("max abs", _absmax),
                   "final": ("last value", lambda x: float(x[-1]) if len(x) else math.nan)}


def internals_metrics(internals: pd.DataFrame) -> dict[str, float]:
    """RMS, max abs and final value of each internal value a controller logged on
    ``/controller/internals`` (units: the controller's)."""
    out: dict[str, float] = {}
    for name in internals.columns:
        if name in ("wall_time_ns", "step") or not pd.api.types.is_numeric_dtype(
                internals[name]):
            continue
        x = internals[name].to_numpy(float)
        x = x[np.isfinite(x)]
        for stat, (_, fn) in _INTERNAL_STATS.items():
            out[f"{INTERNAL_PREFIX}{name}_{stat}"] = fn(x) if len(x) else math.nan
    return out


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
