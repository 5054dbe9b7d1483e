"""``auvlog metrics RUN...`` and ``auvlog report RUN...``: metrics and reports from MCAP.

``metrics`` prints the metrics of one run, or of several side by side (a column per run
and the differences against the first), as a table, Markdown, JSON or CSV; ``--check`` /
``--limits`` exit with 1 naming every limit that failed (0 when all hold). A damaged file
(cut short, or bad chunks skipped) also exits 1 with a line naming it: its metrics cover
only what could be read (``--allow-damaged``: exit 0 all the same). ``report``
writes a Markdown + HTML report with PNG figures mirroring the thesis figures. The
definitions are in docs/metrics.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

FORMATS = ("table", "markdown", "json", "csv")


def register(subparsers: Any) -> None:
    """Add the ``metrics`` and ``report`` subcommands to the ``auvlog`` CLI."""
    p = subparsers.add_parser(
        "metrics", help="metrics of one or more run folders (heading, cross-track, "
        "waypoints, rudder, modes, observer, link)",
        description=__doc__.splitlines()[0] if __doc__ else None,
    )
    p.add_argument("runs", nargs="+", metavar="RUN", help="run folder(s)")
    p.add_argument("--format", choices=FORMATS, default="table", help="output format")
    p.add_argument("--per-leg", action="store_true",
                   help="also per reference segment (seg<i>.*), leg (leg<i>.*) and "
                   "waypoint (wp<i>.*)")
    p.add_argument("--check", action="append", default=[], metavar="EXPR",
                   help='a limit like "xte_rms_m<0.5" (repeatable); exit 1 if one fails')
    p.add_argument("--limits", metavar="FILE.toml",
                   help="limits file: name = {max = .., min = ..} or name = \"< 0.5\"")
    p.add_argument("--allow-damaged", action="store_true",
                   help="exit 0 even when a file was damaged (read only in part)")
    p.set_defaults(func=run_metrics)

    r = subparsers.add_parser(
        "report", help="Markdown + HTML report with metric tables and thesis-style figures",
        description="Write report.md, report.html and PNG figures for one or more runs.",
    )
    r.add_argument("runs", nargs="+", metavar="RUN", help="run folder(s)")
    r.add_argument("--out", metavar="DIR", default=None,
                   help="output folder (default: RUN/report for one run, ./report otherwise)")
    r.set_defaults(func=run_report)


def _compute_all(runs: list[str]) -> list[Any]:
    from auvlog.errors import CliError
    from auvlog.mcaplog import McapFormatError, RunFileMissingError
    from auvlog.replay.metrics import compute

    out = []
    for d in runs:
        try:
            out.append(compute(d))
        except RunFileMissingError as exc:
            raise CliError(str(exc)) from None
        except McapFormatError as exc:
            raise CliError(str(exc)) from None
        except OSError as exc:
            raise CliError(f"{d}: {exc.strerror or exc}") from None
    return out


def _warn(results: list[Any]) -> None:
    for r in results:
        for w in r.warnings:
            print(f"auvlog: warning: {r.name}: {w}", file=sys.stderr)


def run_metrics(args: argparse.Namespace) -> int:
    """Handler of ``auvlog metrics``: prints to stdout, returns the exit code (0/1)."""
    from auvlog.errors import CliError
    from auvlog.replay.metrics import check_limits, format_metrics, load_limits, parse_check

    try:
        limits = [parse_check(c) for c in args.check]
        if args.limits:
            limits += load_limits(args.limits)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    results = _compute_all(args.runs)
    _warn(results)
    sys.stdout.write(format_metrics(results, args.format, per_leg=args.per_leg))
    fails = check_limits(results, limits)
    for f in fails:
        print(f"auvlog metrics: limit failed: {f}", file=sys.stderr)
    if limits and not fails:
        print(f"auvlog metrics: all {len(limits)} limits hold", file=sys.stderr)
    damaged = [f"{r.path / f}" for r in results if r.inputs is not None
               for f in r.inputs.damaged]
    if damaged and not args.allow_damaged:
        print(f"auvlog metrics: damaged: {', '.join(damaged)} (read only in part; the "
              "metrics cover what was read; --allow-damaged to exit 0)", file=sys.stderr)
    return 1 if fails or (damaged and not args.allow_damaged) else 0


def run_report(args: argparse.Namespace) -> int:
    """Handler of ``auvlog report``: writes the report, prints its path."""
    from auvlog.replay.report import write_report_for

    results = _compute_all(args.runs)
    _warn(results)
    if args.out:
        out = Path(args.out)
    elif len(args.runs) == 1:
        out = Path(args.runs[0]) / "report"
    else:
        out = Path("report")
    path = write_report_for(results, out)
    print(f"report: {path}")
    print(f"html:   {path.with_suffix('.html')}")
    return 0
