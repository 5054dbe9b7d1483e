"""Luenberger observer driven by heading only (thesis section 3.1.2, eq. 3.19-3.27).

    xhat_dot = A xhat + B u + L (y - C xhat),   y = psi,  C = [0 0 1]      (eq. 3.24)

The appendix gain L = [-10.3271, -98.5824, 0] is exactly 10 K and makes A - L C unstable
(eigenvalues about -0.148, -9.98, +9.87): the Lyapunov argument of eq. 3.35 does not hold
for it (``test_appendix_observer_gain_is_unstable``). Three designs of L (``ObserverGains``,
scenario key ``controller.observer_design``; ``auvlog.sim.control.design.design_observer`` picks
one):

* ``"robust"`` (default): poles searched so that the linearised loop of plant, observer
  and SMC stays stable over the whole +/-20 % box (``auvlog.sim.control.design``; ARIES: of its
  coefficients, another vehicle: of its nominal linearisation's A, B entries): the step the
  thesis describes after eq. 3.35 (observer gains *chosen* so its beta terms stay positive over
  the 20 % region) and that a bare pole placement skips;
* ``"poles"``: pole placement at given poles, e.g. [-0.9, -1.0, -1.1] rad/s (about 3x the
  slowest closed-loop pole; thesis units L ~= [-44.3, 2.26, 2.74]); fast, but unstable on
  about 20 % of the box (docs/model.md);
* ``"kalman"``: the steady-state Kalman gain for white process noise on v_dot, r_dot and
  white heading noise (``kalman_gain``), for noisy headings.

Discretisation: the observer runs at the control step with y and u held over the step
(zero-order hold), x_{k+1} = Phi x_k + Gamma_u u_k + Gamma_y y_k, computed once with the
matrix exponential; exact for held inputs, and one 3x3 product per step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from auvlog.sim.angles import wrap_angle
from auvlog.sim.control.smc import ackermann_basis
from auvlog.sim.vehicles.params import LinearModel

C = np.array([0.0, 0.0, 1.0])
DEFAULT_OBSERVER_POLES = (-0.9, -1.0, -1.1)
OBSERVER_DESIGNS = ("robust", "poles", "kalman")


def observer_gain(model: LinearModel, poles: tuple[float, ...]) -> np.ndarray:
    """L with eig(A - L C) = poles (a real triple or a conjugate pair and a real pole).

    Ackermann's formula for one output: L = phi(A) O^-1 e3, phi(s) = prod(s - p_i),
    O = [C; C A; C A^2] (observable: rank 3, ``test_open_loop_poles_and_observability``;
    ``auvlog.sim.control.smc.ackermann_basis``, which the SMC gain uses on the dual system).
    The same gain as ``place(A^T, C^T, poles)^T`` without scipy.signal's import time.
    """
    return observer_gains(model, np.asarray([poles], dtype=complex))[0]


def observer_gains(model: LinearModel, poles: np.ndarray) -> np.ndarray:
    """``observer_gain`` for many pole sets at once: poles (n, 3) -> L (n, 3)."""
    basis = ackermann_basis(model.A, C)
    coeffs = np.array([np.real(np.poly(p)) for p in np.atleast_2d(poles)])
    return coeffs @ basis.T


def observer_poles(model: LinearModel, L: np.ndarray) -> np.ndarray:
    """eig(A - L C)."""
    return np.linalg.eigvals(model.A - np.outer(L, C))


def kalman_gain(model: LinearModel, noise: KalmanNoise, dt_s: float) -> np.ndarray:
    """Steady-state Kalman gain L = P C^T R^-1 of the continuous filter (SI model).

    x_dot = A x + B u + w, E[w w^T] = Q delta(t), Q = diag(q_v^2, q_r^2, 0); y = psi + n.
    The heading noise is white per sample (sd ``heading_rad`` every ``dt_s``), i.e. a
    continuous spectral density R = sd^2 dt. P solves the filter Riccati equation
    A P + P A^T - P C^T R^-1 C P + Q = 0.
    """
    from scipy.linalg import solve_continuous_are

    if model.units != "si":
        raise ValueError("the Kalman gain is designed in SI: pass model.to_si()")
    Q = np.diag([noise.sway_accel_mps2**2, noise.yaw_accel_radps2**2, 0.0])
    R = np.array([[noise.heading_rad**2 * dt_s]])
    P = solve_continuous_are(model.A.T, C.reshape(3, 1), Q, R)
    return (P @ C) / R[0, 0]


@dataclass(frozen=True)
class KalmanNoise:
    """Noise model of the ``"kalman"`` design (SI; 1 sigma)."""

    sway_accel_mps2: float = 0.002
    """Process noise intensity on v_dot (m/s^2 per sqrt(Hz)): unmodelled sway forces."""
    yaw_accel_radps2: float = 0.005
    """Process noise intensity on r_dot (rad/s^2 per sqrt(Hz)); 0.005 is about 20 % of
    b2 times 0.4 rad of rudder, the model error of the +/-20 % box."""
    heading_rad: float = 0.5 * np.pi / 180.0
    """Heading measurement noise per sample (rad), as ``sensors.heading_noise_deg``."""


@dataclass(frozen=True)
class ObserverGains:
    """How L is designed: ``design`` one of ``OBSERVER_DESIGNS`` (see the module doc)."""

    #: Design inputs, not live tunables: L is designed from them before the run, so a
    #: ground station's PARAM_SET of one would need a redesign (auvlog.mission.params).
    TUNABLE: ClassVar[bool] = False

    design: str = "robust"
    poles: tuple[float, float, float] = DEFAULT_OBSERVER_POLES
    """Poles of A - L C (rad/s) for ``design = "poles"``."""
    box_percent: float = 20.0
    """Half-width of the box (ARIES' coefficients, another vehicle's A, B entries) the
    ``"robust"`` design must be stable over (%)."""
    kalman: KalmanNoise = KalmanNoise()
    """Noise model of the ``"kalman"`` design."""


class LuenbergerObserver:
    """Discrete (ZOH) form of eq. 3.24 on the SI model; explicit state ``xhat``."""

    def __init__(self, model: LinearModel, L: np.ndarray, dt_s: float, xhat0) -> None:
        if model.units != "si":
            raise ValueError("the observer runs in SI: pass model.to_si()")
        self.model, self.L, self.dt_s = model, np.asarray(L, dtype=float), dt_s
        F = model.A - np.outer(self.L, C)
        G = np.column_stack([model.B, self.L])
        # expm of the augmented matrix gives Phi and the held-input integral in one go.
        M = np.zeros((5, 5))
        M[:3, :3], M[:3, 3:] = F, G
        from scipy.linalg import expm

        E = expm(M * dt_s)
        self._phi, self._gamma = E[:3, :3], E[:3, 3:]
        # the per-step form: the 3 x 3 and 3 x 2 products on plain floats (numpy's call
        # costs more than the 15 products of a step; equal to zoh_update within 1e-12)
        self._rows = tuple(tuple(float(a) for a in (*self._phi[i], *self._gamma[i]))
                           for i in range(3))
        v, r, psi = (float(a) for a in xhat0)
        self._x = (v, r, psi)

    @property
    def xhat(self) -> np.ndarray:
        """The estimate [v (m/s), r (rad/s), psi (rad)] as an array (a copy)."""
        return np.array(self._x)

    def update(self, u: float, y: float) -> None:
        """Advance one step with rudder ``u`` (rad) and measured heading ``y`` (rad) held:
        :func:`zoh_update` of the designed Phi and Gamma, on plain floats.

        The measurement is unwrapped next to the estimate, so the innovation y - psi_hat is
        the short way round; psi_hat is kept wrapped to (-pi, pi].
        """
        v, r, psi_hat = self._x
        y_near = psi_hat + wrap_angle(y - psi_hat)
        (a0, a1, a2, a3, a4), (b0, b1, b2, b3, b4), (c0, c1, c2, c3, c4) = self._rows
        self._x = (a0 * v + a1 * r + a2 * psi_hat + a3 * u + a4 * y_near,
                   b0 * v + b1 * r + b2 * psi_hat + b3 * u + b4 * y_near,
                   wrap_angle(c0 * v + c1 * r + c2 * psi_hat + c3 * u + c4 * y_near))

    def error(self, y: float) -> float:
        """Heading estimation error psi - psi_hat (rad), wrapped (figure 4-12)."""
        return wrap_angle(y - self._x[2])

    @property
    def estimate(self) -> tuple[float, float, float]:
        return self._x


def zoh_update(phi: np.ndarray, gamma: np.ndarray, xhat: np.ndarray, u: float, y: float
               ) -> np.ndarray:
    """One step of the discrete eq. 3.24 in its matrix form, the reference of
    :meth:`LuenbergerObserver.update`: x_{k+1} = Phi x_k + Gamma [u, y_near], y_near the
    measured heading unwrapped next to psi_hat; psi_hat then wrapped to (-pi, pi]."""
    y_near = xhat[2] + wrap_angle(y - xhat[2])
    x = phi @ xhat + gamma @ np.array([u, y_near])
    x[2] = wrap_angle(x[2])
    return x
