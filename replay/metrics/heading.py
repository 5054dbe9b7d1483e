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

from auvlog.replay.metrics.accumulate import Moments, Settle, Trapezoid
from auvlog.replay.metrics.catalogue import DEG, SEGMENT_METRICS, MetricOptions
from auvlog.replay.metrics.signals import match_times, wrap_rad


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


class CommandSegments:
    """Reference segments from the changes of ``/controller/command`` ``psi_ref_rad`` /
    ``psi_ref_rate_radps`` (:func:`segments_from_command`), fed command frames in time
    order (:meth:`add`), split at the parameter changes (:meth:`split`)."""

    def __init__(self, jump_deg: float = 1e-4, rate_tol_deg_s: float = 1e-6,
                 split_s: Sequence[float] = ()) -> None:
        self.jump_deg, self.rate_tol = jump_deg, rate_tol_deg_s
        self.psi0_deg = 0.0
        self.split_s = sorted(split_s)
        # per segment: [t0, ref at t0, "before" (deg), rate at t0, ref at its last sample]
        self.rows: list[list[float]] = []
        self.prev: tuple[float, float, float] | None = None  # (t, ref deg, rate deg/s)
        self.t_last = math.nan

    def begin(self, t_start_s: float, psi0_deg: float) -> None:
        self.psi0_deg = float(psi0_deg)

    def add(self, command: pd.DataFrame) -> None:
        if not len(command):
            return
        t = command.index.to_numpy(float)
        ref = command["psi_ref_rad"].to_numpy(float) * DEG
        if "psi_ref_rate_radps" in command:
            rate = np.nan_to_num(command["psi_ref_rate_radps"].to_numpy(float) * DEG)
        else:
            rate = np.zeros_like(ref)
        if self.prev is not None:
            t, ref, rate = (np.append(self.prev[i], x) for i, x in enumerate((t, ref, rate)))
        dref = np.abs(wrap_rad(np.diff(ref) / DEG) * DEG)
        drate = np.abs(np.diff(rate))
        new = 1 + np.nonzero((dref > self.jump_deg + np.abs(rate[1:]) * np.diff(t) * 1.5)
                             | (drate > self.rate_tol))[0]
        if self.prev is None:
            new = np.concatenate([[0], new])
        for k in new:  # one iteration per segment
            k = int(k)
            # the first is judged against the initial heading (begin), the others against
            # the previous sample carried forward along its own rate
            before = math.nan if k == 0 else float(ref[k - 1] + rate[k - 1] * (t[k] - t[k - 1]))
            if self.rows:
                self.rows[-1][4] = float(ref[k - 1])
            self.rows.append([float(t[k]), float(ref[k]), before, float(rate[k]), 0.0])
        self.rows[-1][4] = float(ref[-1])
        self.prev = (float(t[-1]), float(ref[-1]), float(rate[-1]))
        self.t_last = float(t[-1])

    def split(self, t_s: float) -> None:
        self.split_s = sorted([*self.split_s, float(t_s)])

    def current(self) -> np.ndarray:
        """Start times (s) of the segments so far, the splits among them."""
        return _with_splits(np.array([r[0] for r in self.rows]), self.split_s)

    def table(self, t_end_s: float) -> pd.DataFrame:
        """The :data:`SEG_COLUMNS` table (the last segment ends at the last command)."""
        if not self.rows:
            return pd.DataFrame(columns=SEG_COLUMNS)
        r = np.array([row[:4] for row in self.rows])
        t0, start_ref, before, rate0 = r.T
        before = np.where(np.isnan(before), self.psi0_deg, before)
        jump = np.abs(wrap_rad((start_ref - before) / DEG) * DEG) > self.jump_deg
        ramp = np.abs(rate0) > self.rate_tol
        kind = np.where(ramp, "ramp", np.where(jump, "step", "hold"))
        seg = pd.DataFrame({"t0_s": t0, "t1_s": np.append(t0[1:], self.t_last), "kind": kind,
                            "ref_deg": start_ref,
                            "ref_end_deg": [row[4] for row in self.rows]})
        return split_segments(seg, self.split_s) if self.split_s else seg


