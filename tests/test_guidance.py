"""Waypoint tracking (section 3.2): geometry, LOS/CTE laws, switching, both missions."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from auvlog.sim.control.guidance import (
    CTE,
    LOS,
    CteGains,
    LosGains,
    SwitchGains,
    Waypoint,
    WaypointGuidance,
    advance_leg,
    los_rudder,
    track_geometry,
)
from auvlog.sim.vehicles.model import Actuator, Plant, PlantState
from auvlog.sim.vehicles.params import AriesParams
from auvlog.sim.waypoints import MIN_LEG_M, rounded_polyline


def test_track_geometry_eq_3_38_to_3_44():
    a, b = Waypoint(0, 0, 2), Waypoint(10, 0, 2)  # track due north
    g = track_geometry(a, b, 4.0, 3.0)  # 3 m east = starboard
    assert g.leg_length_m == 10 and g.psi_track_rad == 0.0
    assert g.along_to_go_m == pytest.approx(6.0)
    assert g.xte_m == pytest.approx(3.0)
    assert g.wp_dist_m == pytest.approx(math.hypot(6, 3))
    assert g.psi_los_rad == pytest.approx(math.atan2(-3, 6))
    g = track_geometry(Waypoint(0, 0, 1), Waypoint(0, 10, 1), 2.0, 4.0)  # track due east
    assert g.psi_track_rad == pytest.approx(math.pi / 2)
    assert g.xte_m == pytest.approx(-2.0)  # north of an eastward track is port


def test_track_geometry_is_the_same_for_a_translated_leg():
    """A leg that does not start at the origin (mutation testing: every other test started
    at (0, 0), so prev.x_m + target.x_m passed): moving the leg and the vehicle by the
    same offset changes nothing, and a leg from (100, -50) due east has its own numbers."""
    a, b = Waypoint(0, 0, 2), Waypoint(30, 40, 2)
    off = (100.0, -50.0)
    g0 = track_geometry(a, b, 12.0, 5.0)
    g1 = track_geometry(Waypoint(off[0], off[1], 2), Waypoint(30 + off[0], 40 + off[1], 2),
                        12.0 + off[0], 5.0 + off[1])
    for f in ("leg_length_m", "along_to_go_m", "psi_track_rad", "xte_m", "wp_dist_m",
              "psi_los_rad"):
        assert getattr(g1, f) == pytest.approx(getattr(g0, f), abs=1e-9), f
    g = track_geometry(Waypoint(100, -50, 2), Waypoint(100, 0, 2), 98.0, -20.0)  # east
    assert g.leg_length_m == pytest.approx(50.0) and g.psi_track_rad == pytest.approx(math.pi / 2)
    assert g.along_to_go_m == pytest.approx(20.0)
    assert g.xte_m == pytest.approx(2.0)  # 2 m south of an eastward track: starboard


def test_a_zero_length_leg_steers_by_line_of_sight_and_counts_as_passed():
    """A zero-length leg (eq. 3.41/3.44 would divide by L = 0): no track line, along-track
    to go 0, the track heading is the line of sight; a leg of exactly MIN_LEG_M is a leg."""
    w = Waypoint(10, 10, 2)
    g = track_geometry(w, w, 13.0, 14.0)
    assert (g.leg_length_m, g.along_to_go_m, g.xte_m) == (0.0, 0.0, 0.0)
    assert g.psi_los_rad == g.psi_track_rad == pytest.approx(math.atan2(-4.0, -3.0))
    assert g.wp_dist_m == pytest.approx(5.0)
    g = track_geometry(Waypoint(0, 0, 1), Waypoint(MIN_LEG_M, 0, 1), -1.0, 0.0)
    assert g.leg_length_m == MIN_LEG_M and g.along_to_go_m == pytest.approx(MIN_LEG_M + 1.0)


def test_advance_leg_at_its_boundaries():
    """Reached at exactly the watch radius and inside it; passed at exactly 0 m to go
    outside it, not at 0.5 m; the event says which; the last waypoint completes."""
    wps = [Waypoint(0, 0, 2), Waypoint(100, 0, 2), Waypoint(100, 100, 2)]
    for (x, y), idx, event in [
        ((98.0, 0.0), 2, "waypoint 1 reached at 2.00 m"),  # on the circle
        ((99.0, 1.0), 2, "waypoint 1 reached at 1.41 m"),  # inside, 1 m to go
        ((100.0, 5.0), 2, "waypoint 1 passed (along-track) at 5.00 m"),  # 0 m to go
        ((99.5, 5.0), 1, None),  # 0.5 m to go, outside: not yet
    ]:
        events: list[str] = []
        leg = advance_leg(wps, 1, x, y, events)
        assert (leg.index, leg.done) == (idx, False), (x, y)
        assert events == ([] if event is None else [event]), (x, y)
    events = []
    leg = advance_leg(wps[:2], 1, 99.0, 0.0, events)
    assert leg.done and leg.index == 1
    assert events == ["waypoint 1 reached at 1.00 m", "mission complete"]


def test_los_law_is_the_convergent_reading_of_eq_3_46():
    """Linear region delta ~= 8.11 r + 1.73 (psi - psi_c): derived from the thesis' gains,
    tanh'(0) = 1, d delta/dr = a3 - a4 eta a1 / phi = -1.543 + 2.5394 * 2 * 0.9499 / 0.5,
    d delta/d(psi) = a4 eta a2 / phi = 2.5394 * 2 * 0.1701 / 0.5."""
    g = LosGains()
    small = 1e-4
    d_r = los_rudder(small, 0.0, 0.0, g).total / small
    d_e = los_rudder(0.0, small, 0.0, g).total / small
    assert d_r == pytest.approx(-1.543 + 2.5394 * 2 * 0.9499 / 0.5, rel=1e-6)  # 8.106
    assert d_e == pytest.approx(2.5394 * 2 * 0.1701 / 0.5, rel=1e-6)  # 1.728
    # it settles a 30 deg command with no steady-state error on the ARIES model
    plant = Plant(AriesParams().linear_model().to_si(), Actuator())
    s = PlantState()
    for _ in range(6000):
        s = plant.step(s, los_rudder(s.r, s.psi, math.radians(30), g).total, 0.01)
    assert abs(math.degrees(s.psi) - 30) < 0.01


def test_other_sign_reading_of_eq_3_46_diverges():
    """The '+' reading of the switching term, from the law's own parts (nominal a3 r,
    switching -a4 eta tanh): nominal - switching runs away from the command."""
    g = LosGains()
    plant = Plant(AriesParams().linear_model().to_si(), Actuator())
    s = PlantState()
    for _ in range(6000):
        parts = los_rudder(s.r, s.psi, math.radians(30), g)
        s = plant.step(s, parts.nominal - parts.switching, 0.01)
    assert abs(math.degrees(s.psi) - 30) > 10


def test_along_track_fallback_prevents_orbiting():
    """A vehicle that misses a watch circle still moves on (S_i <= 0 means passed)."""
    wps = [Waypoint(0, 0, 1), Waypoint(50, 0, 1), Waypoint(100, 0, 1)]
    m = AriesParams().linear_model().to_si()
    gd = WaypointGuidance(wps, m.u0, m.A[1, 1], m.B[1])
    # 5 m to starboard of the track, beyond waypoint 1's 1 m circle
    step = gd.step(50.5, 5.0, 0.0, 0.0)
    assert step.wp_index == 2 and any("passed" in e for e in step.events)


def _guidance(mode: str, switch: SwitchGains = SwitchGains()) -> WaypointGuidance:
    m = AriesParams().linear_model().to_si()
    gd = WaypointGuidance([Waypoint(0, 0, 1), Waypoint(100, 0, 1)], m.u0, m.A[1, 1], m.B[1],
                          switch=switch)
    gd.mode = mode
    return gd


def test_mode_switch_at_40_deg_both_ways():
    """Both thresholds, from each mode: LOS hands back to CTE below 40 deg (at 39, not at
    41) and CTE goes to LOS above 40 deg (at 41, not at 39); the error is wrapped."""
    for start, deg, want in [(LOS, 39, CTE), (LOS, 41, LOS), (LOS, -39, CTE),
                             (LOS, -41, LOS), (CTE, 41, LOS), (CTE, 39, CTE),
                             (CTE, -41, LOS), (CTE, 350, CTE), (LOS, 350, CTE)]:
        gd = _guidance(start)
        assert gd.step(1.0, 0.0, math.radians(deg), 0.0).mode == want, (start, deg)


def test_hysteresis_uses_each_threshold_for_its_own_direction():
    """With a hysteresis band (LOS at > 50 deg, CTE at < 30 deg) a 40 deg error keeps the
    mode it finds, whichever it is; 29/31 and 49/51 straddle the two thresholds."""
    band = SwitchGains(to_los_rad=math.radians(50), to_cte_rad=math.radians(30))
    for start, deg, want in [(LOS, 40, LOS), (CTE, 40, CTE), (LOS, 31, LOS), (LOS, 29, CTE),
                             (CTE, 49, CTE), (CTE, 51, LOS)]:
        assert _guidance(start, band).step(1.0, 0.0, math.radians(deg), 0.0).mode == want, \
            (start, deg)


def test_cte_law_holds_a_track_against_an_offset():
    """Started 10 m to starboard, parallel: the CTE SMC brings eps to ~0 without LOS."""
    wps = [Waypoint(0, 0, 2), Waypoint(2000, 0, 2)]
    m = AriesParams().linear_model().to_si()
    plant = Plant(m, Actuator())
    gd = WaypointGuidance(wps, m.u0, m.A[1, 1], m.B[1], cte=CteGains())
    gd.mode = CTE
    s = PlantState(y=10.0)
    for _ in range(12000):
        st = gd.step(s.x, s.y, s.psi, s.r)
        s = plant.step(s, st.rudder.total, 0.01)
    assert abs(st.geom.xte_m) < 0.05


def test_rounded_polyline_arcs_are_tangent_and_on_the_fillet_circle():
    pts = rounded_polyline([(0, 0), (100, 0), (100, 100)], 20.0, 30.0)
    # corner (100, 0) turning from north to east: arc centre (80, 20), radius 20
    arc = [p for p in pts if 79.0 < p[0] < 100.5 and -0.5 < p[1] < 21]
    assert len(arc) == 4  # 90 deg in 30 deg steps: 4 points including both tangents
    for x, y in arc:
        assert math.hypot(x - 80, y - 20) == pytest.approx(20.0)
    assert pts[0] == (0.0, 0.0) and pts[-1] == (100.0, 100.0)


@pytest.mark.parametrize("name", ["fig4-13-waypoints-offset", "fig4-17-waypoints-rectangle"])
def test_mission_reaches_every_waypoint_in_order_without_orbiting(run_of, name):
    r = run_of(name)
    f = r.frame
    wps = r.record.task.waypoints
    assert r.completed
    idx = f.wp_index.to_numpy()
    assert np.all(np.diff(idx) >= 0)  # in order
    assert sorted(set(idx)) == list(range(1, len(wps)))  # every one
    last = f.attrs["final_state"]
    final = wps[-1]
    assert math.hypot(last.x - final.x_m, last.y - final.y_m) <= final.watch_radius_m + 0.02
    # no orbiting: the heading never turns through more than 360 deg on any leg
    for _, g in f.groupby("wp_index"):
        turned = np.abs(np.diff(np.unwrap(g.psi_rad.to_numpy()))).sum()
        assert turned < 2 * math.pi
    # the mission time is close to path length / speed (no detours)
    plan = sum(math.hypot(b.x_m - a.x_m, b.y_m - a.y_m) for a, b in itertools.pairwise(wps))
    assert f.index[-1] < 1.25 * plan / 1.524


def test_rectangle_cross_track_per_leg(run_of):
    r = run_of("fig4-17-waypoints-rectangle")
    f, wps = r.frame, r.record.task.waypoints
    per_leg = f.groupby("wp_index").xte_m.agg(lambda x: float(np.sqrt(np.mean(x**2))))
    sides = [i for i in range(2, len(wps))
             if math.hypot(wps[i].x_m - wps[i - 1].x_m, wps[i].y_m - wps[i - 1].y_m) > 50]
    assert len(sides) == 4  # the straight sides after the first corner
    assert per_leg.loc[sides].max() < 1.0
    assert np.sqrt(np.mean(f.xte_m**2)) < 2.5
    assert set(f["mode"]) >= {"LOS", "CTE"}


def test_both_laws_logged_every_step_the_idle_one_an_independent_call(run_of):
    """Figs 4-15/4-18 plot the LOS and the CTE efforts together: the waypoint controller
    logs both laws' commands every step (internals ``los_rudder_rad``, ``cte_rudder_rad``).
    The active one is the applied command; the idle one equals a fresh call of its law on
    the state the controller measured (float32 on the wire) and the logged leg."""
    from auvlog.sim.control.guidance import CTE_EFFORT, LOS_EFFORT, cte_rudder
    from auvlog.sim.wire import mission_roundtrip

    res = run_of("fig4-18-waypoints-rectangle-corners")
    f, p = res.frame, res.record.controller.params
    wps = mission_roundtrip(res.record.task.waypoints)
    m = AriesParams().linear_model().to_si()
    los_log, cte_log = f[f"internal.{LOS_EFFORT}"], f[f"internal.{CTE_EFFORT}"]
    active = np.where(f["mode"] == LOS, los_log, cte_log)
    flown = f["mode"].isin([LOS, CTE]).to_numpy()
    assert np.array_equal(active[flown], f["total_rad"].to_numpy()[flown])
    idle_checked = {LOS: 0, CTE: 0}
    for t, row in f[flown].iloc[::7].iterrows():  # every 7th step: 8,000 of 56,000
        psi, r = (float(np.float32(row[c])) for c in ("psi_rad", "r_radps"))
        x, y = float(np.float32(row["x_m"])), float(np.float32(row["y_m"]))
        i = int(row["wp_index"])
        geom = track_geometry(wps[i - 1], wps[i], x, y)
        if row["mode"] == CTE:  # LOS idle: steering to the LOS heading (eq. 3.45-3.46)
            want, got = los_rudder(r, psi, geom.psi_los_rad, p.los).total, los_log[t]
        else:  # CTE idle (eq. 3.50, gamma1 = a22, gamma2 = b2 of the nominal SI model)
            want = cte_rudder(r, psi, geom, m.u0, float(m.A[1, 1]), float(m.B[1]),
                              p.cte).total
            got = cte_log[t]
        assert got == want, (t, row["mode"])
        idle_checked[row["mode"]] += 1
    # both laws were idle for a while: LOS flies the four corners (fig 4-18)
    assert idle_checked[LOS] > 100 and idle_checked[CTE] > 100


#: Nominal xte RMS of the corner rectangle at dt 0.02 s (docs/model.md, "Figure 4-18"),
#: the base of the corner campaign's limit, and the factor docs/campaigns.md chose.
CORNER_NOMINAL_XTE_RMS_M, CORNER_XTE_FACTOR = 3.80, 1.5


def test_corner_campaign_limits_parse_and_pass_at_nominal():
    """sim/campaigns/rectangle-corners.toml gives fig 4-18's layout limits of its own: they
    parse, the nominal run (no perturbation) passes every one, and the xte RMS limit is
    1.5 x the nominal measured here (so it is not the fillet layout's 2 m, which this
    layout fails by design)."""
    from auvlog.campaign import load_spec
    from auvlog.campaign.worker import frame_inputs
    from auvlog.replay.metrics import compute_inputs, parse_check
    from auvlog.scenario import load_scenario
    from auvlog.sim.processes.inprocess import run_in_process

    root = Path(__file__).resolve().parents[1]
    spec = load_spec(root / "sim" / "campaigns" / "rectangle-corners.toml")
    (case,) = spec.cases
    assert case.scenario == "fig4-18-waypoints-rectangle-corners"
    limits = [parse_check(e) for e in case.limits]
    assert {lim.name for lim in limits} >= {"wp_all_reached", "mission_complete",
                                            "orbit_legs", "xte_rms_m"}
    r = compute_inputs(frame_inputs(run_in_process(
        load_scenario(case.scenario, case.overrides))))
    assert [str(lim) for lim in limits if not lim.holds(r.values[lim.name])] == []
    xte = r.values["xte_rms_m"]
    assert xte == pytest.approx(CORNER_NOMINAL_XTE_RMS_M, abs=0.005)
    (xte_limit,) = [lim for lim in limits if lim.name == "xte_rms_m"]
    assert xte_limit.value == pytest.approx(CORNER_XTE_FACTOR * xte, rel=0.005)


def test_los_rudder_by_hand_and_the_short_way_round():
    """delta = a3 r - a4 eta tanh(sigma / phi), sigma = a1 r + a2 wrap(psi_c - psi), with
    the thesis' gains, worked by hand (eq. 3.45-3.46)."""
    g = LosGains()
    p = los_rudder(0.05, 0.2, 0.5, g)
    sigma = -0.9499 * 0.05 + 0.1701 * 0.3
    assert p.sigma == pytest.approx(sigma, abs=1e-15)
    assert p.nominal == pytest.approx(-1.543 * 0.05, abs=1e-15)
    assert p.switching == pytest.approx(-2.5394 * 2.0 * math.tanh(sigma / 0.5), abs=1e-15)
    # psi 3.0 rad, command -3.0 rad: 0.283 rad to port the short way, not 6 rad
    p = los_rudder(0.0, 3.0, -3.0, g)
    assert p.sigma == pytest.approx(0.1701 * (2 * math.pi - 6.0), abs=1e-12)


