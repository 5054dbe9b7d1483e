"""``auvlog compare``: fly controllers through a suite on the same paired draws and write
the scorecard.

One campaign per suite scenario (``auvlog.campaign.suite``), one case per controller
whose task kind fits it, each under ``OUT/campaigns/<scenario>/`` (a campaign folder like
any other: ``auvlog campaign-report`` reads it), then ``auvlog.replay.scorecard`` writes
``OUT/compare.json``, ``compare.md`` and ``compare.html``.

Engines: ``batch`` (the default: the thesis' controllers and plugins with a
``step_batch`` stepped together as arrays, any other controller falls back to the
in-process loop; a scenario whose compared
metrics are not all batch metrics runs in-process), ``in-process``, or ``sil`` (real SIL
pairs); a suite scenario that says ``sil = true`` (link faults) is flown as SIL pairs
whatever the engine. The kept runs are re-run as SIL pairs per the suite's ``[keep]``
unless ``sil_rerun`` is False.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from auvlog.campaign.run import run_campaign
from auvlog.campaign.spec import SpecError
from auvlog.campaign.suite import Contender, Suite, suite_campaigns

__all__ = ["ENGINES", "CompareResult", "run_compare"]

ENGINES = ("batch", "in-process", "sil")


@dataclass
class CompareResult:
    """What ``run_compare`` wrote and ran."""

    out: Path
    paths: dict[str, Path]
    """compare.json, compare.md, compare.html."""
    entries: list[dict[str, Any]]
    wall_s: float


def _engine(engine: str, sil: bool, metrics: tuple[str, ...]) -> str:
    """The engine one suite scenario runs on (see the module docstring)."""
    if sil:
        return "sil"
    if engine == "batch":
        from auvlog.replay.metrics.batch import BATCH_METRICS

        if any(m not in BATCH_METRICS for m in metrics):
            return "in-process"
    return engine


def run_compare(contenders: list[Contender], suite: Suite, out: Path, *,
                runs: int | None = None, seed: int | None = None, workers: int = 2,
                engine: str = "batch", sil_rerun: bool | None = None,
                progress: bool = True) -> CompareResult:
    """Fly ``contenders`` through ``suite`` into ``out`` (new or empty) and write the
    scorecard. ``SpecError`` (one line) for a bad suite, controller or folder."""
    from auvlog import __version__
    from auvlog.replay.scorecard import write_scorecard
    from auvlog.runfolder import git_revision

    if engine not in ENGINES:
        raise SpecError(f"--engine: must be one of {', '.join(ENGINES)} (got {engine!r})")
    names = [c.name for c in contenders]
    if len(set(names)) != len(names) or len(names) < 2:
        raise SpecError(f"controllers: give at least two, with distinct names (got "
                        f"{', '.join(names)}; NAME=TYPE names one)")
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise SpecError(f"{out}: exists and is not empty (give a new --out)")
    camps = suite_campaigns(suite, contenders, runs, seed)  # every spec valid, then run
    t0 = time.monotonic()
    entries = []
    for c in camps:
        s = c.scenario
        e: dict[str, Any] = {"name": s.name, "scenario": s.scenario, "task": s.task,
                             "limits": list(s.limits), "metrics": list(s.metrics),
                             "flown": [f.name for f in c.flown], "skipped": c.skipped,
                             "dir": "", "engine": ""}
        if c.spec is not None:
            eng = _engine(engine, s.sil, s.metrics)
            d = out / "campaigns" / s.name
            t1 = time.monotonic()
            run_campaign(c.spec, d, workers=workers, in_process=eng == "in-process",
                         batch=eng == "batch", progress=progress, sil_rerun=sil_rerun)
            e.update(dir=str(d), engine=eng, wall_s=time.monotonic() - t1)
        entries.append(e)
    wall = time.monotonic() - t0
    meta = {"suite": suite.name, "suite_source": suite.source,
            "runs": runs or suite.runs, "seed": suite.seed if seed is None else seed,
            "engine": engine, "draws": "paired", "wall_s": wall,
            "controllers": [c.__dict__ for c in contenders],
            "auvlog_version": __version__, "git_revision": git_revision()}
    paths = write_scorecard(out, entries, meta)
    return CompareResult(out, paths, entries, wall)
