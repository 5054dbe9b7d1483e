"""Metrics (auvlog.replay.metrics), the metrics/report commands and the report (issue 6).

Pure functions on constructed DataFrames with hand-computed answers, one tiny real run
folder written with McapLog (the file path), and end to end on real SIL runs (the
``sil_run`` cache; the runs are started in parallel once per session).
"""

from __future__ import annotations

import functools
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import auvlog.cli as cli
from auvlog.mcaplog import McapLog
from auvlog.proto import auvlog_pb2 as pb
from auvlog.record import read_record
from auvlog.replay import metrics as rm
from auvlog.replay.report import write_report
from tests.conftest import cached_run

D = math.pi / 180.0
SIL_SCENARIOS = ("fig4-01-constant-heading", "fig4-13-waypoints-offset",
                 "fig4-17-waypoints-rectangle", "fig4-12-observer-estimation-error")


def frame(t, **cols) -> pd.DataFrame:
    return pd.DataFrame(cols, index=pd.Index(np.asarray(t, float), name="t_sim_s"))


@pytest.fixture(scope="module")
def sil(sil_run):
    """The SIL runs of this module (shared with the session cache), one after another: a
    lockstep pair polls its socket on both CPUs, so on a 2-CPU machine pairs run side by
    side spend much of their time spinning while their peers wait for a CPU."""
    return {name: sil_run(name) for name in SIL_SCENARIOS}


@functools.cache
def computed(run_dir: Path) -> rm.RunMetrics:
    """``rm.compute(run_dir)`` once per SIL run folder (read only by the tests below)."""
    return rm.compute(run_dir)


@pytest.fixture
def cli_main():
    return cli.main


# ------------------------------------------------------------------ heading


T5 = [0.0, 1.0, 2.0, 3.0, 4.0]
PSI5_DEG = [0.0, 5.0, 12.0, 10.2, 10.0]   # e = ref - psi = 10, 5, -2, -0.2, 0


def step_err(sign: float = 1.0) -> pd.DataFrame:
    """The 10 deg step of PSI5_DEG; ``sign = -1``: its mirror image, a -10 deg step."""
    cmd = frame(T5, psi_ref_rad=np.full(5, sign * 10 * D), psi_ref_rate_radps=np.zeros(5))
    st = frame(T5, psi_rad=sign * np.array(PSI5_DEG) * D)
    return rm.heading_error(cmd, st)


def test_wrap_and_heading_error_wraps_to_180():
    assert rm.wrap_rad([math.pi, -math.pi, 3 * math.pi, 0.5]) == pytest.approx(
        [math.pi, math.pi, math.pi, 0.5])
    cmd = frame([0.0], psi_ref_rad=[179 * D])
    st = frame([0.0], psi_rad=[-179 * D])
    assert rm.heading_error(cmd, st)["err_rad"].iloc[0] / D == pytest.approx(-2.0)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_heading_metrics_hand_computed(sign):
    """The same numbers for the -10 deg mirror image (overshoot is past the target in
    the step's direction), but the steady-state error, which changes sign."""
    err = step_err(sign)
    segs = rm.segments_from_breakpoints([[0.0, sign * 10.0]], 4.0, psi0_deg=0.0)
    vals, tab = rm.heading_metrics(err, segs, rm.MetricOptions(ss_window_s=1.5))
    assert vals["heading_err_rms_deg"] == pytest.approx(math.sqrt(129.04 / 5))
    assert vals["heading_err_max_deg"] == pytest.approx(10.0)
    assert vals["heading_iae_deg_s"] == pytest.approx(12.2)
    assert vals["heading_ise_deg2_s"] == pytest.approx(79.04)
    assert vals["heading_itae_deg_s2"] == pytest.approx(9.6)
    assert vals["heading_overshoot_deg"] == pytest.approx(2.0)
    assert vals["heading_overshoot_pct"] == pytest.approx(20.0)
    # band max(2 % of 10, 0.5) = 0.5 deg; last outside t=2 (2 deg), next 0.2 deg
    assert tab["band_deg"].iloc[0] == pytest.approx(0.5)
    assert vals["heading_settle_s"] == pytest.approx(2 + 1.5 / 1.8)
    assert vals["heading_ss_err_deg"] == pytest.approx(-0.1 * sign)   # mean of t = 3, 4
    assert tab["kind"].iloc[0] == "step" and tab["step_deg"].iloc[0] == pytest.approx(10 * sign)


