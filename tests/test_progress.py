"""auvlog.progress.Progress: live line on a terminal, occasional lines elsewhere."""

from __future__ import annotations

import io

from auvlog.progress import Progress


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_terminal_rewrites_one_line_and_ends_it():
    out = _Tty()
    p = Progress(out=out)
    p.update("long message", 0.1)
    p.update("short", 0.2)
    p.end()
    p.end()  # idempotent
    assert out.getvalue() == "\rlong message\rshort       \n"


def test_terminal_line_is_closed_at_completion():
    out = _Tty()
    p = Progress(out=out)
    p.update("a", 0.5)
    p.update("b", 1.0)
    p.end()
    assert out.getvalue() == "\ra\rb\n"


def test_pipe_prints_every_10_percent_first_and_last():
    out = io.StringIO()
    p = Progress(out=out, every_pct=10.0)
    for i in range(1, 101):
        p.update(f"{i}", i / 100)
    p.end()
    assert out.getvalue().split() == ["1", "11", "21", "31", "41", "51", "61", "71", "81",
                                      "91", "100"]


def test_pipe_every_s_and_disabled():
    out = io.StringIO()
    p = Progress(out=out, every_pct=None, every_s=3600.0)
    for i in range(1, 5):
        p.update(f"{i}", i / 4)
    assert out.getvalue() == "1\n4\n"
    quiet = io.StringIO()
    q = Progress(False, out=quiet)
    q.update("x", 1.0)
    q.line("y")
    q.end()
    assert quiet.getvalue() == ""


def test_line_ends_the_live_line_and_stamps():
    out = _Tty()
    p = Progress(out=out, stamp="replay")
    p.update("x")
    p.line("loaded")
    assert out.getvalue().startswith("\rx\nreplay [")
    assert out.getvalue().endswith(" s] loaded\n")
