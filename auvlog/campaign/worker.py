"""One run of a campaign, as a worker executes it: in-process or as a SIL pair, judged
against its limits, returned as one result row.

Runs in a pool worker, a Dask worker, or a child ``python -m auvlog.campaign`` (the
Dask case of a SIL run: see ``execute``).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterable, Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

from auvlog.campaign.draw import RunTask

__all__ = ["child_main", "close_pair", "execute", "execute_here", "frame_inputs",
           "warm_pair"]

#: The child a worker thread starts for a SIL run (``auvlog/campaign/__main__.py``).
CHILD_MODULE = "auvlog.campaign"


def frame_inputs(result: Any) -> Any:
    """``auvlog.replay.metrics.RunInputs`` from an in-process
    ``auvlog.sim.processes.inprocess.Result``: the frame mapped onto the MCAP channel fields
    (``/plant/state`` with the final state appended, ``/controller/command``,
    ``/controller/guidance``, ``/controller/estimate``, ``/controller/mission``) with the run
    record, so the same pure metric functions give the same numbers as for the SIL run
    folder."""
    import numpy as np
    import pandas as pd

    from auvlog.channels import MODE_VALUES
    from auvlog.internals import TOPIC as INTERNALS_TOPIC
    from auvlog.replay.metrics import RunInputs
    from auvlog.sim.angles import wrap_angle
    from auvlog.sim.processes.inprocess import INTERNAL_COLUMN
    from auvlog.sim.wire import mission_roundtrip

    rec, f = result.record, result.frame
    # the surge speed as the plant logs it (/plant/state u0_mps): constant for ARIES
    u0 = f.get("u_mps", rec.plant.u0_mps)
    # rudder_cmd_rad as the plant logs it: at t_k, the command received at step k-1;
    # ``rudder_roundtrip`` over the column at once (float32 of the normalised command,
    # beyond its range +/-inf as there: bit for bit; a Python call per step was 6 % of
    # a scalar campaign run)
    norm = rec.rudder_norm_rad
    with np.errstate(over="ignore"):
        received = list((f["total_rad"].to_numpy(float) / norm).astype(np.float32)
                        .astype(float) * norm)
    st = pd.DataFrame({"v_mps": f["v_mps"], "r_radps": f["r_radps"], "psi_rad": f["psi_rad"],
                       "x_m": f["x_m"], "y_m": f["y_m"], "rudder_rad": f["rudder_prev_rad"],
                       "rudder_cmd_rad": [0.0, *received[:-1]][: len(f)], "u0_mps": u0})
    fs = f.attrs.get("final_state")
    if fs is not None and len(f):
        t_last = round(float(f.index[-1]) * 1000 + rec.dt_s * 1000) / 1000.0
        st.loc[t_last] = [fs.v, fs.r, wrap_angle(fs.psi), fs.x, fs.y, fs.rudder, received[-1],
                          f.attrs.get("final_u_mps", rec.plant.u0_mps)]
    st.index.name = "t_sim_s"
    cmd = f[["nominal_rad", "switching_rad", "total_rad", "applied_rad", "sigma",
             "psi_ref_rad"]].copy()
    cmd.index.name = "t_sim_s"
    topics: dict[str, pd.DataFrame] = {"/plant/state": st, "/controller/command": cmd}
    if (f["wp_index"] >= 0).any():  # the controller reported guidance (GuidanceStatus)
        g = f[["wp_index", "xte_m", "along_track_m", "wp_dist_m"]].copy()
        g["mode"] = f["mode"].map(MODE_VALUES).fillna(0).astype(int)
        g["psi_cmd_rad"] = f["psi_ref_rad"]
        g.index.name = "t_sim_s"
        topics["/controller/guidance"] = g
        wps = mission_roundtrip(rec.task.waypoints)
        topics["/controller/mission"] = pd.DataFrame(
            {"waypoints": [[{"x_m": w.x_m, "y_m": w.y_m, "watch_radius_m": w.watch_radius_m}
                            for w in wps]]}, index=pd.Index([0.0], name="t_sim_s"))
    internal = [c for c in f.columns if c.startswith(INTERNAL_COLUMN)]
    if internal:
        topics[INTERNALS_TOPIC] = f[internal].rename(
            columns=lambda c: c.removeprefix(INTERNAL_COLUMN)).rename_axis("t_sim_s")
    if f["v_hat_mps"].notna().any():
        est = f[["v_hat_mps", "r_hat_radps", "psi_hat_rad", "psi_err_rad"]].copy()
        est.index.name = "t_sim_s"
        topics["/controller/estimate"] = est
    return RunInputs(Path(rec.name), topics, rec, "in-process")


def _judge(flat: Mapping[str, float], limits: Iterable[str]) -> list[str]:
    """The limits that do not hold (a metric the run lacks is NaN)."""
    from auvlog.replay.metrics import parse_check

    fails = []
    for e in limits:
        lim = parse_check(e)
        v = flat.get(lim.name, math.nan)
        if not lim.holds(v):
            fails.append(str(lim))
    return fails


#: This process's warm SIL pair (``auvlog.sim.processes.warmpair.WarmPair``), made by its first
#: warm run.
_PAIR: Any = None


def warm_pair() -> Any:
    """This worker's warm pair, started now if it has none (or its last one died)."""
    global _PAIR
    if _PAIR is not None and not _PAIR.alive():
        close_pair()
    if _PAIR is None:
        from multiprocessing.util import Finalize

        from auvlog.sim.processes.warmpair import WarmPair

        _PAIR = WarmPair()
        # run when the pool worker (or this interpreter) exits: the pair ends with it
        Finalize(None, close_pair, exitpriority=10)
    return _PAIR


