"""Observer-based SMC (section 3.1.2): the appendix L is unstable; the designed ones work."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auvlog.sim.control.observer import C, LuenbergerObserver, observer_gain, observer_poles
from auvlog.sim.vehicles.params import APPENDIX_K, APPENDIX_L, AriesParams


def test_appendix_observer_gain_is_ten_K_and_unstable():
    assert np.allclose(APPENDIX_L, 10 * APPENDIX_K, atol=1e-3)
    m = AriesParams().linear_model()
    poles = observer_poles(m, APPENDIX_L)
    assert np.real(poles).max() > 9.0  # eig(A - L C) ~ {-0.148, -9.98, +9.87}
    # and the estimation error of the appendix observer diverges within seconds
    F = m.A - np.outer(APPENDIX_L, C)
    e = np.array([0.0, 0.0, math.radians(1.0)])
    for _ in range(500):  # 5 s
        e = e + 0.01 * (F @ e)
    assert np.abs(e).max() > 1e3


def test_designed_gain_places_poles_and_matches_notes():
    m = AriesParams().linear_model()
    L = observer_gain(m, (-0.9, -1.0, -1.1))
    assert sorted(np.real(observer_poles(m, L))) == pytest.approx([-1.1, -1.0, -0.9], abs=1e-9)
    # NOTES.md (printed appendix matrices): [-44.23, 2.262, 2.744]
    assert pytest.approx([-44.23, 2.262, 2.744], rel=3e-3) == L


def test_discrete_observer_converges_on_the_true_plant():
    m = AriesParams().linear_model().to_si()
    L = observer_gain(m, (-0.9, -1.0, -1.1))
    dt = 0.01
    obs = LuenbergerObserver(m, L, dt, (0.0, 0.0, math.radians(-5)))
    x = np.array([0.05, 0.01, 0.0])
    from scipy.linalg import expm

    M = np.zeros((4, 4))
    M[:3, :3], M[:3, 3] = m.A, m.B
    E = expm(M * dt)
    for k in range(3000):
        u = 0.05 * math.sin(0.1 * k * dt)
        obs.update(u, x[2])
        x = E[:3, :3] @ x + E[:3, 3] * u
    # y varies within a step while the ZOH form holds it: a small, bounded residual
    assert np.abs(obs.xhat - x).max() < 2e-4 < math.radians(5) / 400


def test_observer_smc_estimation_error_below_001_deg_after_30_s(run_of):
    f = run_of("fig4-12-observer-estimation-error").frame
    err = np.degrees(f.psi_err_rad.to_numpy())
    t = f.index.to_numpy()
    assert abs(err[0]) == pytest.approx(5.0, abs=1e-3)  # started 5 deg off (figure 4-12)
    assert np.abs(err[t >= 30.0]).max() < 0.01


def test_observer_smc_tracks_within_2x_of_state_feedback(run_of):
    def rms(name: str) -> float:
        f = run_of(name).frame
        e = np.angle(np.exp(1j * (f.psi_rad - f.psi_ref_rad).to_numpy()))
        return float(np.sqrt(np.mean(e**2)))

    sf, ob = rms("fig4-04-varying-heading"), rms("fig4-08-observer-varying-heading")
    assert ob < 2 * sf
    sf_p, ob_p = rms("fig4-06-varying-heading-perturbed"), rms(
        "fig4-10-observer-varying-heading-perturbed")
    assert ob_p < 2 * sf_p


def test_observer_smc_receives_heading_only():
    from auvlog.scenario import load_scenario
    from auvlog.sim.wire import SENSOR_SETS

    rec = load_scenario("fig4-12-observer-estimation-error")
    assert SENSOR_SETS[rec.controller.sensors] == ("heading",)


def test_pole_placement_observer_loses_a_20_percent_weaker_rudder_the_robust_one_not():
    """Was ``test_observer_smc_is_not_robust_to_a_20_percent_weaker_rudder``: with the old
    default L (poles -0.9, -1.0, -1.1) the observer-based SMC loses the heading when
    N_delta is 20 % low. That was a property of those poles, not of observer-based SMC
    (issue 15): the robust default (auvlog.sim.control.design, stable over the whole +/-20 % box)
    settles on the same plant like the state-feedback SMC. Both halves are kept."""
    import math

    from auvlog.scenario import load_scenario
    from auvlog.sim.processes.inprocess import run_in_process

    weak = {"vehicle": {"perturb": {"factors": {"N_delta": 0.8}}}}
    poles = {**weak, "controller": {"observer_design": "poles"}}
    obs = run_in_process(load_scenario("fig4-12-observer-estimation-error", weak)).frame
    old = run_in_process(load_scenario("fig4-12-observer-estimation-error", poles)).frame
    sf = run_in_process(load_scenario("fig4-01-constant-heading", weak)).frame
    err = lambda f: abs(math.degrees(f.psi_rad.iloc[-1]) - 25.0)  # noqa: E731
    assert err(sf) < 0.05
    assert err(obs) < 0.05
    assert err(old) > 10.0


def test_one_observer_step_is_the_closed_form_zoh_of_eq_3_24():
    """x1 = Phi x0 + F^-1 (Phi - I) G w with F = A - L C, G = [B L], w = (u, y) held:
    the zero-order hold solved by hand (F is invertible: its poles are placed), against the
    code's augmented-matrix exponential. Then the short way round at +/-pi, and the wrapped
    error's sign (psi - psi_hat)."""
    from scipy.linalg import expm

    m = AriesParams().linear_model().to_si()
    L = observer_gain(m, (-0.9, -1.0, -1.1))
    dt = 0.05
    x0 = np.array([0.03, -0.01, 0.4])
    u, y = 0.12, 0.45
    F = m.A - np.outer(L, C)
    G = np.column_stack([m.B, L])
    phi = expm(F * dt)
    want = phi @ x0 + np.linalg.solve(F, (phi - np.eye(3)) @ G @ np.array([u, y]))
    obs = LuenbergerObserver(m, L, dt, x0)
    obs.update(u, y)
    assert obs.xhat == pytest.approx(want, abs=1e-12)
    v, r, psi = obs.estimate
    assert (v, r, psi) == tuple(obs.xhat) and all(type(a) is float for a in obs.estimate)
    assert obs.error(0.5) == pytest.approx(0.5 - want[2], abs=1e-15)
    assert obs.error(want[2] - 0.1) == pytest.approx(-0.1, abs=1e-12)

    # estimate at +179 deg, measurement at -179 deg: 2 deg of innovation, not -358
    x0 = np.array([0.0, 0.0, math.radians(179.0)])
    y = math.radians(-179.0)
    near = x0[2] + math.radians(2.0)
    want = phi @ x0 + np.linalg.solve(F, (phi - np.eye(3)) @ G @ np.array([0.0, near]))
    want[2] = (want[2] + math.pi) % (2 * math.pi) - math.pi  # kept in (-pi, pi]
    obs = LuenbergerObserver(m, L, dt, x0)
    obs.update(0.0, y)
    assert obs.xhat == pytest.approx(want, abs=1e-12)
    assert obs.error(y) == pytest.approx(math.radians(-179.0) - want[2] + 2 * math.pi,
                                         abs=1e-12)


