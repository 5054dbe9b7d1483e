"""Waypoint tracking: track geometry, LOS and cross-track SMC, and their switching.

Thesis section 3.2, eq. 3.38-3.50. Frame NED: x north, y east, psi from north towards
east, psi = atan2(dy, dx). Angles wrapped to (-pi, pi].

Departures (``docs/model.md``):

* eq. 3.43/3.44 give the cross-track error through d_p with an inverted atan argument;
  here eps is the signed perpendicular distance to the track line, positive to starboard
  of the direction of travel (the same quantity, with a sign the CTE law needs).
* eq. 3.46 is garbled. The one sign reading of the thesis gains that converges is
  sigma = a1 r + a2 (psi_c - psi), delta = a3 r - a4 eta tanh(sigma / phi).
* eq. 3.50 leaves lambda1, lambda2 open and its switching gain unscaled: see ``CteGains``.
* A pure watch-radius test can orbit a waypoint forever; a waypoint also counts as
  passed when the along-track distance to go S_i (eq. 3.41) becomes <= 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

from auvlog.sim.angles import wrap_angle
from auvlog.sim.control.smc import RudderParts
from auvlog.sim.frozen import frozen_dataclass
from auvlog.sim.waypoints import MIN_LEG_M, Waypoint


@frozen_dataclass
class TrackGeometry:
    """Where the vehicle is relative to the active track segment (eq. 3.38-3.44)."""

    leg_length_m: float
    """L_i (eq. 3.40)."""
    along_to_go_m: float
    """S_i: distance to go along the track to the target waypoint (eq. 3.41)."""
    psi_track_rad: float
    """psi_trk (eq. 3.42)."""
    xte_m: float
    """Signed cross-track error, + to starboard of the track (eq. 3.44, signed)."""
    wp_dist_m: float
    """Distance to the target waypoint (the watch-radius test)."""
    psi_los_rad: float
    """Line-of-sight heading to the target waypoint (LOS command, section 3.2.1.1)."""


def track_geometry(prev: Waypoint, target: Waypoint, x: float, y: float) -> TrackGeometry:
    """Eq. 3.38-3.44 for the segment ``prev`` -> ``target`` and the position (x, y) (m)."""
    dxl, dyl = target.x_m - prev.x_m, target.y_m - prev.y_m
    L = math.hypot(dxl, dyl)
    xt, yt = target.x_m - x, target.y_m - y  # eq. 3.38, 3.39
    if L < MIN_LEG_M:
        # A zero-length leg (eq. 3.41/3.44 divide by L) has no track line: it is passed
        # at once (S_i = 0) and steers by line of sight. Validated missions have none;
        # this keeps a bad one from crashing the controller.
        psi = math.atan2(yt, xt)
        return TrackGeometry(L, 0.0, psi, 0.0, math.hypot(xt, yt), psi)
    psi_t = math.atan2(dyl, dxl)
    return TrackGeometry(
        leg_length_m=L,
        along_to_go_m=(xt * dxl + yt * dyl) / L,
        psi_track_rad=psi_t,
        xte_m=((y - prev.y_m) * dxl - (x - prev.x_m) * dyl) / L,
        wp_dist_m=math.hypot(xt, yt),
        psi_los_rad=math.atan2(yt, xt),
    )


@frozen_dataclass
class LegSwitch:
    """The active leg after :func:`advance_leg`: its target ``index``, its geometry, and
    whether the last waypoint has been reached (``done``)."""

    index: int
    geom: TrackGeometry
    done: bool


def advance_leg(waypoints: list[Waypoint], index: int, x: float, y: float,
                events: list[str]) -> LegSwitch:
    """Leg switching (section 3.2): the target ``waypoints[index]`` counts as reached
    inside its watch radius, or as passed once the along-track distance to go (eq. 3.41)
    is <= 0; then the next leg is taken, as many times as the position warrants. Each
    switch is said in ``events``; after the last waypoint the leg stays the last one."""
    while True:
        target = waypoints[index]
        geom = track_geometry(waypoints[index - 1], target, x, y)
        reached = geom.wp_dist_m <= target.watch_radius_m
        if not (reached or geom.along_to_go_m <= 0.0):
            return LegSwitch(index, geom, False)
        how = "reached" if reached else "passed (along-track)"
        events.append(f"waypoint {index} {how} at {geom.wp_dist_m:.2f} m")
        if index == len(waypoints) - 1:
            events.append("mission complete")
            return LegSwitch(index, geom, True)
        index += 1


@dataclass(frozen=True)
class LosGains:
    """LOS heading SMC (eq. 3.45-3.46), the thesis' experimental gains [13]."""

    a1: float = -0.9499
    """on r in sigma (s)."""
    a2: float = 0.1701
    """on the heading error in sigma."""
    a3: float = -1.543
    """on r in the rudder law (rad per rad/s)."""
    a4: float = 2.5394
    """on the switching term (rad)."""
    eta: float = 2.0
    phi: float = 0.5
    """boundary layer width (in units of sigma)."""

    #: What a change during a run may set (field units; docs/mavlink.md): the one
    #: convergent sign of each gain (NOTES.md), magnitudes within two decades of the
    #: thesis' gains either way; phi >= 0.01 (a divisor). Then ``loopcheck.los_problem``.
    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = {
        "a1": (-100.0, -0.01), "a2": (0.001, 100.0), "a3": (-100.0, 0.0),
        "a4": (0.01, 100.0), "eta": (0.01, 100.0), "phi": (0.01, 100.0)}


