"""Reading a run folder: the metric topics of ``plant.mcap`` / ``controller.mcap`` as
DataFrames (:class:`RunInputs`, :func:`load_run`) and the scenario facts the metrics take
from the run manifest (actuator limits, mission waypoints).

Only :data:`TOPICS` are decoded; the raw ``/…/mavlink`` traffic is scanned but not decoded.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

#: Topics the metrics read (the raw ``/…/mavlink`` traffic and poses are not decoded).
TOPICS: tuple[str, ...] = (
    "/plant/state", "/plant/latency", "/plant/link", "/plant/events",
    "/controller/command", "/controller/guidance", "/controller/estimate",
    "/controller/mission", "/controller/link", "/controller/events",
)


class MetricsError(ValueError):
    """A run folder the metrics cannot be computed for; the message is one line."""


@dataclass
class RunInputs:
    """What the metrics read from one run folder.

    ``topics``: topic -> DataFrame (as :func:`auvlog.mcaplog.read_run`, only
    :data:`TOPICS`); ``manifest``: the run manifest (from the files' ``auvlog.manifest``
    metadata record, else ``manifest.json``; {} when neither); ``warnings``: reader notes.
    """

    path: Path
    topics: dict[str, pd.DataFrame]
    manifest: dict[str, Any]
    warnings: list[str] = field(default_factory=list)
    complete: dict[str, bool] = field(default_factory=dict)

    def get(self, topic: str) -> pd.DataFrame | None:
        """The topic's frame, or None when absent or empty."""
        df = self.topics.get(topic)
        return df if df is not None and len(df) else None


def _parse_manifest_record(rec: Mapping[str, str]) -> dict[str, Any]:
    """The ``auvlog.manifest`` metadata record: each value JSON-decoded, else kept as text."""
    out: dict[str, Any] = {}
    for k, v in rec.items():
        try:
            out[k] = json.loads(v)
        except (ValueError, TypeError):
            out[k] = v
    return out


def load_run(run_dir: str | os.PathLike[str]) -> RunInputs:
    """Read the metric topics of a run folder (only those are decoded).

    Raises :class:`auvlog.mcaplog.RunFileMissingError` naming a missing ``plant.mcap`` /
    ``controller.mcap`` (or folder) and :class:`auvlog.mcaplog.McapFormatError` for a file
    that is not MCAP.
    """
    from auvlog.mcaplog import read_run

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # they are returned, and reported once by the caller
        data = read_run(run_dir, topics=TOPICS)
    run = data.path
    topics = data.topics
    notes = list(data.warnings)
    metas = [data.plant.metadata, data.controller.metadata]
    complete = {"plant.mcap": data.plant.complete, "controller.mcap": data.controller.complete}
    manifest: dict[str, Any] = {}
    mf = run / "manifest.json"
    if mf.is_file():
        try:
            manifest = json.loads(mf.read_text())
        except (OSError, ValueError) as exc:
            notes.append(f"{mf}: unreadable ({exc}); using the manifest in the MCAP files")
    for meta in metas:  # the copy inside the MCAP files wins: it is what the run used
        if "auvlog.manifest" in meta:
            manifest = {**manifest, **_parse_manifest_record(meta["auvlog.manifest"])}
            break
    return RunInputs(run, topics, manifest, notes, complete)


def _actuator_limits(scenario: Mapping[str, Any]) -> tuple[float | None, float | None]:
    """(rudder limit rad, rate limit rad/s) of a resolved scenario; None = unlimited."""
    from sim.model import DEFAULT_RUDDER_LIMIT_RAD, DEFAULT_RUDDER_RATE_RADPS

    act = scenario.get("actuator", {}) or {}
    if not act.get("saturation", True):
        return None, None
    lim = act.get("rudder_limit_deg", math.degrees(DEFAULT_RUDDER_LIMIT_RAD))
    rate = act.get("rudder_rate_deg_s", math.degrees(DEFAULT_RUDDER_RATE_RADPS))
    return (None if lim is None else math.radians(float(lim)),
            None if rate is None else math.radians(float(rate)))


def _mission_waypoints(inp: RunInputs) -> np.ndarray | None:
    """(N, 3) [x_m, y_m, watch_radius_m] of the mission: the last ``/controller/mission``
    sample (what the controller flew), else the manifest's scenario; None when neither."""
    ms = inp.get("/controller/mission")
    if ms is not None:
        wps = ms["waypoints"].iloc[-1]
        if wps:
            return np.array([[w["x_m"], w["y_m"], w["watch_radius_m"]] for w in wps], float)
    wps = (inp.manifest.get("scenario", {}) or {}).get("mission", {}).get("waypoints")
    if wps:
        return np.asarray(wps, dtype=float).reshape(-1, 3)
    return None
