"""Luenberger observer driven by heading only (thesis section 3.1.2, eq. 3.19-3.27).

    xhat_dot = A xhat + B u + L (y - C xhat),   y = psi,  C = [0 0 1]      (eq. 3.24)

The appendix gain L = [-10.3271, -98.5824, 0] is exactly 10 K and makes A - L C unstable
(eigenvalues about -0.148, -9.98, +9.87): the Lyapunov argument of eq. 3.35 does not hold
for it (``test_appendix_observer_gain_is_unstable``). The gain used here places the
observer poles faster than the controller's: by default [-0.9, -1.0, -1.1] rad/s, about
3x the slowest closed-loop pole, which in thesis units is L ~= [-44.2, 2.26, 2.74].

Discretisation: the observer runs at the control step with y and u held over the step
(zero-order hold), x_{k+1} = Phi x_k + Gamma_u u_k + Gamma_y y_k, computed once with the
matrix exponential; exact for held inputs, and one 3x3 product per step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.angles import wrap_angle
from sim.params import LinearModel

C = np.array([0.0, 0.0, 1.0])
DEFAULT_OBSERVER_POLES = (-0.9, -1.0, -1.1)


def observer_gain(model: LinearModel, poles: tuple[float, ...]) -> np.ndarray:
    """L with eig(A - L C) = poles, by duality: place(A^T, C^T)^T."""
    from scipy.signal import place_poles  # here: the plant process never designs (start-up)

    res = place_poles(model.A.T, C.reshape(3, 1), np.asarray(poles, dtype=float))
    return np.asarray(res.gain_matrix).ravel()


def observer_poles(model: LinearModel, L: np.ndarray) -> np.ndarray:
    """eig(A - L C)."""
    return np.linalg.eigvals(model.A - np.outer(L, C))


@dataclass(frozen=True)
class ObserverGains:
    """Observer design: poles (rad/s) of A - L C."""

    poles: tuple[float, float, float] = DEFAULT_OBSERVER_POLES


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
        self.xhat = np.array(xhat0, dtype=float)

    def update(self, u: float, y: float) -> None:
        """Advance one step with rudder ``u`` (rad) and measured heading ``y`` (rad) held.

        The measurement is unwrapped next to the estimate, so the innovation y - psi_hat is
        the short way round; psi_hat is kept wrapped to (-pi, pi].
        """
        psi_hat = self.xhat[2]
        y_near = psi_hat + wrap_angle(y - psi_hat)
        x = self._phi @ self.xhat + self._gamma @ np.array([u, y_near])
        x[2] = wrap_angle(x[2])
        self.xhat = x

    def error(self, y: float) -> float:
        """Heading estimation error psi - psi_hat (rad), wrapped (figure 4-12)."""
        return wrap_angle(y - self.xhat[2])

    @property
    def estimate(self) -> tuple[float, float, float]:
        v, r, psi = self.xhat
        return float(v), float(r), float(psi)
