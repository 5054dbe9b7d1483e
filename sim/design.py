"""The design report: what an engineer checks before running anything.

``design_report`` returns plain data (documented keys, see ``docs/model.md``), printed
by ``auvlog design`` as text or JSON. With a perturbation, the plant matrices are the
perturbed ones while K, S and L stay the nominal design, and the closed-loop poles are
those of the nominal controller on the perturbed plant: what robustness means here.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from sim.guidance import CteGains, LosGains, SwitchGains
from sim.observer import ObserverGains, observer_gain, observer_poles
from sim.params import APPENDIX_L, AriesParams
from sim.smc import SmcGains, design_smc


def _c(z: np.ndarray) -> list[list[float]]:
    """Complex poles as [re, im] pairs, sorted by real part."""
    return [[float(p.real), float(p.imag)] for p in sorted(z, key=lambda p: (p.real, p.imag))]


def design_report(
    factors: Mapping[str, float] | None = None,
    smc: SmcGains = SmcGains(),
    obs: ObserverGains = ObserverGains(),
    los: LosGains = LosGains(),
    cte: CteGains = CteGains(),
    switch: SwitchGains = SwitchGains(),
) -> dict:
    """A, B, poles, K, S, S^T B, L, observer poles, guidance gains; thesis units and SI."""
    nominal = AriesParams()
    plant = nominal.scaled(factors or {})
    m_nom, m_plant = nominal.linear_model(), plant.linear_model()
    d = design_smc(m_nom, smc)
    d_si = d.to_si()
    L_si = observer_gain(m_nom.to_si(), obs.poles)
    L_th = L_si / np.array([0.3048, 1.0, 1.0])
    acl = m_plant.A - np.outer(m_plant.B, d.K)
    return {
        "units": {"thesis": "v ft/s, r rad/s, psi rad, u0 ft/s", "si": "v m/s, r rad/s, psi rad"},
        "perturbation": dict(factors or {}),
        "params": dataclasses.asdict(plant),
        "A_thesis": m_plant.A.tolist(),
        "B_thesis": m_plant.B.tolist(),
        "A_si": m_plant.to_si().A.tolist(),
        "B_si": m_plant.to_si().B.tolist(),
        "u0_mps": plant.u0_mps,
        "open_loop_poles": _c(m_plant.eigenvalues()),
        "smc": {
            "desired_poles": list(smc.poles),
            "K_thesis": d.K.tolist(),
            "S_thesis": d.S.tolist(),
            "StB_thesis": d.StB,
            "K_si": d_si.K.tolist(),
            "S_si": d_si.S.tolist(),
            "StB_si": d_si.StB,
            "eta": smc.eta,
            "eps": smc.eps,
            "switching_gain_rad": -smc.eta**2 / d.StB,
            "closed_loop_poles": _c(np.linalg.eigvals(acl)),
        },
        "observer": {
            "desired_poles": list(obs.poles),
            "L_si": L_si.tolist(),
            "L_thesis": L_th.tolist(),
            "poles": _c(observer_poles(m_plant.to_si(), L_si)),
            "appendix_L_thesis": APPENDIX_L.tolist(),
            "appendix_L_poles": _c(observer_poles(m_plant, APPENDIX_L)),
        },
        "los": dataclasses.asdict(los),
        "cte": dataclasses.asdict(cte),
        "switch_deg": {"to_los": float(np.degrees(switch.to_los_rad)),
                       "to_cte": float(np.degrees(switch.to_cte_rad))},
    }


def format_report(rep: dict) -> str:
    """The report as aligned text."""
    np.set_printoptions(precision=5, suppress=True)

    def m(x) -> str:
        return np.array2string(np.asarray(x), precision=5, suppress_small=True)

    def poles(ps) -> str:
        return ", ".join(f"{re:.4f}{im:+.4f}j" if abs(im) > 1e-12 else f"{re:.4f}" for re, im in ps)

    s, o = rep["smc"], rep["observer"]
    lines = [
        "ARIES steering plane, x = [v, r, psi], u = rudder (rad)",
        f"perturbation factors: {rep['perturbation'] or 'none (nominal)'}",
        f"u0 = {rep['params']['u0_ftps']} ft/s = {rep['u0_mps']:.4f} m/s",
        "A (thesis units, v in ft/s):", m(rep["A_thesis"]),
        "B (thesis units):", m(rep["B_thesis"]),
        "A (SI, v in m/s):", m(rep["A_si"]),
        "B (SI):", m(rep["B_si"]),
        f"open-loop poles (rad/s): {poles(rep['open_loop_poles'])}",
        f"SMC desired poles: {s['desired_poles']}",
        f"K (thesis) = {m(s['K_thesis'])}   K (SI) = {m(s['K_si'])}",
        f"S (thesis) = {m(s['S_thesis'])}   S (SI) = {m(s['S_si'])}",
        f"S^T B (thesis) = {s['StB_thesis']:.5f}; eta = {s['eta']}, eps = {s['eps']}; "
        f"switching gain -(S^T B)^-1 eta^2 = {s['switching_gain_rad']:.2f} rad",
        f"closed-loop poles (nominal K on this plant): {poles(s['closed_loop_poles'])}",
        f"observer desired poles: {o['desired_poles']}",
        f"L (SI) = {m(o['L_si'])}   L (thesis) = {m(o['L_thesis'])}",
        f"observer poles on this plant: {poles(o['poles'])}",
        f"appendix L = {m(o['appendix_L_thesis'])} -> poles {poles(o['appendix_L_poles'])}"
        " (unstable: not used)",
        f"LOS gains: {rep['los']}",
        f"CTE gains: {rep['cte']}",
        f"LOS/CTE switch (deg): {rep['switch_deg']}",
    ]
    return "\n".join(lines)
