"""Long runs: metrics and replay read chunk by chunk (``auvlog.mcaplog.stream``,
``auvlog.replay.metrics.stream``, ``auvlog.replay.streaming``) give what the whole-run reading
gives.

Real SIL runs (the ``sil_run`` fixture), read in small batches (``BATCH_MESSAGES`` made
tiny, so a short run is many batches and the two files interleave as in a long one).
Memory per hour is a benchmark (bench/bench_longrun.py), not a test.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pytest

import auvlog.mcaplog.stream as mstream
from auvlog.mcaplog import read_file
from auvlog.replay.metrics import compute, format_metrics
from auvlog.replay.metrics.stream import compute_stream
from auvlog.replay.panels import _RunBuilder
from auvlog.replay.runs import load_run
from auvlog.replay.streaming import prepare_run, stream_run

SCENARIOS = ("fig4-13-waypoints-offset", "fig4-12-observer-estimation-error")


@pytest.fixture(scope="module")
def runs(sil_run):
    return {name: sil_run(name) for name in SCENARIOS}


@pytest.fixture
def small_batches(monkeypatch):
    monkeypatch.setattr(mstream, "BATCH_MESSAGES", 3000)


def test_stream_yields_the_file_in_batches_with_the_same_rows(runs, small_batches):
    path = runs[SCENARIOS[0]] / "plant.mcap"
    whole = read_file(path)
    s = mstream.McapStream(path)
    batches = list(s)
    assert len(batches) > 5  # interleaved with the controller's in iter_run
    for topic, df in whole.topics.items():
        parts = [b[topic] for b in batches if topic in b]
        assert sum(map(len, parts)) == len(df) == s.counts.get(topic, 0)
        if len(df):
            got = np.concatenate([p.index.to_numpy() for p in parts])
            assert np.array_equal(got, df.index.to_numpy())
    assert s.complete and not s.damaged and s.warnings == []


@pytest.mark.parametrize("name", SCENARIOS)
def test_streamed_metrics_are_bit_identical(runs, small_batches, name):
    a, b = compute(runs[name]), compute_stream(runs[name])
    assert format_metrics([a], "json", per_leg=True) == format_metrics([b], "json",
                                                                        per_leg=True)
    assert a.warnings == b.warnings and a.info == b.info
    assert len(a.values) > 30


class Recorder:
    """What a recording is sent, per entity: static archetypes and column rows (arrow)."""

    def __init__(self) -> None:
        self.static: dict[str, list] = {}
        self.cols: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))

    def log(self, path, arch, static=False):
        assert static
        self.static[path] = [c.as_arrow_array() for c in arch.as_component_batches()]

    def send_columns(self, path, indexes, columns):
        for c in [*indexes, *columns]:
            key = c.timeline_name() if hasattr(c, "timeline_name") else str(
                c.component_descriptor())
            self.cols[path][key].append(c.as_arrow_array())


def _flat(arrays) -> np.ndarray:
    """The leaf values of arrow arrays (lists flattened), numbers as float, else objects."""
    out = []
    for a in arrays:
        while pa.types.is_list(a.type) or pa.types.is_fixed_size_list(a.type) or (
                pa.types.is_large_list(a.type)):
            a = pc.list_flatten(a)
        out.append(a.to_numpy(zero_copy_only=False))
    return np.concatenate(out) if out else np.zeros(0)


def _same(a, b) -> bool:
    fa, fb = _flat(a), _flat(b)
    if fa.shape != fb.shape:
        return False
    if fa.dtype.kind in "fiu":  # psi is unwrapped batch by batch: equal within round-off
        return np.allclose(fa.astype(float), fb.astype(float), rtol=1e-12, atol=1e-9,
                           equal_nan=True)
    return list(fa) == list(fb)


def test_streamed_replay_sends_what_the_whole_run_sends(runs, small_batches):
    path = runs[SCENARIOS[0]]
    whole, streamed = Recorder(), Recorder()
    b = _RunBuilder(load_run(path, "r"), "/runs/r", 0, False)
    b.build()
    for batch in b.take():
        batch.send(whole)
    run = prepare_run(path, "r")
    s = stream_run(streamed, run, 0, False)  # type: ignore[arg-type]
    assert s.counts == b.counts and sum(b.counts.values()) > 10_000
    pa, pb = s.run_panels(), b.run_panels()
    assert pa.map_bounds == pb.map_bounds  # sized by the whole trajectory (first pass)
    # the same entities per panel (registered in the order their rows come)
    assert {k: set(v) for k, v in pa.panels.items()} == {k: set(v) for k, v in
                                                          pb.panels.items()}
    assert set(streamed.static) == set(whole.static)
    for p in whole.static:
        assert _same(streamed.static[p], whole.static[p]), p
    assert set(streamed.cols) == set(whole.cols)
    for p, cols in whole.cols.items():
        for k, v in cols.items():
            assert _same(streamed.cols[p][k], v), (p, k)
