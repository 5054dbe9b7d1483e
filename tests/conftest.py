"""Shared fixtures.

In-process runs are cached per session (they are pure). ``sil_run`` runs the real SIL
pair (``auvlog sil`` in a subprocess: launcher, plant and controller processes over UDP on
127.0.0.1) once per scenario and options per session, into a temporary run folder.
"""

from __future__ import annotations

import functools
import subprocess
import sys
from pathlib import Path

import pytest

from auvlog.scenario import load_scenario
from auvlog.sim.closedloop import Result, run_in_process


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """A test that uses a real SIL run folder is an end-to-end test (marker ``e2e``)."""
    for item in items:
        if "sil_run" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.e2e)


@functools.cache
def cached_run(name: str) -> Result:
    return run_in_process(load_scenario(name))


@pytest.fixture
def run_of():
    return cached_run


def auvlog_cmd(*args: str, timeout: float = 300, check: bool = False,
               cwd: Path | None = None) -> subprocess.CompletedProcess:
    """``auvlog ARGS`` as a real subprocess (text output captured)."""
    return subprocess.run([sys.executable, "-m", "auvlog.cli", *args], capture_output=True,
                          text=True, timeout=timeout, check=check, cwd=cwd)


@pytest.fixture(scope="session")
def sil_run(tmp_path_factory):
    """``sil_run(scenario, *extra_args) -> Path``: a finished SIL run folder (cached)."""
    cache: dict[tuple[str, ...], Path] = {}

    def make(scenario: str, *extra: str) -> Path:
        key = (scenario, *extra)
        if key not in cache:
            out = tmp_path_factory.mktemp("sil") / "run"
            p = auvlog_cmd("sil", scenario, "--out", str(out), "--quiet", *extra)
            assert p.returncode == 0, f"auvlog sil {key} failed:\n{p.stdout}\n{p.stderr}"
            cache[key] = out
        return cache[key]

    return make


@pytest.fixture
def record(request):
    """``record(key, value)``: a measured number for docs/reliability.md.

    Appended as JSON lines to $AUVLOG_RECORD when set (``make reliability-doc`` sets it
    and renders the file); a no-op otherwise.
    """
    import json
    import os

    path = os.environ.get("AUVLOG_RECORD")

    def rec(key: str, value) -> None:
        if path:
            with open(path, "a") as f:
                f.write(json.dumps({"test": request.node.name, "key": key,
                                    "value": value}) + "\n")

    return rec


def start_sil(tmp_path: Path, *args: str) -> tuple[subprocess.Popen, Path]:
    """``auvlog sil ARGS --out tmp/run --quiet`` in the background: (process, run folder)."""
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "auvlog.cli", "sil", *args, "--out", str(out),
                          "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return p, out


def manifest_entry(run_dir: Path, key: str, timeout_s: float = 30) -> dict:
    """``manifest[key]`` once the launcher has written it (ports, pids)."""
    import json
    import time

    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        try:
            m = json.loads((run_dir / "manifest.json").read_text())
            if key in m:
                return m[key]
        except (OSError, ValueError):
            pass
        time.sleep(0.02)
    raise AssertionError(f"the launcher did not record {key!r} in {run_dir}/manifest.json")