def test_two_steps_run_level_values_by_hand():
    """Two step segments, +10 deg at 0 s then -20 deg at 4 s (from 10 deg: a -30 deg step,
    large enough that its band is 2 % of it, 0.6 deg, not the 0.5 deg floor), by hand:
    each segment's values over its own samples, its overshoot past its target in its own
    direction (e = ref - psi; 2 deg, then 1 deg); the run's overshoot and settling the
    larger over the steps (the first's overshoot, the second's settling), its
    steady-state error the last segment's and its ITAE the sum of the segments' (time
    from each start)."""
    t = np.arange(9.0)
    ref = np.where(t < 4, 10.0, -20.0)
    e = np.array([10.0, 5.0, -2.0, -0.2, -30.0, -5.0, 1.0, 0.8, 0.0])
    err = rm.heading_error(frame(t, psi_ref_rad=ref * D, psi_ref_rate_radps=np.zeros(9)),
                           frame(t, psi_rad=(ref - e) * D))
    segs = rm.segments_from_breakpoints([[0.0, 10.0], [4.0, 10.0], [4.0, -20.0]], 8.0)
    vals, tab = rm.heading_metrics(err, segs, rm.MetricOptions(ss_window_s=1.5))
    assert list(tab["kind"]) == ["step", "step"]
    assert list(tab["step_deg"]) == pytest.approx([10.0, -30.0])
    assert list(tab["band_deg"]) == pytest.approx([0.5, 0.6])
    assert list(tab["err_max_deg"]) == pytest.approx([10.0, 30.0])
    assert list(tab["err_rms_deg"]) == pytest.approx([math.sqrt(129.04 / 4),
                                                      math.sqrt(926.64 / 5)])
    # trapezoids within each segment (t = 0..3, then 4..8)
    assert list(tab["iae_deg_s"]) == pytest.approx([7.5 + 3.5 + 1.1, 17.5 + 3 + 0.9 + 0.4])
    assert list(tab["ise_deg2_s"]) == pytest.approx([62.5 + 14.5 + 2.02,
                                                     462.5 + 13 + 0.82 + 0.32])
    assert list(tab["overshoot_deg"]) == pytest.approx([2.0, 1.0])
    assert list(tab["overshoot_pct"]) == pytest.approx([20.0, 100 / 30])
    # last outside: t = 2 (2 -> 0.2, band 0.5), t = 7 (0.8 -> 0, band 0.6)
    settle = [2 + 1.5 / 1.8, 3 + 0.2 / 0.8]
    assert list(tab["settle_s"]) == pytest.approx(settle)
    assert list(tab["ss_err_deg"]) == pytest.approx([-1.1, 0.4])  # t in [last - 1.5, last]
    itae = [0.5 * (0 + 5) + 0.5 * (5 + 4) + 0.5 * (4 + 0.6),      # (t - 0) |e|, t = 0..3
            0.5 * (0 + 5) + 0.5 * (5 + 2) + 0.5 * (2 + 2.4) + 0.5 * (2.4 + 0)]  # (t - 4) |e|
    assert list(tab["itae_deg_s2"]) == pytest.approx(itae)
    assert vals["heading_segments"] == 2.0
    assert vals["heading_itae_deg_s2"] == pytest.approx(sum(itae))
    assert vals["heading_overshoot_deg"] == pytest.approx(2.0)
    assert vals["heading_overshoot_pct"] == pytest.approx(20.0)
    assert vals["heading_settle_s"] == pytest.approx(max(settle))
    assert vals["heading_ss_err_deg"] == pytest.approx(0.4)
    assert vals["heading_err_max_deg"] == pytest.approx(30.0)


def test_a_one_sided_approach_has_no_overshoot_and_the_window_edge_counts():
    """A 10 deg step approached from one side (e = 10, 5, 2, 1, 0 at t = 0..4): overshoot
    0 deg (not a floor: the two-step test's second overshoot is exactly 1 deg), settled at
    3.5 s (last outside t = 3 at 1 deg, band 0.5), and with a 2 s window the steady state
    is the mean over t in [2, 4], the sample on the window's edge included (docs/metrics.md:
    the last ss_window_s): (2 + 1 + 0) / 3."""
    t = np.arange(5.0)
    e = np.array([10.0, 5.0, 2.0, 1.0, 0.0])
    err = rm.heading_error(frame(t, psi_ref_rad=np.full(5, 10 * D),
                                 psi_ref_rate_radps=np.zeros(5)),
                           frame(t, psi_rad=(10.0 - e) * D))
    segs = rm.segments_from_breakpoints([[0.0, 10.0]], 4.0)
    vals, tab = rm.heading_metrics(err, segs, rm.MetricOptions(ss_window_s=2.0))
    assert tab["overshoot_deg"].iloc[0] == 0.0 and vals["heading_overshoot_pct"] == 0.0
    assert vals["heading_settle_s"] == pytest.approx(3.5)
    assert vals["heading_ss_err_deg"] == pytest.approx(1.0)
    # a window shorter than the sample step holds the last sample alone
    short, _ = rm.heading_metrics(err, segs, rm.MetricOptions(ss_window_s=0.5))
    assert short["heading_ss_err_deg"] == 0.0