def test_a_complex_pole_pair_is_placed_too_and_units_are_checked():
    m = AriesParams().linear_model()
    poles = (-0.8 + 0.3j, -0.8 - 0.3j, -1.2)
    L = observer_gain(m, poles)
    assert np.isrealobj(L)
    got = sorted(observer_poles(m, L), key=lambda p: (p.real, p.imag))
    assert np.allclose(got, sorted(poles, key=lambda p: (p.real, p.imag)), atol=1e-9)
    assert m.units != "si"  # the appendix's units: the observer and Kalman design refuse
    with pytest.raises(ValueError, match=r"^the observer runs in SI: pass model\.to_si\(\)$"):
        LuenbergerObserver(m, L, 0.01, (0.0, 0.0, 0.0))
    from auvlog.sim.control.observer import KalmanNoise, kalman_gain

    with pytest.raises(ValueError,
                       match=r"^the Kalman gain is designed in SI: pass model\.to_si\(\)$"):
        kalman_gain(m, KalmanNoise(), 0.01)


def test_the_default_pole_placement_is_the_thesis_notes_working_design():
    """design = "poles" without poles: eig(A - L C) = {-0.9, -1.0, -1.1}, the working design
    of the thesis notes (about 3x the controller's poles), L = [-44.23, 2.262, 2.744]."""
    from auvlog.sim.control.observer import DEFAULT_OBSERVER_POLES, ObserverGains

    g = ObserverGains(design="poles")
    assert g.poles == DEFAULT_OBSERVER_POLES
    m = AriesParams().linear_model()
    L = observer_gain(m, g.poles)
    assert sorted(np.real(observer_poles(m, L))) == pytest.approx([-1.1, -1.0, -0.9], abs=1e-9)
    assert pytest.approx([-44.23, 2.262, 2.744], rel=3e-3) == L


def test_the_kalman_noise_defaults_are_the_documented_ones():
    """docs/scenarios.md's `[controller.observer_noise]` defaults: 0.002 m/s^2 and
    0.005 rad/s^2 per sqrt(Hz) of process noise, 0.5 deg of heading noise per sample (a
    default changes every "kalman" design's gain, so it is a documented choice)."""
    from pathlib import Path

    from auvlog.sim.control.observer import KalmanNoise

    k = KalmanNoise()
    assert (k.sway_accel_mps2, k.yaw_accel_radps2) == (0.002, 0.005)
    assert k.heading_rad == pytest.approx(math.radians(0.5), rel=1e-15)
    doc = (Path(__file__).parents[1] / "docs" / "scenarios.md").read_text()
    assert "| 0.002, 0.286 (0.005 rad/s^2), 0.5 |" in doc
    assert round(math.degrees(k.yaw_accel_radps2), 3) == 0.286


def test_the_observer_design_inputs_are_not_ground_station_parameters():
    """ObserverGains says TUNABLE = False: L is designed before the run from its fields,
    so none of them (design, box_percent, the Kalman noise) may be a live parameter; the
    SMC's eta and eps next to it are."""
    from auvlog.mission.params import tunables
    from auvlog.sim.control.thesis import ObserverSmcParams

    paths = [t.path for t in tunables(ObserverSmcParams()).values()]
    assert ("smc", "eta") in paths and ("smc", "eps") in paths
    assert not [p for p in paths if p[0] == "observer"], paths
