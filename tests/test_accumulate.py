"""The reductions the metrics are made of (auvlog.replay.metrics.accumulate): the same
bits whatever the chunks they are fed in, exact sums, numpy's percentiles and medians
(in memory and from a spill file), the settling time and unwrap carried across chunks.

Random data with a fixed seed, cut at random places; the exact answers come from
``fractions.Fraction`` and from numpy itself on the whole array.
"""

from __future__ import annotations

import itertools
import math
from fractions import Fraction

import numpy as np
import pandas as pd
import pytest

from auvlog.replay.metrics.accumulate import (
    ExactSum,
    Moments,
    OrderStats,
    Settle,
    Trapezoid,
    exact_sum,
)
from auvlog.replay.metrics.heading import CommandSegments, segments_from_command
from auvlog.replay.metrics.mission import _unwrap

RNG = np.random.default_rng(20261221)


def _cuts(n: int, k: int = 6) -> list[tuple[int, int]]:
    c = sorted(set(RNG.integers(0, n + 1, k).tolist()) | {0, n})
    return list(itertools.pairwise(c))


def _series(n: int, wide: bool) -> np.ndarray:
    x = RNG.standard_normal(n)
    if wide:  # exponents over most of the float64 range, subnormals too
        x = x * 10.0 ** RNG.integers(-320, 300, n).astype(float)
    return x


@pytest.mark.parametrize("wide", [False, True])
def test_the_exact_sum_is_the_sum_rounded_once_whatever_the_chunks(wide):
    for _ in range(40):
        x = _series(int(RNG.integers(1, 4000)), wide)
        want = float(sum(map(Fraction, x.tolist())))
        s = ExactSum()
        for a, b in _cuts(len(x)):
            s.add(x[a:b])
        assert s.value == want == math.fsum(x)
    # pairwise summation differs from it on cancelling data: the cut points would matter
    x = np.array([1e16, 1.0, -1e16] * 100 + [3.0])
    assert exact_sum(x) == 103.0 and float(np.sum(x)) != 103.0


def test_nan_and_infinity_rule_the_exact_sum_as_they_rule_np_sum():
    assert math.isnan(exact_sum(np.array([1.0, np.nan, 2.0])))
    assert exact_sum(np.array([1.0, np.inf])) == np.inf
    assert math.isnan(exact_sum(np.array([np.inf, -np.inf])))
    assert exact_sum(np.zeros(0)) == 0.0
    assert exact_sum(np.array([5e-324, 5e-324])) == 1e-323  # subnormals, exactly
    assert exact_sum(np.array([1.7e308, 1.7e308])) == np.inf  # beyond the float range
    assert exact_sum(np.array([-1.7e308, -1.7e308])) == -np.inf
    assert exact_sum(np.array([1.7e308, 1.7e308, -1.7e308])) == 1.7e308  # exact on the way


@pytest.mark.parametrize("spill", [None, 7, 300])
def test_order_statistics_are_numpys_in_memory_and_from_the_spill_file(spill):
    for trial in range(30):
        n = int(RNG.integers(1, 3000))
        x = _series(n, wide=trial % 2 == 1)
        if trial % 3 == 0:  # many equal values: a bucket that never gets small
            x = np.round(x, 1)
        o = OrderStats(spill)
        for a, b in _cuts(n):
            o.add(x[a:b])
        assert o.n == n
        for q in (0, 5, 37.3, 50, 95, 99, 100):
            assert o.percentile(q) == np.percentile(x, q), (trial, q)
        assert o.median() == np.median(x)
        o.close()
    o = OrderStats(4)
    o.add(np.array([np.nan, 2.0, 1.0, np.nan]))
    assert o.n == 2 and o.median() == 1.5  # NaN dropped, as np.nanmedian
    assert math.isnan(OrderStats().percentile(95)) and math.isnan(OrderStats().median())


def test_a_spilling_accumulator_holds_a_bounded_number_of_values():
    o = OrderStats(1000)
    for _ in range(50):
        o.add(RNG.standard_normal(997))
        assert o._held <= 1000 + 997  # the rest is in its file
    assert o._file is not None and o.n == 50 * 997
    o.close()