def test_settling_time_edges():
    assert rm.settling_time([0, 1, 2], [0.1, 0.1, 0.1], 0.5) == 0.0
    assert math.isnan(rm.settling_time([0, 1, 2], [1, 0.1, 1], 0.5))
    assert rm.settling_time([0, 1, 2], [1.0, 0.0, 0.0], 0.5, t0=-1.0) == pytest.approx(1.5)


BREAKS = [[0.0, 0.0], [0.0, 20.0], [40.0, 20.0], [60.0, -10.0], [100.0, -10.0],
          [100.0, 30.0]]


def test_segments_from_breakpoints_and_from_command_agree():
    segs = rm.segments_from_breakpoints(BREAKS, 120.0, psi0_deg=0.0)
    assert segs["t0_s"].tolist() == [0.0, 40.0, 60.0, 100.0]
    assert segs["t1_s"].tolist() == [40.0, 60.0, 100.0, 120.0]
    assert segs["kind"].tolist() == ["step", "ramp", "hold", "step"]
    assert segs["ref_deg"].tolist() == [20.0, 20.0, -10.0, 30.0]
    # the same profile sampled like /controller/command
    t = np.round(np.arange(0, 120, 0.1), 10)
    ref = np.interp(t, [0, 40, 60, 100], [20, 20, -10, -10])
    ref[t >= 100] = 30.0
    rate = np.where((t >= 40) & (t < 60), -1.5, 0.0)
    cmd = frame(t, psi_ref_rad=ref * D, psi_ref_rate_radps=rate * D)
    segc = rm.segments_from_command(cmd, psi0_deg=0.0)
    assert segc["t0_s"].tolist() == pytest.approx([0.0, 40.0, 60.0, 100.0])
    assert segc["kind"].tolist() == ["step", "ramp", "hold", "step"]


# ------------------------------------------------------------------ waypoints

WPS = np.array([[0.0, 0.0, 2.0], [10.0, 0.0, 2.0], [10.0, 10.0, 3.0]])
TW = [0.0, 1.0, 2.0, 3.0, 4.0]
XS, YS = [0.0, 5.0, 9.0, 10.5, 9.0], [1.0, -1.0, 0.5, 3.0, 8.0]


def mission(wp_index=(1, 1, 1, 2, 2), mode=(3, 3, 3, 3, 3)):
    st = frame(TW, x_m=XS, y_m=YS, psi_rad=np.zeros(5), u0_mps=np.full(5, 1.0),
               v_mps=np.zeros(5), r_radps=np.zeros(5), rudder_rad=np.zeros(5))
    gd = frame(TW, wp_index=list(wp_index), mode=list(mode), xte_m=np.zeros(5))
    return st, gd


def test_cross_track_and_leg_metrics_hand_computed():
    st, gd = mission()
    xt = rm.cross_track(st, gd, WPS)
    # leg 1 runs north: xte = y; leg 2 runs east: xte = 10 - x (+ = starboard = south)
    assert xt["xte_m"].tolist() == pytest.approx([1.0, -1.0, 0.5, -0.5, 1.0])
    vals, legs = rm.leg_metrics(xt, WPS, 1.0, rm.MetricOptions(leg_settle_s=1.0))
    assert vals["xte_rms_m"] == pytest.approx(math.sqrt(3.5 / 5))
    assert vals["xte_max_m"] == pytest.approx(1.0)
    assert vals["xte_mean_abs_m"] == pytest.approx(0.8)
    assert vals["xte_p95_m"] == pytest.approx(1.0)
    assert vals["xte_settled_rms_m"] == pytest.approx(math.sqrt(2.25 / 3))  # t = 1, 2, 4
    assert legs.loc[1, "xte_rms_m"] == pytest.approx(math.sqrt(0.75))
    assert legs.loc[1, "xte_mean_abs_m"] == pytest.approx(2.5 / 3)
    assert legs.loc[2, "xte_max_m"] == pytest.approx(1.0)
    assert legs.loc[1, "duration_s"] == 3.0 and legs.loc[2, "duration_s"] == 2.0
    assert legs.loc[1, "nominal_s"] == pytest.approx(10.0)
    assert legs["orbit"].tolist() == [0.0, 0.0]


