"""The whole run: every metric group combined over the common span of the two files
(:func:`compute_inputs`, :func:`compute`) into one :class:`RunMetrics`.

Each group runs only when its channels are there; whatever is missing or cut short becomes
a one-line warning instead of an error, so a crashed run still gets the metrics it can.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from auvlog.record import RunRecord
from auvlog.replay.metrics.actuation import (
    INTERNAL_PREFIX,
    internals_metrics,
    link_metrics,
    mode_metrics,
    observer_metrics,
    rudder_metrics,
)
from auvlog.replay.metrics.catalogue import (
    DEG,
    LEG_METRICS,
    METRICS,
    SEGMENT_METRICS,
    WAYPOINT_METRICS,
    MetricOptions,
)
from auvlog.replay.metrics.heading import (
    heading_error,
    heading_metrics,
    segments_from_breakpoints,
    segments_from_command,
    split_segments,
)
from auvlog.replay.metrics.inputs import RunInputs, load_run, mission_waypoints
from auvlog.replay.metrics.mission import cross_track, leg_metrics, waypoint_metrics

#: A topic's frame, or None when the run lacks it (:meth:`RunInputs.get`).
Frame = pd.DataFrame | None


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
    """A table cell as a float (NaN when it is not a number)."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _clip(df: pd.DataFrame | None, t_end: float) -> pd.DataFrame | None:
    """The rows of ``df`` up to ``t_end`` (s, 1e-9 s tolerance); None stays None."""
    if df is None:
        return None
    t = df.index.to_numpy(float)
    if len(t) and t[-1] > t_end + 1e-9:
        return df.iloc[: int(np.searchsorted(t, t_end + 1e-9, side="right"))]
    return df


def compute_inputs(inp: RunInputs, opts: MetricOptions = MetricOptions()) -> RunMetrics:
    """All metrics of a run from what :func:`load_run` read (see :class:`RunMetrics`)."""
    notes = list(inp.warnings)
    rec = inp.record
    info: dict[str, Any] = {"scenario": rec.name, "mode": inp.mode,
                            "controller": rec.controller.type, "figures": list(rec.figures)}
    state = inp.get("/plant/state")
    cmd = inp.get("/controller/command")
    gd = inp.get("/controller/guidance")
    est = inp.get("/controller/estimate")
    if state is None:
        notes.append("no /plant/state in plant.mcap: truth metrics (heading, cross-track, "
                     "waypoints, rudder, observer) not computed")
    ref_cmd = None
    if "controller.mcap" not in inp.complete:
        info["controller"] = "external"
    if cmd is None and "controller.mcap" not in inp.complete:
        ref_cmd = _record_reference(rec, state)
        notes.append("external controller (no controller.mcap): heading error against the "
                     "run record's reference; rudder parts not computed")
    elif cmd is None:
        notes.append("no /controller/command in controller.mcap: heading and rudder-part "
                     "metrics not computed")
    state, cmd, gd, est = _common_span(state, cmd, gd, est, notes)
    for fname, ok in inp.complete.items():
        if not ok:
            notes.append(f"{fname} is incomplete: link counters are the last sample before "
                         "the break, not the end of the run")

    vals = _span_metrics(state)
    changes = _param_changes(inp.get("/controller/events"))
    if changes:
        info["parameter_changes"] = changes
    h_vals, segs = _heading_group(state, cmd if ref_cmd is None else ref_cmd, gd, rec, opts,
                                  notes, [t for t, _ in changes])
    vals.update(h_vals)
    m_vals, legs, wps = _mission_group(inp, state, gd, opts, notes)
    vals.update(m_vals)
    vals.update(_actuation_group(inp, state, cmd, est, opts))
    internals = inp.get("/controller/internals")
    if internals is not None:
        vals.update(internals_metrics(internals))
    ordered = {k: float(vals[k]) for k in METRICS if k in vals}
    # a controller's own values after the catalogue, in the order it logged them
    ordered.update({k: float(v) for k, v in vals.items() if k.startswith(INTERNAL_PREFIX)})
    return RunMetrics(inp.path, inp.path.name, ordered, segs, legs, wps, info, notes, inp)


def _record_reference(rec: RunRecord, state: Frame) -> Frame:
    """A stand-in for /controller/command: psi_ref_rad = the record's reference at each
    /plant/state time (None without either)."""
    ref = rec.task.reference
    if state is None or ref is None:
        return None
    t = state.index.to_numpy(float)
    return pd.DataFrame({"psi_ref_rad": [ref(x)[0] for x in t]},
                        index=pd.Index(t, name="t_sim_s"))


