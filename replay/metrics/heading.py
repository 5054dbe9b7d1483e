"""Heading tracking: the truth heading against the command's reference, split into
reference segments (from the manifest's breakpoints or from the command itself), with
per-segment and run-level errors, integrals, overshoot, settling and steady-state error.

Channels: ``/controller/command`` (``psi_ref_rad``, ``psi_ref_rate_radps``) and
``/plant/state`` (``psi_rad``); docs/metrics.md, section Heading.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from auvlog.replay.metrics.catalogue import DEG, SEGMENT_METRICS, MetricOptions
from auvlog.replay.metrics.signals import _absmax, _rms, _trapz, match_times, settling_time, wrap_rad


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


def split_segments(segments: pd.DataFrame, times_s: Sequence[float]) -> pd.DataFrame:
    """``segments`` split at each time of ``times_s`` inside one (a parameter change
    during a run): the metrics then compare before and after. The part after a split
    starts as a ``hold`` of the reference there (its jump, if any, was before)."""
    rows = [list(r) for r in segments[SEG_COLUMNS].itertuples(index=False)]
    for t in sorted(times_s):
        for i, (t0, t1, _kind, ref0, ref1) in enumerate(rows):
            if t0 + 1e-9 < t < t1 - 1e-9:
                frac = (t - t0) / (t1 - t0)
                at = ref0 + (ref1 - ref0) * frac
                kind2 = "ramp" if abs(ref1 - at) > 1e-9 else "hold"
                rows[i][1], rows[i][4] = t, at
                rows.insert(i + 1, [t, t1, kind2, at, ref1])
                break
    return pd.DataFrame(rows, columns=SEG_COLUMNS)


def _segment_ids(t: np.ndarray, t0: np.ndarray) -> np.ndarray:
    """Segment of each time ``t`` (-1 before the first start ``t0``); a sample within
    1e-9 s before a boundary belongs to the new segment (float round-off of t_sim_s)."""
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
