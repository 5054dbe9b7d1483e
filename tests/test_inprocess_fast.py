"""The in-process loop's fast paths equal their reference forms (issue 31 item 3).

Tolerances, chosen before the fast paths were written: EXACT (==, bit for bit) wherever
the fast path does the same floating-point operations in the same order as the reference
(the table by columns, the plant's inlined RK4, the sensors, the guidance, the servo):
earlier runs stay the same trajectories, so nothing looser is needed there. Within REL
(1e-12 relative, below) where the per-step form sums in another order than its numpy
matrix reference (the SMC law, the observer). The SIL runs the same per-step code on its
controller side, so it stays bit-equal to the in-process loop either way (tests/test_sil.py).
Each test was seen to fail with a sign planted in its fast path.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest

from auvlog.scenario import load_scenario
from auvlog.sim.control import Command, ControlStep, GuidanceStatus
from auvlog.sim.processes.inprocess import step_frame, step_row
from auvlog.sim.vehicles.model import PlantState


def _random_steps(n: int, seed: int) -> list[tuple[float, PlantState, ControlStep, float]]:
    """Rows of every kind: heading (no guidance, no estimate), guidance and estimate, and
    internal values that come, go and change type between steps."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        v = rng.normal(size=12)
        s = PlantState(*v[:6])
        g = GuidanceStatus("LOS" if i % 3 else "CTE", int(i % 4), *v[6:10]) if i % 2 else None
        internals = {"a": float(v[10])} if i % 5 else {"b": int(i), "a": float(v[11])}
        cmd = Command(rudder_rad=float(v[0]), nominal_rad=float(v[1]), sigma=float(v[2]),
                      psi_ref_rad=float(v[3]), guidance=g, internals=internals,
                      estimate=(float(v[4]), float(v[5]), float(v[6])) if i % 3 else None,
                      psi_err_rad=float(v[7]) if i % 3 else math.nan)
        out.append((0.01 * i, s, ControlStep(i, 0.01 * i, cmd, float(v[8])), float(v[9])))
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_the_table_by_columns_is_the_table_of_row_dicts(seed):
    """EXACT: the same values, columns, order and dtypes as the frame of row dicts the loop
    built before (pandas' inference from lists and from dicts agrees)."""
    from auvlog.sim.processes.inprocess import row_values

    steps = _random_steps(40, seed)
    reference = pd.DataFrame([step_row(*a) for a in steps]).set_index("t_s")
    fast = step_frame([row_values(*a) for a in steps], [a[2].command.internals for a in steps])
    pd.testing.assert_frame_equal(fast, reference, check_exact=True)
    assert list(fast.columns)[-2:] == ["internal.b", "internal.a"]  # as they first appear


def test_a_run_in_process_has_the_columns_of_its_rows():
    """A real run: the waypoint controller's internal values are columns, every step."""
    from auvlog.sim.processes.inprocess import run_in_process

    r = run_in_process(load_scenario("fig4-17-waypoints-rectangle", {"duration_s": 2.0}))
    f = r.frame
    assert len(f) == 200 and f.index[1] == 0.01
    assert f["internal.los_rudder_rad"].notna().all() and f["mode"].iloc[0] in ("LOS", "CTE")
    assert f["wp_index"].dtype == np.int64 and f["x_m"].dtype == np.float64


def _aries_plants(rng: np.random.Generator) -> list:
    """The appendix plant, one with random coefficients and current, and their servos."""
    from auvlog.sim.vehicles.model import Actuator, Plant
    from auvlog.sim.vehicles.params import AriesParams, LinearModel

    nominal = AriesParams().linear_model().to_si()
    A = nominal.A * (1 + 0.2 * rng.uniform(-1, 1, (3, 3)))
    B = nominal.B * (1 + 0.2 * rng.uniform(-1, 1, 3))
    return [Plant(nominal), Plant(LinearModel(A=A, B=B, u0=nominal.u0, units="si"),
                                  Actuator(None, None), *rng.normal(0, 0.3, 2))]


def test_the_plants_written_out_rk4_is_rk4_of_its_derivative():
    """EXACT, on random states, rudders and steps: ``Plant.step`` is ``rk4`` of
    ``Plant.derivative`` (eq. 2.40-2.42, 2.29-2.30), the servo applied first."""
    from auvlog.sim.vehicles import rk4

    rng = np.random.default_rng(3)
    for plant in _aries_plants(rng):
        for _ in range(300):
            v, r, psi, x, y, prev = rng.normal(0, [0.5, 0.3, 4.0, 300.0, 300.0, 0.3])
            s = PlantState(v, r, psi, x, y, prev)
            cmd, h = rng.normal(0, 0.5), rng.choice([0.01, 0.02, 0.8])
            d = plant.actuator.apply(cmd, prev, h)
            f = plant.derivative
            ref = rk4(lambda z, f=f, d=d: f(z[0], z[1], z[2], d), [v, r, psi, x, y], h)
            assert plant.step(s, cmd, h) == PlantState(*ref, rudder=d)


