"""``auvlog replay RUN [RUN...]``: replay runs to Rerun (an .rrd file and/or a viewer).

Both MCAP files of each run are merged on sim time and sent to Rerun with a default
blueprint (map, thesis time series, event log); several runs go side by side under
``/runs/<name>/``. Writes ``RUN/replay.rrd`` unless told otherwise (see docs/replay.md).
``--follow`` streams one run while it is still running (:mod:`auvlog.replay.live`).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

from auvlog.addresses import LOOPBACK
from auvlog.errors import CliError


def register(subparsers: Any) -> None:
    """Add the ``replay`` subcommand to the ``auvlog`` CLI's subparsers."""
    p = subparsers.add_parser(
        "replay",
        help="replay runs to Rerun: write an .rrd and/or stream to a viewer",
        description=__doc__.splitlines()[0] if __doc__ else None,
    )
    p.add_argument("runs", nargs="+", metavar="RUN",
                   help="run folder(s) holding plant.mcap and controller.mcap")
    # Our own target flags, not rr.script_add_args: its --connect takes no URL and its
    # targets do not combine (why: auvlog.replay.sinks).
    p.add_argument("--rrd", metavar="OUT.rrd", type=Path,
                   help="write the recording here (default: RUN/replay.rrd for one run, "
                        "FIRST_RUN/replay-compare.rrd for several, unless streaming only)")
    p.add_argument("--spawn", action="store_true", help="start a native Rerun viewer and stream")
    p.add_argument("--serve-web", action="store_true",
                   help="serve the web viewer (and a gRPC server) until Ctrl-C")
    p.add_argument("--connect", metavar="URL",
                   help="stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy")
    p.add_argument("--web-port", type=int, default=9090, help="web viewer port (default 9090)")
    p.add_argument("--grpc-port", type=int, default=9876,
                   help="gRPC port for --serve-web / --spawn (default 9876)")
    p.add_argument("--bind", default=LOOPBACK,
                   help="address --serve-web listens on (default 127.0.0.1)")
    p.add_argument("--follow", action="store_true",
                   help="follow one run while it runs: stream new rows every --poll seconds "
                        "to --connect/--spawn (and --rrd if given) until the launcher "
                        "records its exit status, or SIGINT/SIGTERM; then a final poll")
    p.add_argument("--poll", type=float, default=0.5, metavar="S",
                   help="--follow: wall seconds between polls (default 0.5)")
    p.add_argument("--nice", type=int, default=10, metavar="N",
                   help="--follow: add N to this process's nice value (default 10: the "
                        "live view is best effort and must not slow the loop it shows; "
                        "it catches up when the run ends)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--progress", action="store_true",
                   help="progress lines on stderr (default: only for long replays)")
    g.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=run)


def _check_runs(runs: list[str]) -> list[Path]:
    out = []
    for r in runs:
        p = Path(r)
        if not p.exists():
            raise CliError(f"{p}: no such run folder")
        if not p.is_dir():
            raise CliError(f"{p}: not a run folder (expected a folder with plant.mcap and "
                           "controller.mcap)")
        out.append(p)
    return out


def _follow(args: argparse.Namespace, runs: list[Path]) -> int:
    """``auvlog replay RUN --follow``: stream a run while it runs (auvlog.replay.live.follow)."""
    import signal

    if len(runs) != 1:
        raise CliError("--follow takes exactly one run folder")
    if args.serve_web:
        raise CliError("--follow streams to --connect URL or --spawn, not --serve-web")
    if not (args.connect or args.spawn or args.rrd):
        raise CliError("--follow needs --connect URL, --spawn or --rrd OUT.rrd")
    if not args.poll > 0:
        raise CliError(f"--poll {args.poll}: must be > 0 s")
    from auvlog.node import die_with_parent
    from auvlog.replay.live import follow

    if args.nice:
        os.nice(args.nice)  # (a spawned viewer inherits it)
    stopping = False

    def on_signal(signum: int, frame: object) -> None:
        nonlocal stopping
        stopping = True

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    die_with_parent(signal.SIGTERM)  # started by `auvlog sil --rerun`: stop with the launcher
    try:
        res = follow(runs[0], connect=args.connect, spawn=args.spawn, rrd=args.rrd,
                     poll_s=args.poll, stop=lambda: stopping, grpc_port=args.grpc_port)
    except (OSError, ValueError) as exc:
        raise CliError(f"{exc.__class__.__name__}: {exc}") from None
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    for w in res.warnings:
        print(f"auvlog replay: warning: {w}", file=sys.stderr)
    rows = sum(res.counts.values())
    print(f"followed {runs[0]}: {res.polls} polls, {rows} rows in {len(res.counts)} entities, "
          f"{res.seconds:.1f} s, first rows after {res.first_rows_s or 0:.1f} s; "
          f"stopped: {res.reason}")
    if args.rrd:
        print(f"wrote {args.rrd}")
    return 0


def run(args: argparse.Namespace) -> int:
    """Handler of ``auvlog replay``."""
    runs = _check_runs(args.runs)
    if args.follow:
        return _follow(args, runs)
    if args.serve_web:  # a port in use: one line, exit 2, before anything is read or made
        from auvlog.replay.sinks import check_free

        try:
            check_free(args.bind, args.grpc_port, "--serve-web --grpc-port")
            check_free(args.bind, args.web_port, "--serve-web --web-port")
        except ValueError as exc:
            raise CliError(str(exc)) from None
    streaming = bool(args.spawn or args.serve_web or args.connect)
    from auvlog.mcaplog import McapFormatError, RunFileMissingError
    from auvlog.record import RecordError
    from auvlog.replay.rerun_export import default_rrd_path, replay

    rrd = args.rrd if args.rrd is not None else (None if streaming else default_rrd_path(runs))
    if rrd is not None and rrd.exists() and rrd.is_dir():
        raise CliError(f"--rrd {rrd}: is a folder")

    def loaded(rs: list[Any]) -> None:
        for r in rs:
            for w in r.warnings:
                print(f"auvlog replay: warning: {w}", file=sys.stderr)

    progress = False if args.quiet else (True if args.progress else None)
    try:
        res = replay(runs, rrd=rrd, spawn=args.spawn, serve_web=args.serve_web,
                     connect=args.connect, progress=progress, web_port=args.web_port,
                     grpc_port=args.grpc_port, bind=args.bind, on_loaded=loaded)
    except RunFileMissingError as exc:
        raise CliError(str(exc)) from None
    except (McapFormatError, RecordError) as exc:  # RecordError: a run record or manifest
        raise CliError(str(exc)) from None
    except (OSError, ValueError) as exc:
        raise CliError(f"{exc.__class__.__name__}: {exc}") from None
    if res.rrd is not None:
        print(f"wrote {res.rrd}; open it with:")
        print(f"  rerun {res.rrd}")
    if args.connect:
        print(f"streamed to {args.connect}")
    if res.viewer_url is not None:
        print(f"web viewer: {res.viewer_url}  (Ctrl-C to stop)", flush=True)
        try:
            while res.server is None or res.server.proc.poll() is None:
                time.sleep(1.0)
        except KeyboardInterrupt:
            return 0
        finally:
            # the recording lets go of the server while it lives: a sink left pointing at
            # a stopped server makes the SDK's flush at exit retry it (minutes, once)
            if res.recording is not None:
                res.recording.disconnect()
            if res.server is not None:
                res.server.stop()
    return 0