@pytest.mark.parametrize("e_deg, r", [(10.0, 0.02), (-35.0, -0.05), (60.0, 0.08),
                                      (150.0, 0.01)])
def test_cte_rudder_makes_sigma_decay_at_the_switching_rate(e_deg, r):
    """Eq. 3.48-3.50 derived here from the model the law assumes: eps_dot = u0 sin e,
    eps_ddot = u0 r cos e, e_dot = r, r_dot = gamma1 r + gamma2 delta. Then
    sigma_dot = u0 cos e (gamma1 r + gamma2 delta) - u0 r^2 sin e + l1 u0 r cos e
    + l2 u0 sin e, and the law's rudder must give sigma_dot = -eta tanh(sigma / phi)
    (where |cos e| is above the guard)."""
    from auvlog.sim.control.guidance import cte_rudder

    m = AriesParams().linear_model().to_si()
    u0, gamma1, gamma2 = m.u0, m.A[1, 1], m.B[1]
    g = CteGains()
    prev, target = Waypoint(100.0, -50.0, 3.0), Waypoint(160.0, 30.0, 3.0)
    geom = track_geometry(prev, target, 130.0, -15.0)
    e = math.radians(e_deg)  # heading off the track (eq. 3.47)
    psi = geom.psi_track_rad + e
    p = cte_rudder(r, psi, geom, u0, gamma1, gamma2, g)
    sigma = u0 * r * math.cos(e) + g.lambda1 * u0 * math.sin(e) + g.lambda2 * geom.xte_m
    assert p.sigma == pytest.approx(sigma, abs=1e-12)
    delta = p.nominal + p.switching
    sigma_dot = (u0 * math.cos(e) * (gamma1 * r + gamma2 * delta) - u0 * r * r * math.sin(e)
                 + g.lambda1 * u0 * r * math.cos(e) + g.lambda2 * u0 * math.sin(e))
    assert sigma_dot == pytest.approx(-g.eta * math.tanh(sigma / g.phi), abs=1e-12)
    assert p.switching == pytest.approx(-g.eta * math.tanh(sigma / g.phi)
                                        / (u0 * gamma2 * math.cos(e)), abs=1e-12)


