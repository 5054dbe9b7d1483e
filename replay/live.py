"""Follow a SIL run while it runs and stream it to a Rerun viewer (``auvlog replay RUN
--follow``).

A separate process (this one) tails the run's growing MCAP files with
:class:`auvlog.mcaplog.McapTail` and, every ``poll_s``, sends the new rows through the
same per-channel code and entity paths as the offline replay (:mod:`auvlog.replay.rerun_export`);
the plant and controller loops are not touched. The blueprint is sent once the manifest
and the first rows are known, and again only when a new panel or entity appears. The
follower stops when the launcher records ``exit_status`` in ``manifest.json`` (or the
launcher process is gone, or ``stop()`` is true), after one final poll; the recording
then holds the same entities and sample counts as ``auvlog replay RUN``.

Latency: a row reaches the viewer within about the writer's chunk flush interval (0.5 s
wall) plus ``poll_s``. See docs/replay.md ("Live").
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import rerun as rr

from auvlog.mcaplog import RUN_FILES, McapTail
from auvlog.record import read_record
from auvlog.replay.blueprint import build_blueprint
from auvlog.replay.overview import log_pictures
from auvlog.replay.rerun_export import ReplayRun, _RunBuilder, run_labels
from auvlog.replay.sinks import new_recording, open_sinks, send_header

__all__ = ["FollowResult", "follow", "run_over"]


@dataclass
class FollowResult:
    """What :func:`follow` did: polls made, rows sent per entity, blueprints sent, when the
    first rows were sent (monotonic s since the start), why it stopped, warnings."""

    polls: int = 0
    counts: dict[str, int] = field(default_factory=dict)
    blueprints: int = 0
    first_rows_s: float | None = None
    reason: str = ""
    warnings: list[str] = field(default_factory=list)
    seconds: float = 0.0


def _read_manifest(run_dir: Path) -> dict[str, Any] | None:
    try:
        m = json.loads((run_dir / "manifest.json").read_text())
    except (OSError, ValueError):  # not there yet (written atomically, so never half)
        return None
    return m if isinstance(m, dict) else None


def _alive(pid: Any) -> bool:
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, ValueError, TypeError, OverflowError):
        return True
    return True


def run_over(manifest: dict[str, Any] | None) -> str:
    """Why the run is over ("" while it runs): the launcher wrote ``exit_status``, or the
    launcher process named in the manifest is gone."""
    if manifest is None:
        return ""
    if "exit_status" in manifest:
        return "exit_status in manifest"
    pid = manifest.get("launcher_pid")
    if pid is not None and not _alive(pid):
        return f"launcher {pid} gone"
    return ""


def follow(run_dir: str | os.PathLike[str], *, connect: str | None = None,
           spawn: bool = False, rrd: str | os.PathLike[str] | None = None,
           poll_s: float = 0.5, stop: Callable[[], bool] = lambda: False,
           grpc_port: int = 9876,
           on_poll: Callable[[int, dict[str, int]], None] | None = None) -> FollowResult:
    """Stream the run in ``run_dir`` to Rerun while it runs; return when it is over.

    ``connect``: gRPC URL of a running viewer (``rerun+http://127.0.0.1:9876/proxy``);
    ``spawn``: start a native viewer on ``grpc_port``; ``rrd``: also write this file (at
    the end it equals the offline replay's content). ``poll_s``: wall seconds between
    polls. ``stop()``: checked every poll; when true (or the run is over) one final poll is
    made and the recording flushed. ``on_poll(k, rows)``: called after each poll with the
    rows sent per entity in it. The run folder must exist; the files may not yet.
    """
    run = Path(run_dir)
    if not run.is_dir():
        raise FileNotFoundError(f"{run}: no such run folder")
    t_start = time.monotonic()
    res = FollowResult()
    label = run_labels([run])[0]

    rec = new_recording()
    sinks = open_sinks(rec, rrd=rrd, spawn=spawn, connect=connect, grpc_port=grpc_port)
    tails = {name: McapTail(run / name) for name in RUN_FILES}
    poller: _Poller | None = None
    try:
        while True:
            manifest = _read_manifest(run)
            why = run_over(manifest) or ("stop requested" if stop() else "")
            final = bool(why)
            if poller is None and manifest is not None:
                poller = _Poller(rec, ReplayRun(run, label, None, read_record(run), manifest,
                                                live=True), res, t_start)
            if poller is not None:
                rows = poller.poll(tails, final)
                if on_poll is not None:
                    on_poll(res.polls, rows)
            if final:
                res.reason = why
                break
            time.sleep(poll_s)
    finally:
        for tail in tails.values():
            tail.close()
        try:
            rec.flush(timeout_sec=30.0)
        finally:
            rec.disconnect()
    if sinks.tmp is not None and sinks.tmp.exists():
        sinks.commit()
    if poller is not None:
        res.counts = dict(poller.builder.counts)
    res.warnings += _notes(tails)
    res.seconds = time.monotonic() - t_start
    return res


class _Poller:
    """Sends what each poll of the tails brings, once the manifest is known: the
    blueprint again only when a panel or entity appeared, then the new rows."""

    def __init__(self, rec: rr.RecordingStream, run: ReplayRun, res: FollowResult,
                 t_start: float) -> None:
        self.rec, self.res, self.t_start = rec, res, t_start
        self.builder = _RunBuilder(run, f"/runs/{run.label}", 0, False)
        self.sent_panels: tuple | None = None
        self.pictures: list[str] = []
        epoch = run.manifest.get("run_epoch_ns")
        send_header(rec, run.label, epoch if isinstance(epoch, int) else None)

    def poll(self, tails: dict[str, McapTail], final: bool) -> dict[str, int]:
        """One poll: feed the new rows, send them; returns the rows sent per entity."""
        topics: dict[str, Any] = {}
        for tail in tails.values():
            topics.update(tail.poll())
        if final:  # after this poll: it may be the one that finds the file cut short
            self.builder.run.notes[:] = _notes(tails)
        self.builder.feed(topics, final=final)
        batches = self.builder.take()
        if final:  # the run is whole: its overview pictures, as the offline replay has them
            self.pictures = log_pictures(self.rec, self.builder.run.path, self.builder.root)
        panels = self.builder.run_panels()
        panels.pictures = self.pictures
        shown = (panels.panels, panels.pictures)
        if (batches or self.pictures) and shown != self.sent_panels:
            self.rec.send_blueprint(build_blueprint([panels]), make_active=True,
                                    make_default=True)
            self.sent_panels = shown
            self.res.blueprints += 1
        rows: dict[str, int] = {}
        for b in batches:
            b.send(self.rec)
            if b.rows:
                rows[b.path] = rows.get(b.path, 0) + b.rows
        if rows and self.res.first_rows_s is None:
            self.res.first_rows_s = time.monotonic() - self.t_start
        self.res.polls += 1
        try:
            self.rec.flush(timeout_sec=10.0)
        except Exception as exc:  # a viewer that went away must not stop us
            if f"flush: {exc}" not in self.res.warnings:
                self.res.warnings.append(f"flush: {exc}")
        return rows


def _notes(tails: dict[str, McapTail]) -> list[str]:
    """The tails' problems as replay warnings (a file cut short, undecodable data)."""
    out: list[str] = []
    for tail in tails.values():
        out += tail.warnings
        if tail.problem:
            out.append(f"{tail.path}: {tail.problem}")
        elif tail.offset and not tail.finished:
            out.append(f"{tail.path}: no data end (writer killed?); streamed up to the break")
    return out