def _settle_brute(t: np.ndarray, a: np.ndarray, band: float, t0: float) -> float:
    """The settling time written out sample by sample, independently of Settle (and of
    signals.settling_time, which is Settle fed once): walk back from the end to the
    last sample outside the band (a > band; a == band is inside) and interpolate the
    crossing linearly towards the sample after it."""
    for k in range(len(t) - 1, -1, -1):
        if a[k] > band:
            if k == len(t) - 1:
                return math.nan
            frac = (a[k] - band) / (a[k] - a[k + 1])
            return float(t[k] + frac * (t[k + 1] - t[k]) - t0)
    return 0.0


def test_the_settling_time_fed_in_chunks_is_the_brute_force_one():
    """Settle on uneven steps (dt in (0.05, 1)) against the brute force above, fed in
    random chunks and in chunks cut right after the last sample outside (the sample
    after it comes in the next chunk); decaying errors so that most series settle, with
    each outcome (settled, never outside, outside at the end) seen."""
    kinds = set()
    for _ in range(40):
        n = int(RNG.integers(2, 400))
        t = np.cumsum(RNG.random(n) * 0.95 + 0.05)
        a = np.abs(RNG.standard_normal(n)) * np.exp(-8 * t / t[-1])
        band = float(RNG.choice([0.003, 0.05, 0.3, 10.0]))
        if RNG.random() < 0.2:
            a[-1] = 2 * band  # one last excursion: not settled
        t0 = float(t[0]) - float(RNG.random())
        want = _settle_brute(t, a, band, t0)
        kinds.add("nan" if math.isnan(want) else ("zero" if want == 0.0 else "settled"))
        out = np.nonzero(a > band)[0]
        cuts = [_cuts(n)]
        if len(out) and out[-1] + 1 < n:
            k = int(out[-1]) + 1
            cuts.append([(0, k), (k, n)])
        for cut in cuts:
            s = Settle(band, t0)
            for i, j in cut:
                s.add(t[i:j], a[i:j])
            assert s.value == pytest.approx(want, rel=1e-12, abs=1e-12, nan_ok=True), cut
    assert kinds == {"nan", "zero", "settled"}


def test_a_sample_on_the_band_edge_is_inside_it():
    """|e| == band is settled (docs/metrics.md: outside means above the band): the last
    sample outside is t = 0 (1.0), the crossing at t = 1 where the error reaches 0.5."""
    s = Settle(0.5, 0.0)
    s.add(np.array([0.0, 1.0, 2.0, 3.0]), np.array([1.0, 0.5, 0.5, 0.2]))
    assert s.value == 1.0


def test_unwrap_carried_across_chunks_is_np_unwrap():
    for _ in range(20):
        n = int(RNG.integers(1, 3000))
        p = np.angle(np.exp(1j * np.cumsum(RNG.standard_normal(n) * 1.5)))
        out, carry = [], None
        for a, b in _cuts(n):
            if b > a:
                u, carry = _unwrap(p[a:b], carry)
                out.append(u)
        assert np.array_equal(np.concatenate(out), np.unwrap(p))


def test_command_segments_fed_in_chunks_are_those_of_the_whole_command():
    t = np.arange(0.0, 60.0, 0.1)
    ref = np.where(t < 10, 0.0, np.where(t < 20, 0.3, 0.3 + 0.01 * (t - 20)))
    ref = np.where(t >= 40, -0.2, ref)
    rate = np.where((t >= 20) & (t < 40), 0.01, 0.0)
    cmd = pd.DataFrame({"psi_ref_rad": ref, "psi_ref_rate_radps": rate},
                       index=pd.Index(t, name="t_sim_s"))
    whole = segments_from_command(cmd, psi0_deg=0.0)
    assert whole["kind"].tolist() == ["hold", "step", "ramp", "step"]
    c = CommandSegments()
    c.begin(0.0, 0.0)
    for a, b in _cuts(len(t), 9):
        c.add(cmd.iloc[a:b])
    pd.testing.assert_frame_equal(c.table(math.inf), whole)