def test_orbit_detection():
    t = np.arange(0, 50.0, 1.0)
    psi = rm.wrap_rad(np.linspace(0, 3 * math.pi, len(t)))  # turns 540 deg
    xt = frame(t, wp_index=np.ones(len(t), int), xte_m=np.zeros(len(t)), psi_rad=psi,
               xte_guid_m=np.zeros(len(t)))
    vals, legs = rm.leg_metrics(xt, WPS, 10.0)
    assert legs.loc[1, "turn_deg"] == pytest.approx(540.0)
    assert vals["orbit_legs"] == 1.0


def test_waypoint_metrics_hand_computed():
    st, gd = mission()
    vals, tab = rm.waypoint_metrics(st, gd, WPS)
    assert tab.loc[1, "miss_m"] == pytest.approx(math.hypot(1.0, 0.5))
    assert tab.loc[1, "t_arrival_s"] == 2.0 and tab.loc[1, "t_closest_s"] == 2.0
    assert tab.loc[2, "miss_m"] == pytest.approx(math.hypot(1.0, 2.0))
    assert tab.loc[2, "t_arrival_s"] == 4.0
    assert tab.loc[1, "t_advanced_s"] == 3.0
    assert tab["reached"].tolist() == [True, True]
    assert vals["wp_reached"] == 2 and vals["wp_all_reached"] == 1
    assert vals["mission_time_s"] == 4.0
    steps = [math.hypot(5, 2), math.hypot(4, 1.5), math.hypot(1.5, 2.5), math.hypot(1.5, 5)]
    assert vals["path_length_m"] == pytest.approx(sum(steps))
    assert vals["path_planned_m"] == pytest.approx(20.0)
    assert tab["via"].tolist() == ["radius", "radius"]
    # a small watch circle: passed along the track at t = 3 (x = 10.5 > 10), as the guidance
    small = WPS.copy()
    small[1, 2] = 0.5
    vals, tab = rm.waypoint_metrics(st, gd, small)
    assert tab.loc[1, "via"] == "along-track" and tab.loc[1, "t_arrival_s"] == 3.0
    assert not tab.loc[1, "inside_radius"] and vals["wp_inside_radius"] == 1
    # out of order: waypoint 1 never reached -> 2 does not count although inside its circle
    far = WPS.copy()
    far[1] = [20.0, 0.0, 0.5]
    vals, tab = rm.waypoint_metrics(st, gd, far)
    assert tab["reached"].tolist() == [False, False] and vals["wp_reached"] == 0
    assert tab["inside_radius"].tolist() == [False, True] and vals["wp_all_reached"] == 0


# ------------------------------------------------------------------ rudder, modes, observer, link


def test_rudder_metrics_hand_computed():
    t = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    d = np.array([0.0, 10.0, 20.0, 20.0, 10.0, 20.0])
    st = frame(t, rudder_rad=d * D)
    cmd = frame(t, nominal_rad=np.full(6, 1.0) * D, switching_rad=np.full(6, -3.0) * D,
                total_rad=np.full(6, -2.0) * D)
    v = rm.rudder_metrics(st, cmd, 20 * D, 10 * D)
    assert v["rudder_rms_deg"] == pytest.approx(math.sqrt(1400 / 6))
    assert v["rudder_max_deg"] == pytest.approx(20.0)
    assert v["rudder_sat_frac"] == pytest.approx(0.5)
    assert v["rudder_rate_lim_frac"] == pytest.approx(0.8)
    assert v["rudder_tv_deg"] == pytest.approx(40.0)
    assert v["rudder_chatter_per_min"] == pytest.approx(2 / (5 / 60))
    assert v["rudder_nominal_rms_deg"] == pytest.approx(1.0)
    assert v["rudder_switching_max_deg"] == pytest.approx(3.0)
    assert v["rudder_switching_share"] == pytest.approx(0.75)
    free = rm.rudder_metrics(st, None, None, None)
    assert free["rudder_sat_frac"] == 0.0 and math.isnan(free["rudder_limit_deg"])


def test_mode_metrics_hand_computed():
    L, C, X = rm.MODE_LOS, rm.MODE_CTE, rm.MODE_DONE
    gd = frame(np.arange(10.0), mode=[L, L, C, C, C, L, C, C, C, X])
    v = rm.mode_metrics(gd)
    assert v["mode_switches"] == 3
    assert v["mode_los_time_s"] == 3 and v["mode_cte_time_s"] == 6
    assert v["mode_los_frac"] == pytest.approx(1 / 3)
    assert v["mode_los_episodes"] == 2 and v["mode_cte_episodes"] == 2
    assert v["mode_los_dwell_mean_s"] == 1.5 and v["mode_los_dwell_max_s"] == 2
    assert v["mode_cte_dwell_mean_s"] == 3 and v["mode_cte_dwell_min_s"] == 3