def los_rudder(r: float, psi: float, psi_cmd: float, g: LosGains) -> RudderParts:
    """LOS heading SMC: sigma = a1 r + a2 (psi_c - psi); delta = a3 r - a4 eta tanh(sigma/phi).

    The one convergent sign reading of eq. 3.45-3.46 (NOTES.md); its linear region is
    delta ~= 8.11 r + 1.73 (psi - psi_c).
    """
    sigma = g.a1 * r + g.a2 * wrap_angle(psi_cmd - psi)
    return RudderParts(g.a3 * r, -g.a4 * g.eta * math.tanh(sigma / g.phi), sigma)


@dataclass(frozen=True)
class CteGains:
    """Cross-track SMC (eq. 3.48-3.50).

    sigma = eps_ddot + lambda1 eps_dot + lambda2 eps (m/s^2), with eps_dot = u0 sin(psi~)
    and eps_ddot = u0 r cos(psi~). On sigma = 0 the cross-track error obeys
    s^2 + lambda1 s + lambda2 = 0: the defaults put both roots at -0.25 rad/s (critically
    damped, slower than the heading loop so the two do not fight; chosen by a sweep over
    both waypoint missions, docs/model.md). eta (m/s^3) and phi
    (m/s^2) are scaled to the vehicle: at u0 = 1.524 m/s and 0.4 rad of rudder eps_ddot
    reaches about 0.2 m/s^2, so the thesis' eta = 2 (unitless there) would only ever
    saturate the rudder.
    """

    lambda1: float = 0.5
    lambda2: float = 0.0625
    eta: float = 0.05
    phi: float = 0.05
    cos_guard: float = 0.2
    """|cos psi~| below this is clamped: eq. 3.50 divides by cos(psi~)."""

    #: What a change during a run may set (field units; docs/mavlink.md): lambda1 (rad/s)
    #: and lambda2 (rad^2/s^2) > 0 (s^2 + lambda1 s + lambda2 Hurwitz) and at most 10, two
    #: decades above the 0.25 rad/s roots of the defaults; eta, phi > 0 and <= 10 (about
    #: fifty times what 0.4 rad of rudder can give eps_ddot); cos_guard a cosine in
    #: [0.001, 1]. Then ``loopcheck.cte_problem``.
    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = {
        "lambda1": (0.001, 10.0), "lambda2": (1e-6, 10.0), "eta": (1e-4, 10.0),
        "phi": (1e-3, 10.0), "cos_guard": (1e-3, 1.0)}


def cte_rudder(
    r: float,
    psi: float,
    geom: TrackGeometry,
    u0: float,
    gamma1: float,
    gamma2: float,
    g: CteGains,
) -> RudderParts:
    """Eq. 3.50: the rudder that drives sigma to zero, gamma1 = a22, gamma2 = b2 (SI).

    Like the thesis it neglects the sway coupling a21 v in r_dot and the sway term in
    eps_dot; both vanish on a straight track.
    """
    e = wrap_angle(psi - geom.psi_track_rad)  # eq. 3.47
    c, s = math.cos(e), math.sin(e)
    c = math.copysign(max(abs(c), g.cos_guard), c)
    eps_dot = u0 * s
    eps_ddot = u0 * r * c
    sigma = eps_ddot + g.lambda1 * eps_dot + g.lambda2 * geom.xte_m
    k = 1.0 / (u0 * gamma2 * c)
    nominal = k * (-u0 * gamma1 * r * c + u0 * r * r * s - g.lambda1 * u0 * r * c
                   - g.lambda2 * u0 * s)
    switching = -k * g.eta * math.tanh(sigma / g.phi)
    return RudderParts(nominal, switching, sigma)