@pytest.mark.parametrize("sensor_set", ["full", "heading", "heading_position",
                                        "heading_rate_position"])
def test_the_sensors_give_each_subscribed_value_rounded_as_the_wire(sensor_set):
    """EXACT: each value of the sensor set float32-rounded as its wire field (the noise
    drawn from the seeded generator in the order heading, yaw rate, x, y on every step),
    NaN where not subscribed; on random states, with and without noise."""
    from auvlog.sim.angles import wrap_angle
    from auvlog.sim.vehicles.sensors import SensorNoise, Sensors
    from auvlog.sim.wire import SENSOR_SETS, f32

    rng = np.random.default_rng(5)
    want = SENSOR_SETS[sensor_set]
    for noise in (SensorNoise(), SensorNoise(0.01, 0.002, 0.5, seed=9)):
        sens = Sensors(sensor_set, noise, 1.5, (0.1, -0.2))
        twin = np.random.default_rng(noise.seed)
        for i in range(50):
            st = PlantState(*rng.normal(0, [0.5, 0.3, 4.0, 300.0, 300.0, 0.3]))
            if i == 7:  # beyond float32: +/-inf, as f32 rounds (the wire would refuse it)
                st = dataclasses.replace(st, x=-1e39, y=3e38 * 2)
            u = None if i % 2 else 1.2
            p = sens.measure(st, i, 10 * i, u)
            e = [float(twin.normal(0.0, sd)) for sd in (noise.heading_rad,
                 noise.yaw_rate_radps, noise.position_m, noise.position_m)] \
                if noise.heading_rad else [0.0] * 4
            uu = 1.5 if u is None else u
            c, s = math.cos(st.psi), math.sin(st.psi)
            ref = {"yaw": f32(wrap_angle(st.psi + e[0])), "yawspeed": f32(st.r + e[1]),
                   "x": f32(st.x + e[2]), "y": f32(st.y + e[3]),
                   "vx": f32(uu * c - st.v * s + 0.1), "vy": f32(uu * s + st.v * c - 0.2)}
            sent = {k for part in want for k in
                    {"heading": ["yaw"], "yaw_rate": ["yawspeed"], "position": ["x", "y"],
                     "velocity": ["vx", "vy"]}[part]}
            assert (p.step, p.t_ms) == (i, 10 * i)
            for k, v in ref.items():
                got = getattr(p, k)
                assert (got == v) if k in sent else math.isnan(got), (k, got, v)


#: The tolerance where the per-step form sums in another order than its numpy matrix
#: reference (numpy's 3 x 3 products may fuse multiply-adds): 1e-12 relative to the
#: value's size (floor 1), chosen before the comparison was run: a thousand times the
#: rounding of these sums (~1e-15), and far below anything a run shows (a rudder's float32
#: wire rounding is 3e-8 rad).
REL = 1e-12


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= REL * max(1.0, abs(b))


def _designs():
    """The thesis' SMC design in SI and one at other poles, eta and eps."""
    from auvlog.sim.control.smc import SmcGains, design_smc
    from auvlog.sim.vehicles.params import AriesParams

    m = AriesParams().linear_model()
    return [design_smc(m), design_smc(m, SmcGains((-0.1, -0.4, -0.9), 1.3, 0.2))]


def test_the_smc_per_step_form_is_eq_3_17_in_matrix_form():
    """Within REL on random states and references (headings across +/-pi included):
    ``HeadingSmc.parts`` (plain floats) against ``smc_rudder`` (numpy, eq. 3.7/3.17)."""
    from auvlog.sim.control.smc import HeadingSmc, smc_rudder

    rng = np.random.default_rng(11)
    for design in _designs():
        law = HeadingSmc(design)
        for _ in range(500):
            v, r, psi, psi_d, rate = rng.normal(0, [0.5, 0.3, 4.0, 4.0, 0.1])
            ref = smc_rudder(design, np.array([v, r, psi]), psi_d, rate)
            got = law.parts(v, r, psi, psi_d, rate)
            assert all(_close(a, b) for a, b in zip(got, (ref.nominal, ref.switching,
                                                          ref.sigma), strict=True)), (got, ref)
            assert law(v, r, psi, psi_d, rate).total == got[0] + got[1]


