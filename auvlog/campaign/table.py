"""The campaign folder as the campaign writes it: result rows on disk, the keep policy and
pruning, the results table.

Reading the folder (layout, rows, table, worst-first order) is ``auvlog.replay.campaign_table``,
shared with the report; this module adds what only the writer does.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from auvlog.campaign.spec import KeepPolicy
from auvlog.files import write_json_atomic
from auvlog.replay.campaign_table import ROWS, assemble_table, read_rows, worst_order

__all__ = ["assemble_table", "atomic_json", "keep_set", "prune", "read_rows", "write_row"]


def write_row(out: Path, row: Mapping[str, Any], suffix: str = "") -> None:
    """``rows/<run_id><suffix>.json`` written atomically (temp file + rename): a campaign
    killed mid-write leaves no half row for ``--resume`` to trust."""
    write_json_atomic(out / ROWS / f"{row['run_id']}{suffix}.json", dict(row), default=float)


def atomic_json(path: Path, data: Any) -> None:
    """``data`` as indented JSON at ``path``, written atomically."""
    write_json_atomic(path, data, indent=2, default=str)


def keep_set(rows: Iterable[Mapping[str, Any]], keep: KeepPolicy) -> set[str]:
    """run_ids whose folders the keep policy keeps (per case: worst K by the case's
    metric, and failed runs up to ``max_failed``, worst first)."""
    by_case: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        by_case.setdefault(r["case"], []).append(r)
    out: set[str] = set()
    for rs in by_case.values():
        by = rs[0].get("keep_by") or keep.by
        order = worst_order(rs, by, keep.worst_is) if by else rs
        if by:
            out.update(r["run_id"] for r in order[: keep.worst])
        if keep.failed:
            failed = [r for r in order if not r.get("passed", False)]
            out.update(r["run_id"] for r in failed[: keep.max_failed])
    return out


def prune(rows: Iterable[Mapping[str, Any]], keep: KeepPolicy) -> None:
    """Delete the run folders of ``rows`` that the keep policy does not keep."""
    rows = list(rows)
    kept = keep_set(rows, keep)
    for r in rows:
        d = r.get("run_dir")
        if d and r["run_id"] not in kept and Path(d).is_dir():
            shutil.rmtree(d, ignore_errors=True)
