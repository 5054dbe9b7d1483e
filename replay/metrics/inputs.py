"""Reading a run folder: the metric topics of ``plant.mcap`` / ``controller.mcap`` as
DataFrames (:class:`RunInputs`, :func:`load_run`) with the run record, which says what the
run was set up to do (actuator limits, heading reference, mission waypoints).

Only :data:`TOPICS` are decoded; the raw ``/…/mavlink`` traffic is scanned but not decoded.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from auvlog.mcaplog import external_controller
from auvlog.record import RunRecord, read_record

#: Topics the metrics read (the raw ``/…/mavlink`` traffic and poses are not decoded).
TOPICS: tuple[str, ...] = (
    "/plant/state", "/plant/latency", "/plant/link", "/plant/events",
    "/controller/command", "/controller/guidance", "/controller/estimate",
    "/controller/mission", "/controller/link", "/controller/events",
    "/controller/internals",
)


class MetricsError(ValueError):
    """A run folder the metrics cannot be computed for; the message is one line."""


@dataclass
class RunInputs:
    """What the metrics read from one run: the topic frames and the run record.

    ``topics``: topic -> DataFrame (as :func:`auvlog.mcaplog.read_run`, only
    :data:`TOPICS`); ``record``: how the run was set up (:mod:`auvlog.record`; limits,
    reference, mission); ``mode``: how it ran ("lockstep", "realtime", "in-process");
    ``warnings``: reader notes; ``complete``: file name -> footer found; ``damaged``:
    the files read only in part (cut short, or bad chunks skipped).
    """

    path: Path
    topics: dict[str, pd.DataFrame]
    record: RunRecord
    mode: str = ""
    warnings: list[str] = field(default_factory=list)
    complete: dict[str, bool] = field(default_factory=dict)
    damaged: list[str] = field(default_factory=list)

    def get(self, topic: str) -> pd.DataFrame | None:
        """The topic's frame, or None when absent or empty."""
        df = self.topics.get(topic)
        return df if df is not None and len(df) else None


def load_run(run_dir: str | os.PathLike[str]) -> RunInputs:
    """Read the metric topics and the run record of a run folder (only those topics are
    decoded).

    Raises :class:`auvlog.mcaplog.RunFileMissingError` naming a missing ``plant.mcap`` /
    ``controller.mcap`` (or folder), :class:`auvlog.mcaplog.McapFormatError` for a file
    that is not MCAP and :class:`auvlog.record.RecordError` for a missing or foreign run
    record.
    """
    from auvlog.mcaplog import read_file, read_run

    if external_controller(run_dir):
        # no controller.mcap: another program was the controller (docs/mavlink.md)
        path = Path(run_dir)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            plant = read_file(path / "plant.mcap", list(TOPICS))
        rec = read_record(path)
        return RunInputs(path, plant.topics, rec, rec.mode, list(plant.warnings),
                         {"plant.mcap": plant.complete},
                         ["plant.mcap"] if plant.damaged else [])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # they are returned, and reported once by the caller
        data = read_run(run_dir, topics=TOPICS)
    rec = read_record(data.path)
    complete = {"plant.mcap": data.plant.complete, "controller.mcap": data.controller.complete}
    damaged = [f.path.name for f in (data.plant, data.controller) if f.damaged]
    return RunInputs(data.path, data.topics, rec, rec.mode, list(data.warnings), complete,
                     damaged)


def mission_waypoints(record: RunRecord, mission: pd.DataFrame | None) -> np.ndarray | None:
    """(N, 3) [x_m, y_m, watch_radius_m] of the mission flown: the last
    ``/controller/mission`` sample (what the controller received), else the run record's;
    None when neither. Metrics and replay both take the mission from here."""
    if mission is not None and len(mission):
        wps = mission["waypoints"].iloc[-1]
        if wps:
            return np.array([[w["x_m"], w["y_m"], w.get("watch_radius_m", 0.0)] for w in wps],
                            float)
    if record.task.waypoints:
        return np.array([[w.x_m, w.y_m, w.watch_radius_m] for w in record.task.waypoints],
                        float)
    return None