def _with_splits(starts: np.ndarray, split_s: Sequence[float]) -> np.ndarray:
    """``starts`` with the times of ``split_s`` after the first start and not within
    1e-9 s of one (:func:`split_segments` splits a segment strictly inside)."""
    if not len(split_s) or not len(starts):
        return starts
    add = [t for t in split_s if t > starts[0] + 1e-9
           and np.min(np.abs(starts - t)) > 1e-9]
    return np.sort(np.concatenate([starts, add])) if add else starts


def segments_from_command(
    command: pd.DataFrame, psi0_deg: float = 0.0, jump_deg: float = 1e-4,
    rate_tol_deg_s: float = 1e-6,
) -> pd.DataFrame:
    """Reference segments from changes of ``psi_ref_rad`` / ``psi_ref_rate_radps``.

    A new segment starts at a sample where the reference jumps by more than ``jump_deg``
    or its rate changes by more than ``rate_tol_deg_s``. Same columns as
    :func:`segments_from_breakpoints`.
    """
    c = CommandSegments(jump_deg, rate_tol_deg_s)
    c.begin(0.0, psi0_deg)
    c.add(command)
    return c.table(math.inf)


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


class _Segment:
    """One reference segment's reductions (:data:`SEGMENT_METRICS`), fed in order."""

    def __init__(self, t0: float, step: float, opts: MetricOptions) -> None:
        self.t0, self.step, self.window = t0, step, opts.ss_window_s
        self.band = max(opts.settle_frac * abs(step), opts.settle_min_deg)
        self.sign = float(np.sign(step))
        self.e = Moments()
        self.iae, self.ise, self.itae = Trapezoid(), Trapezoid(), Trapezoid()
        self.emax = self.over = -math.inf  # NaN, when one is, rules here
        self.settle = Settle(self.band, t0)
        self.tail_t, self.tail_e = np.zeros(0), np.zeros(0)

    def add(self, t: np.ndarray, e: np.ndarray) -> None:
        ae = np.abs(e)
        self.e.add(e)
        self.emax = float(np.maximum(self.emax, ae.max()))
        self.over = float(np.maximum(self.over, np.max(-e * self.sign)))
        self.iae.add(t, ae)
        self.ise.add(t, e * e)
        self.itae.add(t, (t - self.t0) * ae)
        self.settle.add(t, ae)
        keep_t, keep_e = np.append(self.tail_t, t), np.append(self.tail_e, e)
        cut = keep_t >= t[-1] - self.window - 1e-9  # what the last window can still hold
        self.tail_t, self.tail_e = keep_t[cut], keep_e[cut]

    def values(self) -> dict[str, float]:
        ss = self.tail_e[self.tail_t >= self.tail_t[-1] - self.window - 1e-9]
        return {"err_rms_deg": self.e.rms, "err_max_deg": self.emax,
                "over": max(0.0, self.over), "iae_deg_s": self.iae.value,
                "ise_deg2_s": self.ise.value, "itae_deg_s2": self.itae.value,
                "settle": self.settle.value, "ss_err_deg": float(np.mean(ss))}


