"""The batch engine of a campaign (``auvlog campaign SPEC --batch``): the runs of a case
stepped together by ``auvlog.sim.control.batch``, judged by the metrics of
``auvlog.replay.metrics.batch``.

A worker gets a chunk of one case's tasks (``execute_batch``), loads each run's record
(the same ``load_scenario`` of the draw as every other mode), groups the runs that share
controller, task, step and servo, runs each group as one batch and returns one result
row per run, shaped like the in-process row (``auvlog.campaign.worker``) but with the
metrics of :data:`auvlog.replay.metrics.batch.BATCH_METRICS` only (the scalar row has them all).

What the batch engine does not do falls back to the scalar in-process loop, said once:
a case whose limits or keep metric are not batch metrics, or whose controller is neither
one of the thesis' three nor a plugin with ``step_batch``, runs in-process
(``case_fallback``); a run with sensor noise runs
on the scalar loop inside its chunk. Link faults are ignored, as in every in-process run.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from auvlog.campaign.draw import RunTask, _record_inputs
from auvlog.campaign.spec import CaseSpec
from auvlog.campaign.worker import _judge, execute_here
from auvlog.files import MAX_TOML_BYTES, parse_toml, read_input_text
from auvlog.plugins import controller_of
from auvlog.record import RunRecord
from auvlog.replay.metrics.batch import BATCH_METRICS, BatchMetrics
from auvlog.replay.metrics.catalogue import DEG
from auvlog.replay.metrics.limits import parse_check
from auvlog.sim.control.batch import (
    BatchController,
    BatchPlant,
    StepView,
    run_batch,
    unsupported,
    wrap,
)
from auvlog.sim.processes.inprocess import wire_task
from auvlog.sim.wire import mission_roundtrip

__all__ = ["case_fallback", "execute_batch"]


def case_fallback(case: CaseSpec, rec: RunRecord) -> str | None:
    """Why case ``case`` (its base record ``rec``) cannot run on the batch engine, in a
    few words (None: it can)."""
    names = [parse_check(e).name for e in case.limits] + ([case.keep_by] if case.keep_by
                                                          else [])
    missing = sorted({n for n in names if n not in BATCH_METRICS})
    if missing:
        return f"metric {', '.join(missing)} is not a batch metric (docs/campaigns.md)"
    if rec.task.zigzag is not None:
        return ("a closed-loop zig-zag: its reference switches on each run's own heading, "
                "which the batch engine's shared reference does not")
    if not rec.plant.linear_exact:
        return (f"vehicle {rec.plant.vehicle} is not a linear (A, B) plant, which is all the "
                "batch engine steps")
    return unsupported(controller_of(rec)[0])


def _scalar_only(rec: RunRecord) -> bool:
    """A run the batch cannot step: sensor noise (a seeded draw per run and step)."""
    nz = rec.plant.noise
    return nz.heading_rad > 0 or nz.yaw_rate_radps > 0 or nz.position_m > 0


def _shared(rec: RunRecord) -> tuple[Any, ...]:
    """What every run of one batch shares (the per-run plant aside)."""
    return (rec.dt_ms, rec.steps, rec.actuator, rec.rudder_norm_rad, rec.controller.type,
            rec.controller.params, rec.task, rec.stop_on_complete)


def _metrics(recs: list[RunRecord], ctl: BatchController, times: np.ndarray) -> BatchMetrics:
    """The accumulators the scalar metrics would fill for these runs."""
    rec = recs[0]
    ref = rec.task.reference
    bps = ([[t, h * DEG] for t, h in zip(ref.times_s, ref.headings_rad, strict=True)]
           if ref is not None else None)
    wps = None
    if ctl.mission:
        wps = np.array([[w.x_m, w.y_m, w.watch_radius_m]
                        for w in mission_roundtrip(rec.task.waypoints)], float)
    u0 = np.array([r.plant.u0_mps for r in recs])
    return BatchMetrics(len(recs), BATCH_METRICS, times, breakpoints_deg=bps, waypoints=wps,
                        u0_mps=u0, observer=ctl.observer is not None)


def run_group(recs: list[RunRecord], watch: Callable[[StepView], None] | None = None
              ) -> dict[str, np.ndarray]:
    """Metric name -> values (one per run) of runs that share ``_shared``; ``watch`` sees
    every step too (the tests record the heading with it)."""
    rec = recs[0]
    cls, params = controller_of(rec)
    scalar = cls(rec.design_context(), params)
    ctl = BatchController(scalar, wire_task(rec.task), params)
    plant = BatchPlant.from_models([r.plant.plant_linear().si() for r in recs],
                                   [r.plant.current_ne_mps for r in recs],
                                   [r.plant.initial for r in recs])
    times = np.array([(k * rec.dt_ms) / 1000.0 for k in range(rec.steps)])
    acc = _metrics(recs, ctl, times)

    def on_step(v: StepView) -> None:
        est = v.out.estimate
        acc.add(v.k, v.active, wrap(v.state[2]), v.out.psi_ref, v.state[3], v.state[4],
                est[2] if est is not None else None, v.out.wp_index, v.out.done)
        if watch is not None:
            watch(v)

    run_batch(plant, ctl, rec.actuator, rec.dt_ms, rec.steps, rec.rudder_norm_rad,
              rec.stop_on_complete, on_step, kinematics=ctl.kinematics)
    return acc.result()


def _row(task: RunTask, rec: RunRecord, values: dict[str, float]) -> dict[str, Any]:
    """The result row of one batch run (the in-process row's keys, batch metrics only)."""
    row: dict[str, Any] = {"run_id": task.run_id, "case": task.case, "index": task.index,
                           "scenario": task.scenario, "mode": task.mode,
                           "host": os.uname().nodename, "pid": os.getpid(),
                           "started_at": time.time()}
    row.update({**_record_inputs(rec), **task.inputs})
    row["controller"] = rec.controller.type
    row.update(values)
    fails = _judge(values, task.limits)
    row.update(exit_code=0, status="ok", error="", warnings="", passed=not fails,
               failed_limits="; ".join(fails))
    return row


def _scalar_row(task: RunTask, rec: RunRecord | None) -> dict[str, Any]:
    """The run on the scalar in-process loop, with the record's inputs (``generate``)."""
    inputs = {**_record_inputs(rec), **task.inputs} if rec is not None else task.inputs
    return execute_here(dataclasses.replace(task, mode="in-process", inputs=inputs))


def _warned(row: dict[str, Any], why: str) -> dict[str, Any]:
    """``row`` with ``why`` (if any) added to its warnings."""
    if why and row.get("status") == "ok":
        row["warnings"] = "; ".join(w for w in (row.get("warnings", ""), why) if w)
    return row


class _Loader:
    """``load_scenario`` of many draws of one base scenario: the file is read, parsed and
    its ``base`` chain resolved once, each draw's overrides merged as ``load_scenario``
    merges them (``auvlog.scenario.scenario_data``: a controller table of another type
    replaces the scenario's, as every ``auvlog compare`` case of a controller other than
    the scenario's own needs), then ``record_from_data``, the same validation and
    resolution (``Table`` never changes the data it reads)."""

    def __init__(self) -> None:
        self.raw: dict[str, tuple[dict[str, Any], Path]] = {}

    def __call__(self, scenario: str, overrides: dict[str, Any]) -> RunRecord:
        from auvlog.scenario import load_scenario, record_from_data, scenario_data

        if scenario not in self.raw:
            rec = load_scenario(scenario)  # resolves the name, and the errors say it
            p = Path(rec.source)
            raw = parse_toml(read_input_text(p, MAX_TOML_BYTES), str(p))
            self.raw[scenario] = (scenario_data(raw, p), p)
        raw, p = self.raw[scenario]
        return record_from_data(scenario_data(raw, p, overrides), p)


def execute_batch(tasks: list[RunTask]) -> list[dict[str, Any]]:
    """The rows of ``tasks`` (one case's), stepped as batches; never raises for a run
    (a run whose scenario does not load is an error row, as in ``execute_here``)."""
    load_scenario = _Loader()
    t0 = time.perf_counter()
    rows: dict[str, dict[str, Any]] = {}
    groups: dict[tuple[Any, ...], list[tuple[RunTask, RunRecord]]] = {}
    for task in tasks:
        why = ""
        try:
            rec = load_scenario(task.scenario, task.overrides)
        except Exception as exc:  # execute_here records why, or succeeds: then say it
            rec = None
            why = f"batch loader failed ({type(exc).__name__}: {exc}); run on the scalar loop"
        if rec is None or _scalar_only(rec) or task.mode == "in-process":
            rows[task.run_id] = _warned(_scalar_row(task, rec), why)
            continue
        groups.setdefault(_shared(rec), []).append((task, rec))
    batch_ids: set[str] = set()
    for members in groups.values():
        recs = [r for _, r in members]
        try:
            vals = run_group(recs)
        except Exception as exc:  # a plugin's step_batch: its runs go to the scalar loop
            why = f"batch engine refused ({type(exc).__name__}: {exc}); run on the scalar loop"
            for task, rec in members:
                rows[task.run_id] = _warned(_scalar_row(task, rec), why)
            continue
        for j, (task, rec) in enumerate(members):
            rows[task.run_id] = _row(task, rec, {k: float(v[j]) for k, v in vals.items()})
            batch_ids.add(task.run_id)
    share = (time.perf_counter() - t0) / max(1, len(tasks))
    for rid in batch_ids:
        rows[rid]["wall_s"] = share
    return [rows[t.run_id] for t in tasks]
