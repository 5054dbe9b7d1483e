"""Run metrics from the MCAP files of a SIL run folder, computed with pandas/numpy.

Everything here is read from ``plant.mcap`` and ``controller.mcap`` (plus the manifest the
launcher stores in them, or ``manifest.json`` next to them): truth from ``/plant/state``,
commands and guidance from ``/controller/*``. Never from in-memory state. The definitions
(formula, unit, channels) are in ``docs/metrics.md``; the names carry their unit
(``xte_rms_m``, ``heading_settle_s``, ``rudder_sat_frac``, ...). Angles are reported in
degrees, errors wrapped to +/-180 deg.

Entry points:

* :func:`compute` ``(run_dir) -> RunMetrics`` (``.values`` is the flat name -> float dict,
  ``.segments`` / ``.legs`` / ``.waypoints`` the per reference segment / per leg / per
  waypoint tables, ``.warnings`` what could not be evaluated),
* :func:`format_metrics` ``(results, fmt)``: table, markdown, json or csv, one column per run
  and differences against the first,
* :func:`parse_check`, :func:`load_limits`, :func:`check_limits`: ``--check`` / limits TOML.

The pure functions (``heading_*``, ``cross_track``, ``leg_metrics``, ``waypoint_metrics``,
``rudder_metrics``, ``mode_metrics``, ``observer_metrics``, ``link_metrics``) take
DataFrames with the channel column names, indexed by ``t_sim_s`` (s), and are vectorised
(no Python loop per sample; at most one per waypoint or segment). Each is a group's
``...Stats`` class fed once; fed window by window, the same classes compute a run as it
is read, with the same bits (their sums are exact, their percentiles exact order
statistics).

Modules (each name is importable from ``auvlog.replay.metrics`` itself):

* ``catalogue``: metric names, units and meanings, table columns, :class:`MetricOptions`;
* ``accumulate``: the reductions fed in chunks (exact sums, order statistics with a spill
  file, the settling time);
* ``signals``: small vectorised helpers (angle wrap, :func:`match_times`,
  :func:`settling_time`);
* ``heading``: heading error, reference segments, heading metrics;
* ``mission``: cross-track error, legs, waypoints;
* ``actuation``: rudder, guidance modes, observer, link and timing;
* ``inputs``: reading a run folder (:class:`RunInputs`, :func:`load_run`, manifest facts);
* ``stream``: a run's metrics as its files are read, memory flat in the run's length
  (:func:`~auvlog.replay.metrics.stream.compute_stream`, what ``auvlog metrics`` runs);
* ``run``: one run's metrics (:class:`RunStats` fed window by window, :class:`RunMetrics`,
  :func:`compute_inputs`, :func:`compute`);
* ``limits``: ``--check`` expressions and limit files;
* ``formats``: table, markdown, json and csv output.
"""

from __future__ import annotations

# ``name as name``: not in __all__, but importable from auvlog.replay.metrics as when it was one
# module (auvlog.replay.report, auvlog.campaign and the tests import some of them).
from auvlog.replay.metrics.actuation import (
    link_metrics,
    mode_metrics,
    observer_metrics,
    rudder_metrics,
)
from auvlog.replay.metrics.catalogue import DEG as DEG
from auvlog.replay.metrics.catalogue import (
    LEG_METRICS,
    METRICS,
    SEGMENT_METRICS,
    WAYPOINT_METRICS,
    MetricOptions,
)
from auvlog.replay.metrics.catalogue import MODE_CTE as MODE_CTE
from auvlog.replay.metrics.catalogue import MODE_DONE as MODE_DONE
from auvlog.replay.metrics.catalogue import MODE_HEADING as MODE_HEADING
from auvlog.replay.metrics.catalogue import MODE_LOS as MODE_LOS
from auvlog.replay.metrics.formats import _fmt as _fmt
from auvlog.replay.metrics.formats import folder_labels as folder_labels
from auvlog.replay.metrics.formats import format_metrics
from auvlog.replay.metrics.formats import markdown_table as markdown_table
from auvlog.replay.metrics.formats import metrics_rows as metrics_rows
from auvlog.replay.metrics.formats import run_labels as run_labels
from auvlog.replay.metrics.formats import text_table as text_table
from auvlog.replay.metrics.heading import SEG_COLUMNS as SEG_COLUMNS
from auvlog.replay.metrics.heading import (
    heading_error,
    heading_metrics,
    heading_segment_metrics,
    segments_from_breakpoints,
    segments_from_command,
)
from auvlog.replay.metrics.inputs import TOPICS as TOPICS
from auvlog.replay.metrics.inputs import MetricsError, RunInputs, load_run
from auvlog.replay.metrics.inputs import mission_waypoints as mission_waypoints
from auvlog.replay.metrics.limits import Limit, check_limits, load_limits, parse_check
from auvlog.replay.metrics.limits import known_metric as known_metric
from auvlog.replay.metrics.mission import cross_track, leg_metrics, waypoint_metrics
from auvlog.replay.metrics.run import RunMetrics, compute, compute_inputs
from auvlog.replay.metrics.signals import match_times, settling_time, wrap_rad

#: The public API, as before the split into modules.
__all__ = [
    "LEG_METRICS",
    "METRICS",
    "SEGMENT_METRICS",
    "WAYPOINT_METRICS",
    "Limit",
    "MetricOptions",
    "MetricsError",
    "RunInputs",
    "RunMetrics",
    "check_limits",
    "compute",
    "compute_inputs",
    "cross_track",
    "format_metrics",
    "heading_error",
    "heading_metrics",
    "heading_segment_metrics",
    "leg_metrics",
    "link_metrics",
    "load_limits",
    "load_run",
    "match_times",
    "mode_metrics",
    "observer_metrics",
    "parse_check",
    "rudder_metrics",
    "segments_from_breakpoints",
    "segments_from_command",
    "settling_time",
    "waypoint_metrics",
    "wrap_rad",
]