def test_cte_rudder_clamps_cos_at_the_guard_keeping_its_sign():
    """Across the track (|cos e| < cos_guard) eq. 3.50's 1 / cos e is held at
    +/- 1 / cos_guard: the switching part is -eta tanh(sigma/phi) / (u0 gamma2 (+/-)0.2)."""
    from auvlog.sim.control.guidance import cte_rudder

    m = AriesParams().linear_model().to_si()
    u0, gamma1, gamma2 = m.u0, m.A[1, 1], m.B[1]
    g = CteGains()
    geom = track_geometry(Waypoint(0.0, 0.0, 3.0), Waypoint(50.0, 0.0, 3.0), 20.0, 1.0)
    for psi_deg, sign in ((89.0, 1.0), (91.0, -1.0), (-89.0, 1.0), (-91.0, -1.0)):
        e = math.radians(psi_deg)
        p = cte_rudder(0.01, e, geom, u0, gamma1, gamma2, g)
        c = sign * g.cos_guard
        sigma = u0 * 0.01 * c + g.lambda1 * u0 * math.sin(e) + g.lambda2 * geom.xte_m
        assert p.sigma == pytest.approx(sigma, abs=1e-12)
        assert p.switching == pytest.approx(-g.eta * math.tanh(sigma / g.phi)
                                            / (u0 * gamma2 * c), abs=1e-12)