def test_the_observer_per_step_form_is_the_zoh_of_eq_3_24_in_matrix_form():
    """Within REL over random runs of 200 steps (estimates near +/-pi included):
    ``LuenbergerObserver.update`` (plain floats) against ``zoh_update`` (numpy) of the
    same Phi, Gamma, from the same estimate each step."""
    from auvlog.sim.control.observer import LuenbergerObserver, observer_gain, zoh_update
    from auvlog.sim.vehicles.params import AriesParams

    m = AriesParams().linear_model().to_si()
    rng = np.random.default_rng(12)
    for L in (observer_gain(m, (-0.9, -1.0, -1.1)), observer_gain(m, (-0.3, -2.0, -4.0))):
        obs = LuenbergerObserver(m, L, 0.01, rng.normal(0, [0.1, 0.1, 3.0]))
        for _ in range(200):
            u, y = rng.normal(0, [0.3, 3.0])
            want = zoh_update(obs._phi, obs._gamma, obs.xhat, u, y)
            obs.update(u, y)
            assert all(_close(a, b) for a, b in zip(obs.estimate, want, strict=True)), (
                obs.estimate, want)


def _mission(rng: np.random.Generator):
    """A random mission: legs of 5-60 m, one of zero length, watch radii 1-8 m."""
    from auvlog.sim.waypoints import Waypoint

    pts = np.cumsum(rng.uniform(-40, 40, (6, 2)), axis=0)
    pts[3] = pts[2]  # a zero-length leg: passed at once, steered by line of sight
    return [Waypoint(float(x), float(y), float(rng.uniform(1, 8))) for x, y in pts]


def test_the_guidance_per_step_form_is_its_step_of_geometry_and_laws():
    """EXACT, along random walks through random missions (every mode: LOS, CTE, leg
    switches by radius and along-track, a zero-length leg, DONE; gains changed midway):
    ``WaypointGuidance.step_values`` against ``step`` (``track_geometry``, ``advance_leg``,
    ``cte_rudder``, ``los_rudder``), each on its own guidance object."""
    from auvlog.sim.control.guidance import CTE, DONE, LOS, LosGains, WaypointGuidance

    rng = np.random.default_rng(13)
    modes: set[str] = set()
    for _ in range(20):
        wps = _mission(rng)
        ref, fast = (WaypointGuidance(wps, 1.524, -0.9, -0.35) for _ in range(2))
        x, y = wps[0].x_m, wps[0].y_m
        for k in range(400):
            tgt = wps[min(ref.index, len(wps) - 1)]
            x += 0.08 * (tgt.x_m - x) + rng.normal(0, 1.0)
            y += 0.08 * (tgt.y_m - y) + rng.normal(0, 1.0)
            psi, r = rng.normal(0, [4.0, 0.2])
            if k == 200:
                ref.los = fast.los = LosGains(a1=-0.5, eta=1.5)
            g = ref.step(x, y, psi, r)
            events: list[str] = []
            got = fast.step_values(x, y, psi, r, events)
            want = (g.rudder.nominal, g.rudder.switching, g.rudder.sigma, g.psi_cmd_rad,
                    g.los_rad, g.cte_rad, g.geom.xte_m, g.geom.along_to_go_m, g.geom.wp_dist_m,
                    g.geom.psi_track_rad)
            assert got == want and events == g.events, (k, got, want, events, g.events)
            assert (fast.mode, fast.index) == (g.mode, g.wp_index) == (ref.mode, ref.index)
            modes.add(g.mode)
    assert modes == {LOS, CTE, DONE}


def test_the_autopilots_applied_rudder_is_the_design_contexts():
    """EXACT: the rudder the autopilot feeds back (written out) is
    ``DesignContext.applied`` (wire rounding, then the servo) on random commands."""
    from auvlog.sim.control import DesignContext, Task, make_autopilot
    from auvlog.sim.control.thesis import SmcParams
    from auvlog.sim.vehicles.model import Actuator
    from auvlog.sim.vehicles.params import AriesParams
    from auvlog.sim.wire import SensorPacket

    rng = np.random.default_rng(14)
    for act in (Actuator(), Actuator(None, None), Actuator(0.3, None)):
        ctx = DesignContext(AriesParams(), 0.01, act, 0.4)
        ap = make_autopilot("smc", SmcParams(), ctx).reset(Task())
        prev = 0.0
        for i in range(300):
            c = ap.step(SensorPacket(i, 10 * i, *rng.normal(0, [3.0, 0.5, 1, 1, 1.5, 1.5])))
            want = ctx.applied(c.command.rudder_rad, prev)
            assert c.applied_rad == want, (c.command.rudder_rad, c.applied_rad, want)
            prev = want