@dataclass(frozen=True)
class SwitchGains:
    """LOS/CTE switching on the heading error to the track |psi - psi_trk| (rad)."""

    to_los_rad: float = math.radians(40.0)
    """CTE -> LOS when the error exceeds this (the thesis' 40 deg)."""
    to_cte_rad: float = math.radians(40.0)
    """LOS -> CTE when the error falls below this (equal: no hysteresis, as the thesis)."""

    #: Switch angles (rad): 1 to 180 deg, every heading error the guidance can see.
    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = {
        "to_los_rad": (math.radians(1.0), math.pi), "to_cte_rad": (math.radians(1.0), math.pi)}


#: Names of the two laws' commands in ``Command.internals`` (rad), logged every step on
#: /controller/internals by the waypoint controller: the active one applied, the idle
#: one computed on the same state (figs 4-15, 4-18 plot both).
LOS_EFFORT, CTE_EFFORT = "los_rudder_rad", "cte_rudder_rad"

#: Guidance modes (thesis section 3.2), and HEADING for controllers that only hold a
#: heading reference; the names of the /controller/guidance mode enum (auvlog.channels).
HEADING, LOS, CTE, DONE = "HEADING", "LOS", "CTE", "DONE"


@dataclass
class GuidanceStep:
    """What the waypoint controller decided in one step."""

    rudder: RudderParts
    mode: str
    wp_index: int
    geom: TrackGeometry
    psi_cmd_rad: float
    events: list[str] = field(default_factory=list)
    los_rad: float = math.nan
    """The LOS law's total command this step (rad, eq. 3.45-3.46), applied or idle."""
    cte_rad: float = math.nan
    """The CTE law's total command this step (rad, eq. 3.50), applied or idle: both
    efforts every step, as the thesis plots them together (figs 4-15, 4-18)."""