def close_pair() -> None:
    """End this worker's warm pair (a no-op without one)."""
    global _PAIR
    pair, _PAIR = _PAIR, None
    if pair is not None:
        pair.close()


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def execute(task: RunTask) -> dict[str, Any]:
    """Run one task and return its result row (never raises for a failed run: the row
    says ``status = "error"`` with the message). Runs in a pool or Dask worker.

    A SIL pair needs the main thread (the launcher installs a SIGINT handler); in a
    worker thread (Dask) the run goes through a child ``python -m auvlog.campaign``."""
    if task.mode == "sil" and not _in_main_thread():
        return _execute_in_child(task)
    return execute_here(task)


def _run_metrics(task: RunTask, rec: Any, row: dict[str, Any]) -> tuple[Any, int]:
    """(metrics, exit code) of the run record ``rec`` run the task's way; a SIL run
    records its folder in ``row``."""
    if task.mode == "in-process":
        from auvlog.replay.metrics import compute_inputs
        from auvlog.sim.processes.inprocess import run_in_process

        return compute_inputs(frame_inputs(run_in_process(rec))), 0
    from auvlog.replay.metrics import compute
    from auvlog.sim.processes.launcher import run_sil

    run_dir = Path(task.run_dir)
    if run_dir.exists():
        shutil.rmtree(run_dir)  # a run in flight when the campaign was stopped
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    pair = warm_pair() if task.warm else None
    try:
        code, _ = run_sil(rec, out=run_dir, mode="lockstep", progress=False, pair=pair)
    except BaseException:
        close_pair()
        raise
    if pair is not None and (code != 0 or not pair.alive()):
        close_pair()  # a failed run: the next one starts on a fresh pair
    m = compute(run_dir)
    row["run_dir"] = str(run_dir)
    return m, code


def execute_here(task: RunTask) -> dict[str, Any]:
    """``execute`` in this thread: the row of one run (see ``execute``)."""
    t0 = time.perf_counter()
    row: dict[str, Any] = {"run_id": task.run_id, "case": task.case, "index": task.index,
                           "scenario": task.scenario, "mode": task.mode,
                           "host": os.uname().nodename, "pid": os.getpid(),
                           "started_at": time.time()}
    row.update(task.inputs)
    try:
        from auvlog.scenario import load_scenario

        rec = load_scenario(task.scenario, task.overrides)
        row["controller"] = rec.controller.type
        m, code = _run_metrics(task, rec, row)
        flat = m.flat(per_leg=True)
        row.update(m.values)
        for lim in task.limits:  # per-segment/leg names used by a limit
            name = lim.split("<")[0].split(">")[0].split("=")[0].split("!")[0].strip()
            if name in flat and name not in row:
                row[name] = flat[name]
        fails = _judge(flat, task.limits)
        row["exit_code"] = int(code)
        if code != 0:
            row["status"], row["error"] = "error", f"SIL pair exited {code}"
            fails = ["run error", *fails]
        else:
            row["status"], row["error"] = "ok", ""
        row["warnings"] = "; ".join(m.warnings)
    except Exception as exc:  # the row records it; the campaign goes on
        row.update(status="error", exit_code=-1, error=f"{type(exc).__name__}: {exc}",
                   warnings="")
        row.setdefault("controller", "")
        fails = ["run error"]
    row["passed"] = not fails
    row["failed_limits"] = "; ".join(fails)
    row["wall_s"] = time.perf_counter() - t0
    return row


def _execute_in_child(task: RunTask) -> dict[str, Any]:
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", CHILD_MODULE], input=json.dumps(asdict(task)),
                       capture_output=True, text=True, check=False)
    try:
        row = json.loads(p.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        row = {"run_id": task.run_id, "case": task.case, "index": task.index,
               "scenario": task.scenario, "mode": task.mode, **task.inputs,
               "status": "error", "exit_code": p.returncode, "passed": False,
               "failed_limits": "run error", "controller": "", "warnings": "",
               "error": (p.stderr.strip().splitlines() or ["child failed"])[-1]}
    row["wall_s"] = time.perf_counter() - t0
    return row


def child_main() -> int:
    """``python -m auvlog.campaign``: run the task JSON on stdin, print the row as JSON."""
    # one run per child: a warm pair would only add its own start-up
    task = RunTask(**{**json.loads(sys.stdin.read()), "warm": False})
    print(json.dumps(execute_here(task), default=float))
    return 0
