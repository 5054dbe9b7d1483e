"""Where a replay's recording goes, shared by the offline replay and the live follower:
an ``.rrd`` file (written to a temporary name and renamed when complete), a spawned
native viewer, a running viewer (gRPC URL) and/or a served web viewer, in any combination.

Rerun's ``rr.script_add_args`` / ``rr.script_setup`` / ``rr.script_teardown`` are not used:
their ``--connect`` is a flag (ours takes the URL), ``script_setup`` picks one target
(``--rrd`` with ``--spawn``, ``--connect`` or ``--serve-web`` must do both), writes the
``.rrd`` in place (a crash would leave half a file under the final name), serves on the
default ports and opens a browser, and makes the global recording strict.
"""

from __future__ import annotations

import os
import shutil
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import quote

import rerun as rr

from auvlog.addresses import LOOPBACK
from auvlog.files import temp_path

__all__ = ["APP_ID", "Sinks", "check_display", "new_recording", "open_sinks", "send_header",
           "serve_web_viewer"]

APP_ID = "auvlog_replay"


@dataclass
class Sinks:
    """What :func:`open_sinks` set up: the ``.rrd`` asked for and the temporary file
    written until it is complete (both None without ``rrd``), and the gRPC server of
    ``serve_web`` (None without it; keep the recording alive while it serves)."""

    out: Path | None = None
    tmp: Path | None = None
    server: Any = None

    def commit(self) -> None:
        """Rename the complete temporary file to the ``.rrd`` asked for."""
        if self.tmp is not None and self.out is not None:
            os.replace(self.tmp, self.out)


def _rerun_executable() -> str | None:
    # The viewer installed beside this interpreter (a venv not on PATH), else PATH's.
    cand = Path(sys.executable).parent / "rerun"
    return str(cand) if cand.exists() else shutil.which("rerun")


def check_display() -> None:
    """The native viewer needs a display on Linux: say so now, not in a dead viewer's log."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                 or os.environ.get("WAYLAND_DISPLAY")):
        raise ValueError("--spawn: no display (DISPLAY/WAYLAND_DISPLAY unset) for the native "
                         "Rerun viewer; use --serve-web, --connect URL or --rrd instead")


def new_recording() -> rr.RecordingStream:
    """A fresh recording of the replay application (not the global one)."""
    return rr.RecordingStream(APP_ID, recording_id=uuid.uuid4(), send_properties=True)


def open_sinks(rec: rr.RecordingStream, *, rrd: str | os.PathLike[str] | None = None,
               spawn: bool = False, connect: str | None = None, grpc_port: int = 9876,
               serve_web: bool = False, bind: str = LOOPBACK) -> Sinks:
    """Point ``rec`` at every target asked for (see the module docstring); ``spawn`` starts
    the native viewer on ``grpc_port``, ``serve_web`` a gRPC server on ``bind:grpc_port``."""
    if spawn:
        check_display()
    out = Sinks()
    sinks: list[Any] = []
    if rrd is not None:
        out.out = Path(rrd)
        out.out.parent.mkdir(parents=True, exist_ok=True)
        out.tmp = temp_path(out.out)
        sinks.append(rr.FileSink(str(out.tmp)))
    if spawn:
        # rr.spawn, not rec.spawn: only the module function takes executable_path in
        # rerun-sdk 0.41 (and it must be given the recording, or it counts as disabled)
        rr.spawn(port=grpc_port, connect=False, hide_welcome_screen=True,
                 executable_path=_rerun_executable(), recording=rec)
        sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{grpc_port}/proxy"))
    if connect:
        sinks.append(rr.GrpcSink(connect))
    if serve_web:
        out.server = rr.GrpcServerSink(bind_ip=bind, port=grpc_port)
        sinks.append(out.server)
    rec.set_sinks(*sinks)
    return out


def serve_web_viewer(server: Any, web_port: int, bind: str) -> str:
    """Serve the web viewer on ``web_port``, connected to ``server``; returns its URL."""
    uri = server.uri.replace("0.0.0.0", LOOPBACK)
    rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=uri)
    host = LOOPBACK if bind in ("0.0.0.0", "") else bind
    return f"http://{host}:{web_port}/?url={quote(uri, safe='')}"


def send_header(rec: rr.RecordingStream, name: str, epoch_ns: int | None) -> None:
    """The recording's name and, when known, its start time (the run's epoch)."""
    rec.send_recording_name(name)
    if epoch_ns is not None:
        rec.send_recording_start_time_nanos(int(epoch_ns))