class WaypointGuidance:
    """LOS + CTE waypoint tracking with watch-radius and along-track switching.

    Explicit state: ``index`` of the target waypoint (the segment is index-1 -> index)
    and ``mode``. ``waypoints[0]`` is the start of the first track line.
    """

    def __init__(
        self,
        waypoints: list[Waypoint],
        u0: float,
        gamma1: float,
        gamma2: float,
        los: LosGains = LosGains(),
        cte: CteGains = CteGains(),
        switch: SwitchGains = SwitchGains(),
    ) -> None:
        if len(waypoints) < 2:
            raise ValueError("a waypoint mission needs at least two waypoints")
        self.waypoints = list(waypoints)
        self.u0, self.gamma1, self.gamma2 = u0, gamma1, gamma2
        self.los, self.cte, self.switch = los, cte, switch
        self.index = 1
        self.mode = LOS

    @property
    def done(self) -> bool:
        return self.mode == DONE

    def _advance(self, x: float, y: float, events: list[str]) -> TrackGeometry:
        """Switch to the next segment while the target is reached or passed."""
        leg = advance_leg(self.waypoints, self.index, x, y, events)
        self.index = leg.index
        if leg.done:
            self.mode = DONE
        return leg.geom

    def step(self, x: float, y: float, psi: float, r: float) -> GuidanceStep:
        """One control step from position (m), heading (rad) and yaw rate (rad/s)."""
        events: list[str] = []
        if self.mode == DONE:
            geom = track_geometry(self.waypoints[-2], self.waypoints[-1], x, y)
        else:
            geom = self._advance(x, y, events)
        cte = cte_rudder(r, psi, geom, self.u0, self.gamma1, self.gamma2, self.cte)
        if self.mode == DONE:
            # Mission over: hold the last track heading.
            parts = los_rudder(r, psi, geom.psi_track_rad, self.los)
            return GuidanceStep(parts, DONE, self.index, geom, geom.psi_track_rad, events,
                                parts.total, cte.total)
        err = abs(wrap_angle(psi - geom.psi_track_rad))
        new_mode = self.mode
        if self.mode == CTE and err > self.switch.to_los_rad:
            new_mode = LOS
        elif self.mode == LOS and err < self.switch.to_cte_rad:
            new_mode = CTE
        if new_mode != self.mode:
            events.append(f"mode {self.mode} -> {new_mode}")
            self.mode = new_mode
        # Both laws every step: the active one is applied, the idle one only logged.
        los = los_rudder(r, psi, geom.psi_los_rad, self.los)
        if self.mode == LOS:
            psi_cmd, parts = geom.psi_los_rad, los
        else:
            psi_cmd, parts = geom.psi_track_rad, cte
        return GuidanceStep(parts, self.mode, self.index, geom, psi_cmd, events, los.total,
                            cte.total)

    def step_values(self, x: float, y: float, psi: float, r: float, events: list[str]
                    ) -> tuple[float, float, float, float, float, float, float, float,
                               float, float]:
        """:meth:`step` on plain floats, the per-step form (no geometry or rudder objects):
        (nominal, switching, sigma, psi_cmd, los total, cte total, xte, along-track to go,
        distance to the target, psi_track), with ``self.mode`` and ``self.index`` updated
        and the events appended to ``events``. The same operations in the same order as
        :func:`track_geometry`, :func:`advance_leg`, :func:`cte_rudder` and
        :func:`los_rudder`: the same bits (``tests/test_inprocess_fast.py``)."""
        wps = self.waypoints
        atan2, hypot = math.atan2, math.hypot
        done = self.mode == DONE
        i = len(wps) - 1 if done else self.index
        while True:  # advance_leg, on eq. 3.38-3.44 (track_geometry)
            prev, target = wps[i - 1], wps[i]
            tx, ty = target.x_m, target.y_m
            dxl, dyl = tx - prev.x_m, ty - prev.y_m
            leg = hypot(dxl, dyl)
            xt, yt = tx - x, ty - y
            if leg < MIN_LEG_M:
                psi_trk = psi_los = atan2(yt, xt)
                along, xte, dist = 0.0, 0.0, hypot(xt, yt)
            else:
                psi_trk = atan2(dyl, dxl)
                along = (xt * dxl + yt * dyl) / leg
                xte = ((y - prev.y_m) * dxl - (x - prev.x_m) * dyl) / leg
                dist, psi_los = hypot(xt, yt), atan2(yt, xt)
            if done:
                break
            reached = dist <= target.watch_radius_m
            if not (reached or along <= 0.0):
                break
            how = "reached" if reached else "passed (along-track)"
            events.append(f"waypoint {i} {how} at {dist:.2f} m")
            if i == len(wps) - 1:
                events.append("mission complete")
                self.mode = DONE
                break
            i += 1
        self.index = i
        # cte_rudder (eq. 3.47-3.50)
        g, u0 = self.cte, self.u0
        e = wrap_angle(psi - psi_trk)
        c, s = math.cos(e), math.sin(e)
        c = math.copysign(max(abs(c), g.cos_guard), c)
        eps_dot = u0 * s
        eps_ddot = u0 * r * c
        c_sigma = eps_ddot + g.lambda1 * eps_dot + g.lambda2 * xte
        k = 1.0 / (u0 * self.gamma2 * c)
        c_nom = k * (-u0 * self.gamma1 * r * c + u0 * r * r * s - g.lambda1 * u0 * r * c
                     - g.lambda2 * u0 * s)
        c_sw = -k * g.eta * math.tanh(c_sigma / g.phi)
        lg = self.los
        if done or self.mode == DONE:  # mission over: hold the last track heading
            l_sigma = lg.a1 * r + lg.a2 * wrap_angle(psi_trk - psi)
            l_nom, l_sw = lg.a3 * r, -lg.a4 * lg.eta * math.tanh(l_sigma / lg.phi)
            return (l_nom, l_sw, l_sigma, psi_trk, l_nom + l_sw, c_nom + c_sw, xte, along, dist,
                    psi_trk)
        err = abs(wrap_angle(psi - psi_trk))
        mode = self.mode
        if mode == CTE and err > self.switch.to_los_rad:
            mode = LOS
        elif mode == LOS and err < self.switch.to_cte_rad:
            mode = CTE
        if mode != self.mode:
            events.append(f"mode {self.mode} -> {mode}")
            self.mode = mode
        # los_rudder (eq. 3.45-3.46), both laws every step
        l_sigma = lg.a1 * r + lg.a2 * wrap_angle(psi_los - psi)
        l_nom, l_sw = lg.a3 * r, -lg.a4 * lg.eta * math.tanh(l_sigma / lg.phi)
        if mode == LOS:
            return (l_nom, l_sw, l_sigma, psi_los, l_nom + l_sw, c_nom + c_sw, xte, along, dist,
                    psi_trk)
        return (c_nom, c_sw, c_sigma, psi_trk, l_nom + l_sw, c_nom + c_sw, xte, along, dist,
                psi_trk)
