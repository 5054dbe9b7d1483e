"""State-feedback sliding mode heading control (thesis section 3.1.1, eq. 3.1-3.18).

Design: K places the closed-loop poles (eq. 3.9, appendix P = [0, -0.3, -0.5]); S is the
eigenvector of (A - BK)^T for its null eigenvalue (eq. 3.16), so S^T (A - BK) = 0 and the
sliding variable obeys sigma_dot = -eta^2 tanh(sigma / eps) exactly on the nominal model.

Law (eq. 3.7/3.17 with the reference derivative term):

    sigma = S^T (x - x_d)
    delta = -K x + (S^T B)^-1 [S^T xd_dot - eta^2 tanh(sigma / eps)]

with x_d = [0, psi_d_dot, psi_d] and xd_dot = [0, 0, psi_d_dot]. The heading component of
x - x_d is wrapped to (-pi, pi] so a command across +/-180 deg turns the short way.

Departures: eq. 3.22/3.28 print "+ (S^T B)^-1 eta^2 tanh" (with "+" sigma diverges; the
test ``test_plus_sign_of_eq_3_22_diverges`` shows it). The gain on tanh is eta^2 with the
appendix eta = 2 (so 4); the thesis uses eta and eta^2 interchangeably.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from auvlog.sim.angles import wrap_angle
from auvlog.sim.frozen import frozen_dataclass
from auvlog.sim.vehicles.params import FT_TO_M, LinearModel

APPENDIX_POLES = (0.0, -0.3, -0.5)


@dataclass(frozen=True)
class SmcGains:
    """Tuning of the heading SMC: closed-loop poles (rad/s), eta (gain eta^2), eps (rad)."""

    poles: tuple[float, float, float] = APPENDIX_POLES
    eta: float = 2.0
    eps: float = 1.0

    #: What a change during a run may set (docs/mavlink.md): eta > 0 (its square is the
    #: reaching gain, eq. 3.17) up to 20, where eta^2 / |S^T B| of the thesis design is
    #: hundreds of rad of rudder; eps (rad, the boundary layer, a divisor) 0.001 to 10.
    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = {
        "eta": (0.01, 20.0), "eps": (0.001, 10.0)}


@dataclass(frozen=True, eq=False)
class SmcDesign:
    """K, S and S^T B of one model (in that model's units)."""

    model: LinearModel
    gains: SmcGains
    K: np.ndarray
    S: np.ndarray

    @property
    def StB(self) -> float:
        """S^T B (rad/s per rad of rudder, through sigma)."""
        return float(self.S @ self.model.B)

    @property
    def K_eq(self) -> np.ndarray:
        """The law of eq. 3.17 linearised on its boundary layer (tanh(x) ~ x), regulating
        (x_d = 0): delta = -K_eq x, K_eq = K + eta^2 / (eps S^T B) S^T."""
        g = self.gains
        return self.K + (g.eta**2 / g.eps) / self.StB * self.S

    def closed_loop_poles(self) -> np.ndarray:
        """eig(A - B K)."""
        return np.linalg.eigvals(self.model.A - np.outer(self.model.B, self.K))

    def to_si(self) -> SmcDesign:
        """The same control law acting on an SI state.

        With x_thesis = T^-1 x_si, T = diag(0.3048, 1, 1): K_si = K T^-1 and S_si = T^-1 S,
        so sigma and delta are the same numbers for the same physical state.
        """
        if self.model.units == "si":
            return self
        Tinv = np.array([1.0 / FT_TO_M, 1.0, 1.0])
        return SmcDesign(self.model.to_si(), self.gains, self.K * Tinv, self.S * Tinv)


def ackermann_basis(A: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The terms of Ackermann's formula for a single output row ``c``: the columns
    A^n q, ..., A q, q with q = O^-1 e_n, O = [c; c A; ...; c A^(n-1)], so that the gain
    with eig(A - L c) = poles is L = basis @ phi, phi = the coefficients of prod(s - p_i)
    (``np.poly``, highest power first).

    The observer gain (eq. 3.24) is this on (A, C); the state-feedback gain of one input
    (eq. 3.9) is it on the dual system (A^T, B^T), transposed. Many pole sets at once:
    ``coeffs @ basis.T``."""
    n = A.shape[0]
    rows, r = [c], c
    for _ in range(n - 1):
        r = r @ A
        rows.append(r)
    q = np.linalg.solve(np.vstack(rows), np.eye(n)[-1])
    cols, P = [q], None
    for _ in range(n):
        P = A if P is None else P @ A
        cols.append(P @ q)
    return np.column_stack(cols[::-1])


def place_gain(model: LinearModel, poles: tuple[float, ...]) -> np.ndarray:
    """State-feedback gain K with eig(A - B K) = poles (eq. 3.9).

    Ackermann's formula for the single rudder input, K = e3^T W^-1 phi(A) with the
    controllability matrix W = [B, A B, A^2 B], which is the observer's formula on the dual
    system (:func:`ackermann_basis` of (A^T, B^T)). W is regular (rank 3,
    ``test_open_loop_poles_and_observability``; condition number 16 for the ARIES model).
    For one input the placing gain is unique, so this is the gain of
    ``scipy.signal.place_poles`` (within 1e-12 relative, ``tests/test_smc.py``) without
    that module's import, which costs a fresh controller process and the launcher about
    1.5 s each on these machines (scipy 1.17)."""
    A = np.asarray(model.A, dtype=float)
    B = np.asarray(model.B, dtype=float).reshape(-1)
    coeffs = np.real(np.poly(np.asarray(poles, dtype=complex)))
    return ackermann_basis(A.T, B) @ coeffs


def sliding_surface(model: LinearModel, K: np.ndarray) -> np.ndarray:
    """S: the eigenvector of (A - BK)^T for its eigenvalue nearest zero (eq. 3.16).

    Normalised to unit length with S3 > 0 (the sign the appendix prints).
    """
    M = (model.A - np.outer(model.B, K)).T
    w, V = np.linalg.eig(M)
    S = np.real(V[:, int(np.argmin(np.abs(w)))])
    S = S / np.linalg.norm(S)
    return -S if S[2] < 0 else S


def design_smc(model: LinearModel, gains: SmcGains = SmcGains()) -> SmcDesign:
    """Pole placement and sliding surface for ``model`` (section 3.1.1)."""
    K = place_gain(model, gains.poles)
    return SmcDesign(model=model, gains=gains, K=K, S=sliding_surface(model, K))


@frozen_dataclass
class RudderParts:
    """One control step of any of the sliding mode laws: the rudder (rad) split as figures
    4-3/4-5/4-7 plot it, and the sliding variable.

    For the heading SMC nominal = -K x and switching = (S^T B)^-1 [S^T xd_dot -
    eta^2 tanh(sigma/eps)]; for LOS and CTE (auvlog.sim.control.guidance) their linear and tanh
    parts.
    """

    nominal: float
    """Linear ("nominal", equivalent-control) part (rad)."""
    switching: float
    """Reference and nonlinear switching part (rad)."""
    sigma: float

    @property
    def total(self) -> float:
        return self.nominal + self.switching


class HeadingSmc:
    """Heading SMC law of eq. 3.17 acting on a full state estimate x = [v, r, psi] (SI).

    Stateless apart from the design: the same object serves the state-feedback controller
    (x measured) and the observer-based one (x observed, eq. 3.22/3.28).
    """

    def __init__(self, design: SmcDesign) -> None:
        d = design.to_si()
        self.design = d
        # Scalars: called once per control step, so keep numpy out of the hot path.
        self._k = tuple(float(k) for k in d.K)
        self._s = tuple(float(s) for s in d.S)
        self._inv_stb = 1.0 / d.StB
        self._eta2 = d.gains.eta**2
        self._eps = d.gains.eps

    def __call__(self, v: float, r: float, psi: float, psi_d: float, psi_d_dot: float = 0.0
                 ) -> RudderParts:
        """Eq. 3.17 at x = [v, r, psi] (SI) on the reference psi_d, psi_d_dot: the rudder
        parts (:meth:`parts` as a :class:`RudderParts`)."""
        return RudderParts(*self.parts(v, r, psi, psi_d, psi_d_dot))

    def parts(self, v: float, r: float, psi: float, psi_d: float, psi_d_dot: float = 0.0
              ) -> tuple[float, float, float]:
        """(nominal, switching, sigma) of eq. 3.17 on plain floats, the per-step form of
        :func:`smc_rudder` (equal within 1e-12, ``tests/test_inprocess_fast.py``)."""
        k1, k2, k3 = self._k
        s1, s2, s3 = self._s
        e_psi = wrap_angle(psi - psi_d)
        sigma = s1 * v + s2 * (r - psi_d_dot) + s3 * e_psi
        nominal = -(k1 * v + k2 * r + k3 * e_psi)
        switching = self._inv_stb * (s3 * psi_d_dot - self._eta2 * math.tanh(sigma / self._eps))
        return nominal, switching, sigma


def smc_rudder(design: SmcDesign, x: np.ndarray, psi_d: float, psi_d_dot: float = 0.0
               ) -> RudderParts:
    """Eq. 3.7/3.17 in its matrix form, the reference of :class:`HeadingSmc` (numpy; not
    for every step): with x_d = [0, psi_d_dot, psi_d], xd_dot = [0, 0, psi_d_dot] and the
    heading error wrapped, e = x - x_d (e_3 in (-pi, pi]),

        sigma = S^T e,   nominal = -K [v, r, e_3],
        switching = (S^T B)^-1 [S^T xd_dot - eta^2 tanh(sigma / eps)]

    (the nominal part acts on the wrapped heading error, so that a reference across
    +/-180 deg is steered to the short way; on the SI form of ``design``)."""
    d = design.to_si()
    v, r, psi = (float(a) for a in x)
    e = np.array([v, r - psi_d_dot, wrap_angle(psi - psi_d)])
    xd_dot = np.array([0.0, 0.0, psi_d_dot])
    sigma = float(d.S @ e)
    nominal = float(-(d.K @ np.array([v, r, e[2]])))
    switching = (float(d.S @ xd_dot) - d.gains.eta**2 * math.tanh(sigma / d.gains.eps)) / d.StB
    return RudderParts(nominal, switching, sigma)
