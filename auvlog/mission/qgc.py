"""QGC WPL 110 waypoint files (QGroundControl / MAVProxy plain-text missions) as items."""

from __future__ import annotations

from collections.abc import Sequence
from os import PathLike

from auvlog.mission.items import MissionItem, WaypointFileError

__all__ = ["read_qgc_wpl", "write_qgc_wpl"]

_WPL_HEADER = "QGC WPL 110"


def read_qgc_wpl(path: str | PathLike[str]) -> list[MissionItem]:
    """Items of a QGC WPL 110 file (12 whitespace-separated columns per line; '#' comments
    and blank lines skipped). Raises WaypointFileError naming file and line."""
    p = str(path)
    try:
        with open(p, encoding="utf-8") as f:
            lines = f.read().splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise WaypointFileError(f"{p}: cannot read: {e}") from e
    if not lines or lines[0].strip() != _WPL_HEADER:
        first = lines[0].strip()[:40] if lines else "(empty file)"
        raise WaypointFileError(f"{p}:1: expected header {_WPL_HEADER!r}, got {first!r}")
    items: list[MissionItem] = []
    for lineno, raw in enumerate(lines[1:], start=2):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        a = line.split()
        if len(a) != 12:
            raise WaypointFileError(f"{p}:{lineno}: expected 12 columns, got {len(a)}")
        try:
            ints = [int(a[k]) for k in (0, 1, 2, 3, 11)]
        except ValueError:
            raise WaypointFileError(
                f"{p}:{lineno}: index/current/frame/command/autocontinue must be integers"
            ) from None
        try:
            fl = [float(a[k]) for k in range(4, 11)]
        except ValueError as e:
            raise WaypointFileError(f"{p}:{lineno}: bad number: {e}") from None
        seq, current, frame, command, autocontinue = ints
        if seq != len(items):
            raise WaypointFileError(f"{p}:{lineno}: index {seq}, expected {len(items)}")
        if not 0 <= frame <= 255 or not 0 <= command <= 65535:
            raise WaypointFileError(f"{p}:{lineno}: frame/command out of range")
        items.append(MissionItem(seq, frame, command, current, autocontinue, *fl))
    return items


def _fmt(v: float) -> str:
    return repr(float(v))


def write_qgc_wpl(path: str | PathLike[str], items: Sequence[MissionItem]) -> None:
    """Write items as a QGC WPL 110 file (tab separated; floats written exactly)."""
    rows = [_WPL_HEADER]
    for k, it in enumerate(items):
        rows.append("\t".join([
            str(k), str(int(it.current)), str(int(it.frame)), str(int(it.command)),
            _fmt(it.param1), _fmt(it.param2), _fmt(it.param3), _fmt(it.param4),
            _fmt(it.x), _fmt(it.y), _fmt(it.z), str(int(it.autocontinue)),
        ]))
    with open(str(path), "w", encoding="utf-8") as f:
        f.write("\n".join(rows) + "\n")