@pytest.mark.parametrize("cls, field", [("LosGains", "a4"), ("CteGains", "lambda1"),
                                        ("SwitchGains", None)])
def test_guidance_gains_are_frozen_values(cls, field):
    """A run's gains are values (a change during a run makes new ones, auvlog.mission):
    assigning to one raises, and equal gains compare and hash equal."""
    import dataclasses

    from auvlog.sim.control import guidance

    tp = getattr(guidance, cls)
    g = tp()
    name = field or dataclasses.fields(tp)[0].name
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(g, name, 1.0)
    assert tp() == g and hash(tp()) == hash(g)
    assert dataclasses.replace(g, **{name: 1.0}) != g


def test_an_error_exactly_at_a_threshold_keeps_the_mode():
    """The switch is strict both ways (section 3.2: LOS when the error *exceeds* the
    angle, CTE when it *falls below* it): an error of exactly the threshold keeps either
    mode. 45 deg, because wrap_angle(radians(45)) is radians(45) to the last bit (40 deg
    is not), so the comparison sees exactly the threshold."""
    a = math.radians(45.0)
    from auvlog.sim.angles import wrap_angle

    assert wrap_angle(a) == a and wrap_angle(-a) == -a
    at = SwitchGains(to_los_rad=a, to_cte_rad=a)
    for start in (LOS, CTE):
        for psi in (a, -a):
            step = _guidance(start, at).step(1.0, 0.0, psi, 0.0)
            assert (step.mode, step.events) == (start, []), (start, psi)