def _common_span(state: Frame, cmd: Frame, gd: Frame, est: Frame, notes: list[str]
                 ) -> tuple[Frame, Frame, Frame, Frame]:
    """``state``, ``cmd``, ``gd``, ``est`` clipped to the common span of the two files (a
    cut file ends early), with a warning when they end more than a step apart."""
    ends: dict[str, float] = {}
    if state is not None:
        ends["plant.mcap"] = float(state.index[-1])
    for df in (cmd, gd):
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
    return state, cmd, gd, est


def _span_metrics(state: Frame) -> dict[str, float]:
    """``duration_s`` and ``dt_s`` of the (clipped) ``/plant/state``; {} without it."""
    vals: dict[str, float] = {}
    if state is not None:
        t = state.index.to_numpy(float)
        vals["duration_s"] = float(t[-1] - t[0]) if len(t) else math.nan
        vals["dt_s"] = float(np.median(np.diff(t))) if len(t) > 1 else math.nan
    return vals


#: What a waypoint run keeps of the heading group: its reference is the guidance's
#: commanded heading, which changes every step, so segments (and with them overshoot,
#: settling, ITAE) mean nothing there.
_WAYPOINT_RUN_HEADING = ("heading_err_rms_deg", "heading_err_max_deg", "heading_iae_deg_s",
                         "heading_ise_deg2_s")


def _param_changes(events: Frame) -> list[tuple[float, str]]:
    """(t_sim_s, text) of each parameter change a run logged (a ground station's PARAM_SET
    or a scenario's [[param_change]]: events "parameter NAME ...")."""
    if events is None or "message" not in events:
        return []
    hit = events[events["message"].astype(str).str.startswith("parameter ")]
    return [(float(t), str(m)) for t, m in zip(hit.index, hit["message"], strict=True)]


def _heading_group(state: Frame, cmd: Frame, gd: Frame, rec: RunRecord,
                   opts: MetricOptions, notes: list[str], split_s: list[float] | None = None
                   ) -> tuple[dict[str, float], pd.DataFrame]:
    """Heading metrics and the segment table (empty in a waypoint run, i.e. with guidance).

    Segments come from the run record's reference breakpoints, else (with a warning) from
    the changes of the command's reference; a parameter change (``split_s``) splits the
    segment it falls in, so its metrics compare before and after.
    """
    if state is None or cmd is None:
        return {}, pd.DataFrame()
    err = heading_error(cmd, state, opts.match_tol_s)
    if gd is not None:
        h, _ = heading_metrics(err, None, opts)
        return {k: v for k, v in h.items() if k in _WAYPOINT_RUN_HEADING}, pd.DataFrame()
    psi0 = float(err["psi_rad"].iloc[0]) * DEG if len(err) else 0.0
    t_end_s = float(err.index[-1]) if len(err) else 0.0
    ref = rec.task.reference
    bps = [[t, h * DEG] for t, h in zip(ref.times_s, ref.headings_rad, strict=True)] \
        if ref is not None else None
    t_start = float(err.index[0]) if len(err) else 0.0
    if bps:
        seg_def = segments_from_breakpoints(bps, t_end_s, psi0, t_start)
    else:
        seg_def = segments_from_command(cmd, psi0)
        notes.append("no heading reference in the run record: heading segments from "
                     "changes of psi_ref_rad in /controller/command")
    if split_s:
        seg_def = split_segments(seg_def, split_s)
    return heading_metrics(err, seg_def, opts)


def _mission_group(inp: RunInputs, state: Frame, gd: Frame, opts: MetricOptions,
                   notes: list[str]) -> tuple[dict[str, float], pd.DataFrame, pd.DataFrame]:
    """Cross-track, waypoint and mode metrics with the leg and waypoint tables (empty when
    the run has no guidance or no mission waypoints)."""
    vals: dict[str, float] = {}
    legs = wps = pd.DataFrame()
    wp = mission_waypoints(inp.record, inp.get("/controller/mission")) if gd is not None \
        else None
    if inp.record.task.waypoints and gd is None:
        notes.append("no /controller/guidance: cross-track, waypoint and mode metrics not "
                     "computed")
    if gd is not None and wp is None:
        notes.append("no mission waypoints (/controller/mission or run record): cross-track "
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
    return vals, legs, wps


def _actuation_group(inp: RunInputs, state: Frame, cmd: Frame, est: Frame,
                     opts: MetricOptions) -> dict[str, float]:
    """Rudder (limits from the run record), observer and link metrics."""
    vals: dict[str, float] = {}
    if state is not None:
        act = inp.record.actuator
        vals.update(rudder_metrics(state, cmd, act.limit_rad, act.rate_radps, opts))
    if est is not None and state is not None:
        vals.update(observer_metrics(est, state, opts))
    # the link counters are cumulative: their last sample counts, wherever the span ends
    vals.update(link_metrics(_clip(inp.get("/plant/link"), math.inf),
                             inp.get("/controller/link"), inp.get("/plant/latency"), state))
    return vals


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