def test_observer_metrics_hand_computed():
    t = [0.0, 1.0, 2.0, 3.0]
    st = frame(t, psi_rad=np.array([0, 0, 0, 179]) * D, v_mps=[0.1, 0, 0, 0],
               r_radps=np.array([2, 0, 0, 0]) * D)
    est = frame(t, psi_hat_rad=np.array([5, 1, 0.005, -179]) * D, v_hat_mps=[0, 0, 0, 0],
                r_hat_radps=[0, 0, 0, 0])
    v = rm.observer_metrics(est, st)
    assert v["obs_psi_err_max_deg"] == pytest.approx(5.0)
    assert v["obs_psi_err_rms_deg"] == pytest.approx(math.sqrt((25 + 1 + 0.005**2 + 4) / 4))
    assert v["obs_v_err_rms_mps"] == pytest.approx(0.05)
    assert v["obs_r_err_rms_deg_s"] == pytest.approx(1.0)
    # the wrapped -2 deg at t = 3 is outside 0.01 deg: not converged
    assert math.isnan(v["obs_converge_s"])
    est2 = est.copy()
    est2["psi_hat_rad"] = np.array([5, 1, 0.005, 179]) * D
    v2 = rm.observer_metrics(est2, st)
    assert v2["obs_converge_s"] == pytest.approx(1 + 0.99 / 0.995)


def test_link_metrics_hand_computed():
    pl = frame([0.0, 1.0], tx_packets=[5, 10], rx_packets=[4, 9], lost_by_sequence=[0, 1],
               bad_crc=[0, 2], bad_signature=[0, 0])
    cl = frame([0.0, 1.0], tx_packets=[4, 9], rx_packets=[5, 8], lost_by_sequence=[0, 2],
               bad_crc=[0, 1], bad_signature=[0, 3])
    lat = frame([0, 1, 2, 3, 4], latency_s=[0.001, 0.002, 0.003, 0.004, 0.010])
    st = frame([0.0, 0.01, 0.02], wall_time_ns=np.array([0, 5e8, 1e9], np.int64))
    v = rm.link_metrics(pl, cl, lat, st)
    assert v["link_plant_tx_packets"] == 10 and v["link_controller_rx_packets"] == 8
    assert v["link_lost_to_controller"] == 2 and v["link_lost_to_plant"] == 1
    assert v["link_bad_crc"] == 3 and v["link_bad_signature"] == 3
    assert v["latency_p50_ms"] == pytest.approx(3.0)
    assert v["latency_p99_ms"] == pytest.approx(4 + 0.96 * 6)
    assert v["latency_max_ms"] == pytest.approx(10.0)
    assert v["sim_steps_per_s"] == pytest.approx(2.0)
    assert v["realtime_factor"] == pytest.approx(0.02)
    assert math.isnan(rm.link_metrics(pl, cl, None, st)["latency_p50_ms"])


# ------------------------------------------------------------------ limits, formats


def test_checks_and_limits_file(tmp_path):
    lim = rm.parse_check("xte_rms_m < 0.5")
    assert (lim.name, lim.op, lim.value) == ("xte_rms_m", "<", 0.5)
    assert lim.holds(0.4) and not lim.holds(0.5) and not lim.holds(math.nan)
    assert rm.parse_check("leg3.xte_rms_m<=1").name == "leg3.xte_rms_m"
    for bad in ("xte_rms_m", "nope_m<1", "xte_rms_m<abc"):
        with pytest.raises(ValueError):
            rm.parse_check(bad)
    f = tmp_path / "lim.toml"
    f.write_text('[limits]\nxte_rms_m = { max = 0.5 }\nwp_all_reached = { min = 1 }\n'
                 'heading_settle_s = "< 20"\n')
    lims = rm.load_limits(f)
    assert [str(x) for x in lims] == ["xte_rms_m<=0.5", "wp_all_reached>=1",
                                      "heading_settle_s<20"]
    f.write_text("bogus_m = { max = 1 }\n")
    with pytest.raises(ValueError, match="unknown metric 'bogus_m'"):
        rm.load_limits(f)


# ------------------------------------------------------------------ a tiny real run folder