def test_a_mode_change_is_one_event_naming_both_modes():
    """The change is said once, as "mode OLD -> NEW" (the events channel and the report
    quote it), and only on the step that changes."""
    gd = _guidance(LOS)
    assert gd.step(1.0, 0.0, math.radians(10), 0.0).events == ["mode LOS -> CTE"]
    assert gd.step(1.0, 0.0, math.radians(10), 0.0).events == []
    assert gd.step(1.0, 0.0, math.radians(60), 0.0).events == ["mode CTE -> LOS"]


def test_a_mission_of_one_waypoint_is_refused():
    m = AriesParams().linear_model().to_si()
    with pytest.raises(ValueError, match=r"^a waypoint mission needs at least two waypoints$"):
        WaypointGuidance([Waypoint(0, 0, 1)], m.u0, m.A[1, 1], m.B[1])


def test_a_finished_mission_holds_the_last_legs_heading():
    """After the last waypoint (mode DONE, ``done`` True and not before) each step steers
    by the LOS law to the last leg's track heading (section 3.2; docs/mavlink.md), with
    the last leg's geometry wherever the vehicle drifts; three waypoints, so that the
    first leg (0,0)->(50,0), the diagonal (0,0)->(50,50) and the last (50,0)->(50,50)
    all differ: psi_trk = pi/2 is only the last one's."""
    from auvlog.sim.control.guidance import DONE, cte_rudder

    m = AriesParams().linear_model().to_si()
    wps = [Waypoint(0, 0, 1), Waypoint(50, 0, 1), Waypoint(50, 50, 1)]
    gd = WaypointGuidance(wps, m.u0, m.A[1, 1], m.B[1])
    assert gd.done is False
    first = gd.step(49.5, 0.0, 0.0, 0.0)  # inside wp 1's watch radius: the last leg
    assert (first.mode, first.wp_index, gd.done) == (LOS, 2, False)  # 90 deg off it
    end = gd.step(50.0, 49.5, 1.0, 0.0)  # inside the last one's
    assert (end.mode, end.wp_index, gd.done) == (DONE, 2, True)
    assert end.events[-1] == "mission complete"
    x, y, psi, r = 30.0, 70.0, 0.3, 0.02  # drifted off, past the end, turning
    s = gd.step(x, y, psi, r)
    geom = track_geometry(wps[1], wps[2], x, y)
    assert (s.mode, s.wp_index, s.events, s.geom) == (DONE, 2, [], geom)
    assert s.psi_cmd_rad == geom.psi_track_rad == math.pi / 2
    los = los_rudder(r, psi, math.pi / 2, gd.los)
    assert s.rudder == los and s.los_rad == los.total
    assert s.cte_rad == cte_rudder(r, psi, geom, m.u0, m.A[1, 1], m.B[1], gd.cte).total
    assert gd.done is True