def test_match_times_is_the_brute_force_nearest_partner_within_the_tolerance():
    """For each left time the nearest right time (ties: the earlier time), kept when within
    tol_s: checked against an argmin over every pair, on grids where ties, exact hits,
    times outside the right range and the tolerance edge all occur."""
    from auvlog.replay.metrics.signals import match_times

    rng = np.random.default_rng(7)
    for _ in range(200):
        tr = np.sort(rng.integers(0, 40, rng.integers(1, 12))) / 8.0  # exact in binary
        tl = rng.integers(-8, 48, rng.integers(0, 15)) / 8.0
        tol = float(rng.choice([0.0, 0.125, 0.25]))
        i, j = match_times(tl, tr, tol)
        want_i, want_j = [], []
        for k, t in enumerate(tl):
            d = np.abs(tr - t)
            best = int(np.argmin(d))  # the first of equal distances
            if d[best] <= tol:
                want_i.append(k)
                want_j.append(best)
        # the partner's time (equal right times are the same partner)
        assert i.tolist() == want_i and tr[j].tolist() == tr[want_j].tolist(), (tl, tr, tol)
    # the default tolerance is 1 us (timestamps of one step on both sides)
    assert match_times([0.0, 5.0], [0.9e-6, 5.0 + 1.5e-6])[0].tolist() == [0]
    e = match_times([], [1.0])
    assert len(e[0]) == len(e[1]) == 0 and len(match_times([1.0], [])[0]) == 0


def test_the_trapezoid_fed_in_chunks_is_the_exact_trapezoid_on_uneven_times():
    """Trapezoid: sum of (f_k + f_k+1) / 2 * (t_k+1 - t_k), computed in Fractions, on
    uneven steps (dt in (0, 1): every other test of it had dt = 1, where ``/ dt`` is
    ``* dt``), cut into chunks whose last sample is carried; NaN without samples, 0 with
    one."""
    for _ in range(20):
        n = int(RNG.integers(2, 300))
        t = np.cumsum(RNG.random(n) * 0.9 + 0.05)
        f = RNG.standard_normal(n)
        tz = Trapezoid()
        for i, j in _cuts(n):
            tz.add(t[i:j], f[i:j])
        ft, ff = [Fraction(x) for x in t], [Fraction(x) for x in f]
        want = sum((ff[k] + ff[k + 1]) / 2 * (ft[k + 1] - ft[k]) for k in range(n - 1))
        assert abs(tz.value - float(want)) <= 1e-12 * max(1.0, abs(float(want)))
    empty, one = Trapezoid(), Trapezoid()
    empty.add(np.zeros(0), np.zeros(0))
    one.add(np.array([3.0]), np.array([7.0]))
    assert math.isnan(empty.value) and one.value == 0.0


def test_moments_are_the_rms_and_max_abs_of_the_finite_samples():
    """Moments against numpy on the finite samples of chunks holding NaN and inf; NaN
    for both with no finite sample (an all-NaN chunk counts none)."""
    x = RNG.standard_normal(500) * 3.0
    x[RNG.integers(0, 500, 40)] = np.nan
    x[[7, 300]] = [np.inf, -np.inf]
    m = Moments()
    for i, j in _cuts(len(x)):
        m.add(x[i:j])
    fin = x[np.isfinite(x)]
    assert m.n == len(fin)
    assert m.rms == pytest.approx(math.sqrt(np.mean(fin * fin)), rel=1e-14)
    assert m.absmax == float(np.abs(fin).max())
    none = Moments()
    assert len(none.add(np.array([np.nan, np.inf]))) == 0
    assert none.n == 0 and math.isnan(none.rms) and math.isnan(none.absmax)


def test_a_settling_time_without_samples_is_nan_even_with_its_start_given():
    """A segment that got no samples has no settling time (NaN), not 0 s: _Segment
    gives Settle its start t0 before any sample."""
    s = Settle(0.5, t0=5.0)
    s.add(np.zeros(0), np.zeros(0))
    assert math.isnan(s.value)
