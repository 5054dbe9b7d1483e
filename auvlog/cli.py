"""The ``auvlog`` command line: one subcommand per task, each module registers its own."""

from __future__ import annotations

import argparse
import importlib
import sys

from auvlog import exitcodes
from auvlog.errors import CliError

__all__ = ["CliError", "build_parser", "main"]

# Each entry is a module exposing ``register(subparsers)``; the subcommand's handler is
# imported only when that subcommand runs, so ``auvlog --help`` stays fast.
COMMAND_MODULES: tuple[str, ...] = (
    "auvlog.commands",
    "auvlog.sil_cmd",
    "auvlog.inspect_cmd",
    "auvlog.metrics_cmd",
    "auvlog.replay_cmd",
    "auvlog.demo_cmd",
    "auvlog.campaign_cmd",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="auvlog",
        description="SIL steering control for the ARIES AUV, logged to MCAP, replayed in Rerun.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CliError as exc:
        print(f"auvlog {args.command}: error: {exc}", file=sys.stderr)
        return exitcodes.USAGE
    except KeyboardInterrupt:
        print(f"auvlog {args.command}: interrupted", file=sys.stderr)
        return exitcodes.INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