def test_a_guidance_step_starts_with_no_events_and_no_efforts():
    """GuidanceStep's defaults: a fresh (unshared) empty event list, and NaN efforts
    (a controller that fills neither logs NaN, not a number it never computed)."""
    from auvlog.sim.control.guidance import GuidanceStep

    geom = track_geometry(Waypoint(0, 0, 1), Waypoint(10, 0, 1), 0.0, 0.0)
    parts = los_rudder(0.0, 0.0, 0.0, LosGains())
    a, b = (GuidanceStep(parts, LOS, 1, geom, 0.0) for _ in range(2))
    a.events.append("x")
    assert b.events == [] and math.isnan(b.los_rad) and math.isnan(b.cte_rad)


def test_mode_and_effort_names_are_the_logged_and_documented_ones():
    """The mode names are the /controller/guidance enum's (auvlog.channels, HEADING=1 ..
    DONE=4: a renamed mode is logged as MODE_UNSPECIFIED) and the two efforts are the
    /controller/internals names docs/metrics.md and old logs use."""
    from auvlog.channels import MODE_VALUES
    from auvlog.sim.control.guidance import CTE_EFFORT, DONE, HEADING, LOS_EFFORT

    assert {HEADING: 1, LOS: 2, CTE: 3, DONE: 4} == MODE_VALUES
    assert (LOS_EFFORT, CTE_EFFORT) == ("los_rudder_rad", "cte_rudder_rad")
    doc = (Path(__file__).parents[1] / "docs" / "metrics.md").read_text()
    assert f"`{LOS_EFFORT}`, `{CTE_EFFORT}`" in doc