class HeadingStats:
    """Heading metrics (``heading_*``) and the per-segment table, fed frames of
    :func:`heading_error` in time order (:meth:`add`), with the reference segments of
    ``segments`` (a :data:`SEG_COLUMNS` table, or for a run read as it goes the segments
    it finds as it goes, :class:`BreakpointSegments` or :class:`CommandSegments`; None:
    the run-level values only). Segments are known by their start time.

    The last sample is held back until :meth:`result`: the end of the run decides which
    segment a sample on the last boundary belongs to (:func:`segments_from_breakpoints`).
    """

    def __init__(self, segments: pd.DataFrame | BreakpointSegments | None,
                 opts: MetricOptions = MetricOptions()) -> None:
        self.opts = opts
        self.source = segments
        self.segs: dict[float, _Segment] = {}  # by start time (s)
        self.t_done = -math.inf  # the last sample given to a segment
        self.e = Moments()
        self.iae, self.ise = Trapezoid(), Trapezoid()
        self.first: tuple[float, float] | None = None  # (t, psi_rad) of the first sample
        self.held: tuple[np.ndarray, np.ndarray] | None = None

    def add(self, err: pd.DataFrame) -> None:
        if not len(err):
            return
        t = err.index.to_numpy(float)
        e = err["err_rad"].to_numpy(float) * DEG
        if self.first is None:
            self.first = (float(t[0]), float(err["psi_rad"].iloc[0]))
            if self.source is not None and not isinstance(self.source, pd.DataFrame):
                self.source.begin(t[0], self.first[1] * DEG)
        if self.held is not None:
            t, e = np.append(self.held[0], t), np.append(self.held[1], e)
        self.held = (t[-1:], e[-1:])
        self._add(t[:-1], e[:-1], self._starts())

    def _starts(self) -> np.ndarray | None:
        src = self.source
        if src is None:
            return None
        return src["t0_s"].to_numpy(float) if isinstance(src, pd.DataFrame) else src.current()

    def _add(self, t: np.ndarray, e: np.ndarray, starts: np.ndarray | None) -> None:
        if not len(t):
            return
        self.e.add(e)
        self.iae.add(t, np.abs(e))
        self.ise.add(t, e * e)
        self.t_done = float(t[-1])
        if starts is None or not len(starts):
            return
        seg = _segment_ids(t, starts)
        for j in np.unique(seg[seg >= 0]):  # one iteration per segment in this chunk
            sl = seg == j
            tj, ej = t[sl], e[sl]
            t0 = float(starts[j])
            if t0 not in self.segs:
                self.segs[t0] = _Segment(t0, float(ej[0]), self.opts)
            self.segs[t0].add(tj, ej)

    def run_level_only(self) -> None:
        """From now on no segments (a waypoint run after all: its reference changes every
        step); those so far are dropped."""
        self.source = None
        self.segs.clear()

    def _table(self) -> pd.DataFrame | None:
        src = self.source
        if src is None or isinstance(src, pd.DataFrame):
            return src
        t_end = float(self.held[0][-1]) if self.held is not None else 0.0
        return src.table(t_end)

    def result(self) -> tuple[dict[str, float], pd.DataFrame]:
        table = self._table()
        if self.held is not None:
            starts = table["t0_s"].to_numpy(float) if table is not None else None
            self._add(*self.held, starts)
            self.held = None
        vals: dict[str, float] = {
            "heading_err_rms_deg": self.e.rms, "heading_err_max_deg": self.e.absmax,
            "heading_iae_deg_s": self.iae.value, "heading_ise_deg2_s": self.ise.value,
        }
        segs = (self._segment_table(table) if table is not None
                else pd.DataFrame(columns=["kind", *SEGMENT_METRICS]))
        return _run_level(vals, segs), segs

    def _segment_table(self, segments: pd.DataFrame) -> pd.DataFrame:
        cols = ["kind", *SEGMENT_METRICS]
        nseg = len(segments)
        if nseg == 0 or not self.segs:
            return pd.DataFrame(columns=cols)
        t0 = segments["t0_s"].to_numpy(float)
        kinds = segments["kind"].to_numpy()
        nan = np.full(nseg, np.nan)
        got = {k: nan.copy() for k in ("step", "band", "err_rms_deg", "err_max_deg", "over",
                                       "iae_deg_s", "ise_deg2_s", "itae_deg_s2", "settle",
                                       "ss_err_deg")}
        has = np.zeros(nseg, bool)
        for j, t in enumerate(t0):  # one iteration per segment
            sg = self.segs.get(float(t))
            if sg is None:
                continue
            has[j] = True
            got["step"][j], got["band"][j] = sg.step, sg.band
            for k, v in sg.values().items():
                got[k][j] = v
        const = kinds != "ramp"
        step = got["step"]
        with np.errstate(invalid="ignore", divide="ignore"):
            pct = np.where(kinds == "step", 100.0 * got["over"] / np.abs(step), nan)
        out = pd.DataFrame({
            "kind": kinds, "t0_s": t0, "t1_s": segments["t1_s"].to_numpy(float),
            "ref_deg": segments["ref_deg"].to_numpy(float),
            "step_deg": np.where(const, step, nan), "band_deg": np.where(const, got["band"], nan),
            "err_rms_deg": got["err_rms_deg"], "err_max_deg": got["err_max_deg"],
            "iae_deg_s": got["iae_deg_s"], "ise_deg2_s": got["ise_deg2_s"],
            "itae_deg_s2": got["itae_deg_s2"],
            "overshoot_deg": np.where(const & has, got["over"], nan), "overshoot_pct": pct,
            "settle_s": np.where(const & has, got["settle"], nan),
            "ss_err_deg": got["ss_err_deg"],
        })
        out.index.name = "segment"
        return out


