"""Shared fixtures: scenarios and in-process runs are cached per session (they are pure)."""

from __future__ import annotations

import functools

import pytest

from sim.closedloop import Result, run_in_process
from sim.scenario import load_scenario


@functools.cache
def cached_run(name: str) -> Result:
    return run_in_process(load_scenario(name))


@pytest.fixture
def run_of():
    return cached_run