def write_tiny_run(run: Path, saturation: bool = False, limit_deg: float | None = None) -> Path:
    """The heading step of ``step_err`` as plant.mcap + controller.mcap + run.json (the
    rudder alternates -5/+5 deg; ``limit_deg``: the record's rudder limit)."""
    from auvlog.record import write_record
    from auvlog.scenario import parse_scenario

    run.mkdir(parents=True)
    epoch = 1_700_000_000_000_000_000
    write_record(run, parse_scenario(
        f'name = "tiny"\nduration_s = 4.0\ndt_s = 1.0\n[controller]\ntype = "smc"\n'
        f"[actuator]\nsaturation = {str(saturation).lower()}\n"
        + (f"rudder_limit_deg = {limit_deg}\n" if limit_deg is not None else "") +
        "[reference]\nheading = [[0.0, 10.0]]\n", run / "tiny.toml"))
    with McapLog(run / "plant.mcap", epoch, {"auvlog.run": {"process": "plant"}}) as lg:
        for k, (t, psi) in enumerate(zip(T5, PSI5_DEG, strict=True)):
            lg.write("/plant/state", pb.PlantState(
                t_sim_s=t, wall_time_ns=epoch + k * 100_000_000, step=k, psi_rad=psi * D,
                x_m=1.5 * t, rudder_rad=(5.0 if k % 2 else -5.0) * D, u0_mps=1.5))
        lg.write("/plant/link", pb.LinkStats(t_sim_s=4.0, tx_packets=10, rx_packets=5,
                                             lost_by_sequence=1))
    with McapLog(run / "controller.mcap", epoch, {"auvlog.run": {"process": "controller"}}
                 ) as lg:
        for k, t in enumerate(T5):
            lg.write("/controller/command", pb.RudderCommand(
                t_sim_s=t, step=k, nominal_rad=1 * D, switching_rad=-3 * D, total_rad=-2 * D,
                applied_rad=-2 * D, psi_ref_rad=10 * D))
        lg.write("/controller/link", pb.LinkStats(t_sim_s=4.0, tx_packets=5, rx_packets=10))
    return run


def test_compute_from_a_tiny_mcap_run(tmp_path):
    run = write_tiny_run(tmp_path / "tiny")
    r = rm.compute(run, rm.MetricOptions(ss_window_s=1.5))
    v = r.values
    assert not r.warnings
    assert v["heading_iae_deg_s"] == pytest.approx(12.2)
    assert v["heading_overshoot_deg"] == pytest.approx(2.0)
    assert v["heading_settle_s"] == pytest.approx(2 + 1.5 / 1.8)
    assert v["rudder_max_deg"] == pytest.approx(5.0)
    assert v["rudder_chatter_per_min"] == pytest.approx(3 / (4 / 60))
    assert v["link_plant_tx_packets"] == 10 and v["link_lost_to_plant"] == 1
    assert v["sim_steps_per_s"] == pytest.approx(10.0)
    assert r.info["scenario"] == "tiny" and r.info["mode"] == "lockstep"
    # every format renders; json round-trips with NaN -> null
    for fmt in ("table", "markdown", "csv"):
        assert "heading_settle_s" in rm.format_metrics([r, r], fmt, per_leg=True)
    doc = json.loads(rm.format_metrics([r, r], "json", per_leg=True))
    assert doc["runs"][0]["metrics"]["heading_iae_deg_s"] == pytest.approx(12.2)
    assert doc["differences"][doc["runs"][1]["name"]]["heading_iae_deg_s"] == 0.0
    assert doc["runs"][0]["segments"][0]["kind"] == "step"


def test_metrics_cli_checks_exit_codes(tmp_path, cli_main, capsys):
    run = write_tiny_run(tmp_path / "tiny")
    assert cli_main(["metrics", str(run), "--check", "heading_overshoot_deg<3",
                     "--check", "heading_err_max_deg<=10"]) == 0
    capsys.readouterr()
    lim = tmp_path / "lim.toml"
    lim.write_text("heading_iae_deg_s = { max = 5 }\nrudder_max_deg = { max = 10 }\n")
    rc = cli_main(["metrics", str(run), "--format", "json", "--check",
                   "heading_overshoot_deg<1", "--limits", str(lim)])
    err = capsys.readouterr().err
    assert rc == 1
    assert "heading_overshoot_deg<1 failed" in err and "heading_iae_deg_s<=5 failed" in err
    assert "rudder_max_deg" not in err
    # a check on a metric the run does not have fails, naming it
    assert cli_main(["metrics", str(run), "--check", "xte_rms_m<1"]) == 1
    assert "xte_rms_m<1 failed (xte_rms_m = not computed)" in capsys.readouterr().err
    # a malformed check is a user error
    assert cli_main(["metrics", str(run), "--check", "bogus<1"]) == 2
    assert "unknown metric 'bogus'" in capsys.readouterr().err


def test_missing_side_is_a_one_line_error(tmp_path, cli_main, capsys):
    run = write_tiny_run(tmp_path / "tiny")
    (run / "controller.mcap").unlink()
    for cmd in ("metrics", "report"):
        assert cli_main([cmd, str(run)]) == 2
        err = capsys.readouterr().err.strip()
        assert err == f"auvlog {cmd}: error: {run}: run folder lacks controller.mcap"
    (run / "controller.mcap").write_text("not mcap\n")
    assert cli_main(["metrics", str(run)]) == 2
    err = capsys.readouterr().err.strip()
    assert "controller.mcap" in err and "not an MCAP file" in err and "\n" not in err