class BreakpointSegments:
    """The segments of a run record's reference breakpoints (``[[t_s, psi_deg], ...]``)
    split at the parameter changes ``split_s``, for a run read as it goes: the start times
    are known from the first sample (:meth:`starts`), the table at the end (:meth:`table`,
    :func:`segments_from_breakpoints` then :func:`split_segments`)."""

    def __init__(self, breakpoints: Sequence[Sequence[float]], split_s: Sequence[float] = ()
                 ) -> None:
        self.bps, self.split_s = breakpoints, sorted(split_s)
        self.t_start, self.psi0_deg = 0.0, 0.0
        self._starts: np.ndarray | None = None

    def begin(self, t_start_s: float, psi0_deg: float) -> None:
        self.t_start, self.psi0_deg = float(t_start_s), float(psi0_deg)
        self._starts = None

    def split(self, t_s: float) -> None:
        self.split_s = sorted([*self.split_s, float(t_s)])
        self._starts = None

    def current(self) -> np.ndarray:
        if self._starts is None:
            self._starts = self.table(math.inf)["t0_s"].to_numpy(float)
        return self._starts

    def table(self, t_end_s: float) -> pd.DataFrame:
        seg = segments_from_breakpoints(self.bps, t_end_s, self.psi0_deg, self.t_start)
        return split_segments(seg, self.split_s) if self.split_s else seg


def heading_segment_metrics(
    err: pd.DataFrame, segments: pd.DataFrame, opts: MetricOptions = MetricOptions()
) -> pd.DataFrame:
    """Per-segment heading metrics (:data:`SEGMENT_METRICS`) from :func:`heading_error`.

    e = wrap(psi_ref - psi) in deg; integrals by the trapezoid rule within a segment;
    overshoot/settling only on constant (step/hold) segments, measured from the boundary
    time t0 with band = max(settle_frac |step|, settle_min_deg), step = ref - psi at the
    segment's first sample. Sums are exact (:class:`~auvlog.replay.metrics.accumulate.
    ExactSum`), whatever chunks the samples came in.
    """
    h = HeadingStats(segments, opts)
    h.add(err)
    return h.result()[1]


def heading_metrics(
    err: pd.DataFrame, segments: pd.DataFrame | None, opts: MetricOptions = MetricOptions()
) -> tuple[dict[str, float], pd.DataFrame]:
    """Run-level heading metrics (``heading_*``) and the per-segment table.

    Over the whole run: RMS, max |e|, IAE, ISE (trapezoid over all samples); ITAE is the
    sum of the segments' ITAE (time from each segment start). Overshoot and settling are
    the largest over the ``step`` segments; the steady-state error is the last segment's.
    """
    h = HeadingStats(segments, opts)
    h.add(err)
    return h.result()


def _run_level(vals: dict[str, float], segs: pd.DataFrame) -> dict[str, float]:
    """The segment-derived run values (ITAE, overshoot, settling, steady state) added to
    ``vals``."""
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
    return vals
