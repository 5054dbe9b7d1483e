"""Output of the metrics of one or several runs side by side: a plain text table,
Markdown, JSON or CSV (:func:`format_metrics`), a column per run and the differences
against the first; also the table pieces the report reuses (:func:`metrics_rows`,
:func:`markdown_table`, :func:`run_labels`, ``_fmt``).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from auvlog.replay.metrics.catalogue import LEG_METRICS, METRICS, SEGMENT_METRICS, WAYPOINT_METRICS
from auvlog.replay.metrics.run import RunMetrics


def _fmt(v: float) -> str:
    """A table cell: ``-`` for NaN, integers without a point, else about 4 digits."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if float(v).is_integer() and abs(v) < 1e12:
        return f"{int(v)}"
    return f"{v:.4g}" if abs(v) >= 1e4 or abs(v) < 1e-3 else f"{v:.4f}".rstrip("0").rstrip(".")


def _unit(name: str) -> str:
    """Unit of a metric or ``seg<i>.``/``leg<i>.``/``wp<i>.`` column name ("" if unknown)."""
    base = name.split(".", 1)[1] if "." in name else name
    for table in (METRICS, SEGMENT_METRICS, LEG_METRICS, WAYPOINT_METRICS):
        if base in table and (name == base or table is not METRICS):
            return table[base][0]
    return ""


def folder_labels(results: Sequence[RunMetrics]) -> list[str]:
    """The folder names, the full paths when two share a name (report sections, files)."""
    names = [r.name for r in results]
    if len(set(names)) < len(names):
        return [str(r.path) for r in results]
    return names


def run_labels(results: Sequence[RunMetrics]) -> list[str]:
    """Column labels, the first of these that tells the runs apart: the controller
    (its class name for a MODULE:CLASS or FILE.py:CLASS type), controller/scenario,
    controller/folder, the full paths. Controllers are compared by name."""
    ctrl = [(str(r.info.get("controller") or "")).rpartition(":")[2] or "?" for r in results]
    for labels in (ctrl, [f"{c}/{r.info.get('scenario') or '?'}" for c, r in
                          zip(ctrl, results, strict=True)],
                   [f"{c}/{r.name}" for c, r in zip(ctrl, results, strict=True)]):
        if len(set(labels)) == len(labels):
            return labels
    return [str(r.path) for r in results]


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
    """A JSON-safe scalar: numpy numbers as Python ones, NaN/inf as None (null)."""
    if isinstance(v, bool | np.bool_):
        return bool(v)
    if isinstance(v, int | np.integer):
        return int(v)
    if isinstance(v, float | np.floating):
        return None if not math.isfinite(float(v)) else float(v)
    return v


def _records(df: pd.DataFrame, key: str) -> list[dict[str, Any]]:
    """A table as JSON records, its index as column ``key``; [] for an empty table."""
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
        return _format_json(results, per_leg)
    header, rows, names = metrics_rows(results, per_leg)
    if fmt == "markdown":
        return markdown_table(header, rows)
    if fmt == "csv":
        return _format_csv(results, per_leg, header, names)
    if fmt == "table":
        return text_table(header, rows)
    raise ValueError(f"unknown format {fmt!r} (table, markdown, json, csv)")


def _format_json(results: Sequence[RunMetrics], per_leg: bool) -> str:
    """The ``json`` document: runs (with the tables when ``per_leg``), differences
    against the first run (when several), units; NaN/inf as null."""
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


def _format_csv(results: Sequence[RunMetrics], per_leg: bool, header: Sequence[str],
                names: Sequence[str]) -> str:
    """The ``csv`` table: the rows of :func:`metrics_rows` with full-precision ``repr``
    numbers instead of the rounded ones (empty cells for NaN/inf)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    flats = [r.flat(per_leg) for r in results]
    for k in names:
        vs = [flats[i].get(k, math.nan) for i in range(len(results))]
        w.writerow([k, _unit(k), *(repr(v) if math.isfinite(v) else "" for v in vs),
                    *(repr(v - vs[0]) if math.isfinite(v - vs[0]) else "" for v in vs[1:])])
    return buf.getvalue()