def test_the_rudder_limit_is_the_run_records(tmp_path):
    """The record's limit, not a default: at 5 deg every sample of the +/-5 deg rudder is
    at the limit, at the default (~22.9 deg) none is; without saturation there is none."""
    from auvlog.replay.metrics.stream import compute_stream
    from auvlog.sim.vehicles.model import DEFAULT_RUDDER_LIMIT_RAD

    cases = [(True, 5.0, 5.0, 1.0), (True, None, math.degrees(DEFAULT_RUDDER_LIMIT_RAD), 0.0),
             (True, 7.5, 7.5, 0.0)]
    for k, (sat, lim, want_lim, want_frac) in enumerate(cases):
        run = write_tiny_run(tmp_path / f"r{k}", sat, lim)
        for how in (rm.compute, compute_stream):  # the whole reading and the streamed one
            v = how(run).values
            assert v["rudder_limit_deg"] == pytest.approx(want_lim, rel=1e-12), (lim, how)
            assert v["rudder_sat_frac"] == want_frac, (lim, how)
    v = rm.compute(write_tiny_run(tmp_path / "free", False, 5.0)).values
    assert math.isnan(v["rudder_limit_deg"]) and v["rudder_sat_frac"] == 0.0


def test_report_of_a_tiny_run(tmp_path, cli_main, capsys):
    run = write_tiny_run(tmp_path / "tiny", saturation=True)
    out = tmp_path / "rep"
    assert cli_main(["report", str(run), "--out", str(out)]) == 0
    md = (out / "report.md").read_text()
    assert "| heading_settle_s | s |" in md and "Heading per reference segment" in md
    assert (out / "report.html").read_text().startswith("<!doctype html>")
    pngs = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert pngs == ["tiny-heading.png", "tiny-rudder.png", "tiny-states.png",
                    "tiny-trajectory.png"]
    assert all(p.stat().st_size > 5000 for p in (out / "figures").glob("*.png"))
    for name in pngs:
        assert f"figures/{name}" in md


# ------------------------------------------------------------------ real SIL runs


def settle_by_hand(t: np.ndarray, abs_err: np.ndarray, band: float) -> float:
    """When abs_err enters ``band`` for good: the crossing after the last sample outside,
    linear between it and the next (docs/metrics.md), written here independently of
    ``rm.settling_time``."""
    out = np.nonzero(abs_err > band)[0]
    if not len(out):
        return 0.0
    k = int(out[-1])
    if k == len(t) - 1:
        return math.nan
    frac = (abs_err[k] - band) / (abs_err[k] - abs_err[k + 1])
    return float(t[k] + frac * (t[k + 1] - t[k]))


def test_step_settling_and_overshoot_agree_with_in_process(sil):
    r = computed(sil["fig4-01-constant-heading"])
    assert not r.warnings
    f = cached_run("fig4-01-constant-heading").frame
    # the in-process run's numbers by hand (docs/metrics.md: band max(2 % of 25, 0.5) deg,
    # overshoot past the 25 deg target), not by the metric functions under test
    t, psi = f.index.to_numpy(), np.degrees(f["psi_rad"].to_numpy())
    v = r.values
    assert v["heading_settle_s"] == pytest.approx(settle_by_hand(t, np.abs(psi - 25), 0.5),
                                                  rel=0.01)
    assert v["heading_overshoot_deg"] == pytest.approx(max(psi.max() - 25, 0.0), rel=0.01)
    assert 5.0 < v["heading_overshoot_deg"] < 8.0        # the unsaturated 25 deg step
    assert 10.0 < v["heading_settle_s"] < 25.0
    assert r.segments["step_deg"].iloc[0] == pytest.approx(25.0)
    assert v["rudder_sat_frac"] == 0.0 and math.isnan(v["rudder_limit_deg"])
    assert v["link_lost_to_plant"] == 0 and v["link_bad_crc"] == 0
    assert v["sim_steps_per_s"] > 10 and math.isnan(v["latency_p50_ms"])