def test_a_ground_station_may_set_the_switch_angles_within_1_to_180_deg():
    """docs/mavlink.md's table: SWI_TO_LOS_DEG and SWI_TO_CTE_DEG in [1, 180] deg (every
    heading error the guidance can see); a value just outside is refused."""
    from auvlog.mission.params import changed, tunables
    from auvlog.sim.control.thesis import WaypointParams

    p = WaypointParams()
    t = tunables(p)
    for name, field in (("SWI_TO_LOS_DEG", "to_los_rad"), ("SWI_TO_CTE_DEG", "to_cte_rad")):
        assert (t[name].lo, t[name].hi) == pytest.approx((1.0, 180.0), abs=1e-12)
        assert t[name].path == ("switch", field)
        assert getattr(changed(p, name, 1.0).switch, field) == pytest.approx(math.radians(1))
        for bad in (0.999, 180.001):
            with pytest.raises(ValueError, match=name):
                changed(p, name, bad)


def test_every_guidance_gain_bound_is_the_documented_one():
    """docs/mavlink.md's bounds table, row by row, is what a ground station's PARAM_SET
    is checked against (the LOS, CTE and switch gains' ``BOUNDS``; the SMC's)."""
    import re

    from auvlog.mission.params import tunables
    from auvlog.sim.control.thesis import SmcParams, WaypointParams

    doc = (Path(__file__).parents[1] / "docs" / "mavlink.md").read_text()
    rows = re.findall(r"(?m)^\| ([A-Z][A-Z0-9_]*(?:, [A-Z][A-Z0-9_]*)*) \| "
                      r"\[([-0-9.e]+), ([-0-9.e]+)\] \|", doc)
    table = {**tunables(WaypointParams()), **tunables(SmcParams())}
    seen = set()
    for names, lo, hi in rows:
        for name in names.split(", "):
            assert (table[name].lo, table[name].hi) == pytest.approx(
                (float(lo), float(hi)), rel=1e-12, abs=1e-12), name
            seen.add(name)
    assert {n for n in table if n.startswith(("LOS_", "CTE_", "SWI_", "SMC_"))} <= seen
    assert len(seen) >= 15