@pytest.mark.parametrize("name", ["fig4-13-waypoints-offset", "fig4-17-waypoints-rectangle"])
def test_waypoint_missions_reach_every_waypoint(sil, name):
    r = computed(sil[name])
    v = r.values
    assert not r.warnings
    wps = read_record(sil[name]).task.waypoints
    assert v["wp_targets"] == len(wps) - 1
    assert v["wp_reached"] == v["wp_targets"] and v["wp_all_reached"] == 1
    assert v["mission_complete"] == 1 and v["orbit_legs"] == 0
    assert (r.waypoints["miss_m"] < 2 * r.waypoints["watch_radius_m"]).all()
    assert (np.diff(r.waypoints["t_arrival_s"]) >= 0).all()
    # no sensor noise: the truth cross-track error is the controller's own
    assert v["xte_rms_m"] == pytest.approx(v["xte_guidance_rms_m"], rel=1e-3)
    assert 1.0 <= v["path_ratio"] < 1.2
    assert v["mode_switches"] >= 1 and v["mode_cte_time_s"] > v["mode_los_time_s"]
    assert v["rudder_max_deg"] <= v["rudder_limit_deg"] + 1e-9
    assert list(r.legs.index) == list(range(1, int(v["wp_targets"]) + 1))


def test_both_laws_efforts_sil_equal_in_process_bit_for_bit(sil):
    """The LOS and CTE commands the waypoint controller logs every step
    (/controller/internals) are, in the lockstep SIL run, the in-process run's, bit for
    bit, step by step (figs 4-15/4-18 drawn from either are the same curves)."""
    from auvlog.channels import CTE_EFFORT, LOS_EFFORT

    r = computed(sil["fig4-17-waypoints-rectangle"])
    inn = r.inputs.get("/controller/internals")
    f = cached_run("fig4-17-waypoints-rectangle").frame
    assert len(inn) == len(f)
    for name in (LOS_EFFORT, CTE_EFFORT):
        assert np.array_equal(inn[name].to_numpy(), f[f"internal.{name}"].to_numpy()), name
    assert np.array_equal(inn.index.to_numpy(), f.index.to_numpy())


def test_observer_convergence_agrees_with_in_process(sil):
    r = computed(sil["fig4-12-observer-estimation-error"])
    f = cached_run("fig4-12-observer-estimation-error").frame
    ref = settle_by_hand(f.index.to_numpy(), np.abs(f["psi_err_rad"].to_numpy()) / D, 0.01)
    assert r.values["obs_psi_err_max_deg"] == pytest.approx(5.0, abs=1e-3)
    assert r.values["obs_converge_s"] == pytest.approx(ref, rel=0.01)
    assert 0 < r.values["obs_converge_s"] < 30


def test_truncated_plant_file_still_gives_metrics(sil, tmp_path, cli_main, capsys):
    src = sil["fig4-13-waypoints-offset"]  # (a sixth of the rectangle: metrics four times)
    run = tmp_path / "cut"
    shutil.copytree(src, run)
    data = (src / "plant.mcap").read_bytes()
    (run / "plant.mcap").write_bytes(data[: int(len(data) * 0.6)])
    r = rm.compute(run)
    text = " | ".join(r.warnings)
    assert "plant.mcap" in text and "recovered" in text
    assert "metrics cover only" in text and "not reached within the data read" in text
    full = computed(src).values
    assert 0 < r.values["wp_reached"] < full["wp_reached"]
    assert r.values["duration_s"] < 0.75 * full["duration_s"]
    assert math.isfinite(r.values["xte_rms_m"]) and math.isfinite(r.values["rudder_rms_deg"])
    # a damaged file: the metrics of what was read, and exit 1 naming it (#17)
    assert cli_main(["metrics", str(run), "--format", "csv"]) == 1
    cap = capsys.readouterr()
    assert "warning: cut:" in cap.err and "xte_rms_m" in cap.out
    assert "auvlog metrics: damaged: " in cap.err and "plant.mcap" in cap.err
    assert cli_main(["metrics", str(run), "--format", "csv", "--allow-damaged"]) == 0


def test_side_by_side_and_report_of_sil_runs(sil, tmp_path, cli_main, capsys):
    a, b = sil["fig4-13-waypoints-offset"], sil["fig4-17-waypoints-rectangle"]
    assert cli_main(["metrics", str(a), str(b), "--per-leg", "--check", "wp_all_reached==1"]
                    ) == 0
    out = capsys.readouterr().out
    head = out.splitlines()[0].split()
    # the same controller flies both: the columns are controller/scenario
    la, lb = "waypoint/fig4-13-waypoints-offset", "waypoint/fig4-17-waypoints-rectangle"
    assert head == ["metric", "unit", la, lb, "d", lb]
    assert "leg1.xte_rms_m" in out and "wp3.t_arrival_s" in out
    md = write_report([b], tmp_path / "rep")
    names = {p.name for p in (tmp_path / "rep" / "figures").glob("*.png")}
    assert {"run-trajectory.png", "run-modes.png", "run-rudder.png"} <= names
    assert "Cross-track per leg" in md.read_text() and "thesis figs 4-13, 4-17" in md.read_text()
