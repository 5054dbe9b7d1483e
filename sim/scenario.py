"""Scenarios as data: TOML files, parsed with no code execution, validated field by field.

A bad file raises ``ScenarioError`` whose message is one line naming the file, the field
and what is wrong, e.g. ``bad.toml: actuator.rudder_limit_deg: must be > 0 (got -5)``.
Degrees appear only here, at the edge; everything built from a scenario is SI and radians.
The keys are documented in ``docs/scenarios.md``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from auvlog.faults import FaultSpec
from auvlog.tomltable import Table
from sim.autopilot import ControllerConfig
from sim.guidance import CteGains, LosGains, SwitchGains
from sim.model import (
    DEFAULT_RUDDER_LIMIT_RAD,
    DEFAULT_RUDDER_RATE_RADPS,
    Actuator,
    PlantState,
)
from sim.observer import ObserverGains
from sim.params import PERTURBABLE, AriesParams, random_factors
from sim.reference import HeadingProfile
from sim.sensors import SensorNoise
from sim.smc import SmcGains
from sim.waypoints import Waypoint, rounded_polyline


class ScenarioError(ValueError):
    """A scenario that does not parse or validate; the message is one line."""


@dataclass(frozen=True)
class Scenario:
    """A resolved scenario: everything the plant and the controller need (SI, rad)."""

    name: str
    description: str
    source: str
    """Path of the TOML file it came from."""
    raw: dict[str, Any]
    """The TOML content as parsed (for the run manifest)."""
    duration_s: float
    dt_s: float
    params: AriesParams
    """The plant's (possibly perturbed) coefficients."""
    perturbation: dict[str, float]
    """Factor applied to each coefficient by the plant (1.0 if not perturbed)."""
    initial: PlantState
    actuator: Actuator
    current_ne_mps: tuple[float, float]
    noise: SensorNoise
    controller: ControllerConfig
    stop_on_complete: bool = True
    figures: tuple[str, ...] = field(default_factory=tuple)
    mode: str = "lockstep"
    """Default SIL timing ("lockstep" or "realtime"); ``auvlog sil --mode`` overrides it."""
    speed: float = 1.0
    """Default real-time scaling (sim seconds per wall second)."""
    origin: tuple[float, float] | None = None
    """Geodetic origin (lat deg, lon deg) of the local NED frame, if the scenario sets one."""
    faults: dict[str, FaultSpec] = field(default_factory=dict)
    """Link faults by direction ("to_controller", "to_plant"), applied by the sender."""

    def resolved(self) -> dict[str, Any]:
        """The scenario data with random draws and mission files resolved (scenario.json).

        Loading it gives the same scenario with no file or seed needed.
        """
        out = {k: v for k, v in self.raw.items()}
        veh = dict(out.get("vehicle", {}))
        veh["perturb"] = {"factors": dict(self.perturbation)}
        out["vehicle"] = veh
        if self.controller.kind == "waypoint":
            stop = self.raw.get("mission", {}).get("stop_on_complete", True)
            out["mission"] = {
                "waypoints": [[w.x_m, w.y_m, w.watch_radius_m] for w in self.controller.waypoints],
                "stop_on_complete": stop,
            }
        return out

    @property
    def steps(self) -> int:
        return round(self.duration_s / self.dt_s)


# ---------------------------------------------------------------- mission geometry


def _mission(t: Table, file: Path) -> list[Waypoint]:
    """Waypoints from ``waypoints`` rows, ``corners`` + fillet, or a QGC WPL ``file``."""
    ways = [k for k in ("waypoints", "corners", "file") if t.has(k)]
    if len(ways) != 1:
        t.fail(t.where, "give exactly one of waypoints, corners or file")
    if t.has("waypoints"):
        wps = [Waypoint(x, y, r) for x, y, r in t.rows("waypoints", 3)]
    elif t.has("corners"):
        corners = [(x, y) for x, y in t.rows("corners", 2)]
        radius = t.number("fillet_radius_m", positive=True)
        step = t.number("arc_step_deg", 30.0, positive=True)
        watch = t.number("watch_radius_m", positive=True)
        wps = [Waypoint(x, y, watch) for x, y in rounded_polyline(corners, radius, step)]
    else:
        # The QGC WPL 110 reader of the link layer; item 0 is home, the track start.
        from auvlog.mission import MissionError, items_to_waypoints, read_qgc_wpl

        path = Path(t.string("file"))
        if not path.is_absolute():
            path = file.parent / path
        watch = t.number("watch_radius_m", 0.0, nonneg=True)
        try:
            got, _origin = items_to_waypoints(read_qgc_wpl(path), default_radius_m=watch or None)
        except (OSError, ValueError, MissionError) as exc:
            t.fail(f"{t.where}.file", str(exc))
        wps = list(got)
        if wps:
            wps.insert(0, Waypoint(0.0, 0.0, wps[0].watch_radius_m))
    if len(wps) < 2:
        t.fail(t.where, f"needs at least two waypoints (got {len(wps)})")
    for i, w in enumerate(wps):
        if not w.watch_radius_m > 0:
            t.fail(
                f"{t.where}.waypoints[{i}]", f"watch radius must be > 0 (got {w.watch_radius_m})"
            )
    for i in range(1, len(wps)):
        leg = math.hypot(wps[i].x_m - wps[i - 1].x_m, wps[i].y_m - wps[i - 1].y_m)
        if leg < 1e-6:
            t.fail(f"{t.where}.waypoints[{i}]", "zero-length leg (same point as the one before)")
        if wps[i].watch_radius_m >= leg:
            t.fail(
                f"{t.where}.waypoints[{i}]",
                f"watch radius {wps[i].watch_radius_m} m is not smaller than its leg {leg:.3f} m",
            )
    return wps


# ---------------------------------------------------------------- loading


def parse_scenario(
    text: str, file: str | Path, overrides: dict[str, Any] | None = None
) -> Scenario:
    """Parse and validate scenario TOML ``text``; ``file`` names it in errors."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{file}: not valid TOML: {exc}") from None
    return scenario_from_data(_merge(raw, overrides) if overrides else raw, file)


def scenario_from_data(raw: dict[str, Any], file: str | Path) -> Scenario:
    """Validate parsed scenario data (TOML or the run folder's scenario.json)."""
    file = Path(file)
    fname = str(file)
    top = Table(raw, "", fname, ScenarioError)
    name = top.string("name", file.stem)
    description = top.string("description", "")
    figures = tuple(str(f) for f in top.data.get("figures", []))
    top.used.add("figures")
    duration = top.number("duration_s", positive=True)
    dt = top.number("dt_s", 0.01, positive=True)
    if abs(dt * 1000 - round(dt * 1000)) > 1e-9:
        top.fail("dt_s", f"must be a whole number of milliseconds (got {dt})")

    run_t = top.table("run")
    mode = run_t.string("mode", "lockstep", ("lockstep", "realtime"))
    speed = run_t.number("speed", 1.0, positive=True)
    run_t.done()

    origin = None
    if top.has("origin"):
        ot = top.table("origin")
        lat, lon = ot.number("lat_deg"), ot.number("lon_deg")
        if not -90.0 < lat < 90.0:
            ot.fail("origin.lat_deg", f"must be within (-90, 90) (got {lat})")
        if not -180.0 <= lon <= 180.0:
            ot.fail("origin.lon_deg", f"must be within [-180, 180] (got {lon})")
        ot.done()
        origin = (lat, lon)

    faults: dict[str, FaultSpec] = {}
    lt = top.table("link")
    for direction in ("to_controller", "to_plant"):
        if lt.has(direction):
            sub = lt.table(direction)
            try:
                faults[direction] = FaultSpec.from_mapping(sub.data, sub.where)
            except ValueError as exc:
                raise ScenarioError(f"{fname}: {exc}") from None
    lt.done()

    veh = top.table("vehicle")
    ini = veh.table("initial")
    initial = PlantState(
        v=ini.number("v_mps", 0.0),
        r=math.radians(ini.number("r_deg_s", 0.0)),
        psi=math.radians(ini.number("psi_deg", 0.0)),
        x=ini.number("x_m", 0.0),
        y=ini.number("y_m", 0.0),
    )
    ini.done()
    pert = veh.table("perturb")
    factors = {k: 1.0 for k in PERTURBABLE}
    if pert.has("all"):
        f_all = pert.number("all", positive=True)
        factors = {k: f_all for k in PERTURBABLE}
    if pert.has("percent"):
        pct = pert.number("percent", nonneg=True)
        rng = np.random.default_rng(pert.integer("seed", 0))
        factors.update(random_factors(rng, pct))
    ft = pert.table("factors")
    for k in list(ft.data):
        if k not in PERTURBABLE:
            ft.fail(ft.name(k), f"unknown coefficient (known: {', '.join(PERTURBABLE)})")
        factors[k] = ft.number(k, positive=True)
    ft.done()
    pert.done()
    veh.done()
    params = AriesParams().scaled(factors)

    act = top.table("actuator")
    if act.boolean("saturation", True):
        lim_deg = act.optional_number(
            "rudder_limit_deg", math.degrees(DEFAULT_RUDDER_LIMIT_RAD), positive=True
        )
        rate_deg = act.optional_number(
            "rudder_rate_deg_s", math.degrees(DEFAULT_RUDDER_RATE_RADPS), positive=True
        )
        actuator = Actuator(
            None if lim_deg is None else math.radians(lim_deg),
            None if rate_deg is None else math.radians(rate_deg),
        )
    else:
        actuator = Actuator(None, None)
        act.used.update({"rudder_limit_deg", "rudder_rate_deg_s"})
    act.done()

    env = top.table("environment")
    current = (env.number("current_north_mps", 0.0), env.number("current_east_mps", 0.0))
    env.done()

    sen = top.table("sensors")
    noise = SensorNoise(
        heading_rad=math.radians(sen.number("heading_noise_deg", 0.0, nonneg=True)),
        yaw_rate_radps=math.radians(sen.number("yaw_rate_noise_deg_s", 0.0, nonneg=True)),
        position_m=sen.number("position_noise_m", 0.0, nonneg=True),
        seed=sen.integer("seed", 0),
    )
    sen.done()

    ctl = top.table("controller")
    kind = ctl.string("type", choices=("smc", "observer_smc", "waypoint"))
    smc = SmcGains(
        poles=tuple(ctl.numbers("poles", 3)) if ctl.has("poles") else SmcGains().poles,
        eta=ctl.number("eta", SmcGains().eta, positive=True),
        eps=ctl.number("eps", SmcGains().eps, positive=True),
    )
    obs_poles = tuple(ctl.numbers("observer_poles", 3)) if ctl.has("observer_poles") else None
    if obs_poles and any(p >= 0 for p in obs_poles):
        ctl.fail("controller.observer_poles", f"must all be < 0 (got {list(obs_poles)})")
    obs_init = None
    if ctl.has("observer_initial"):
        oi = ctl.table("observer_initial")
        obs_init = (
            oi.number("v_mps", 0.0),
            math.radians(oi.number("r_deg_s", 0.0)),
            math.radians(oi.number("psi_deg", 0.0)),
        )
        oi.done()
    estimator = ctl.string("estimator", "measured", ("measured", "observer"))
    los_t = ctl.table("los")
    los = LosGains(
        **{
            k: los_t.number(k, getattr(LosGains(), k))
            for k in ("a1", "a2", "a3", "a4", "eta", "phi")
        }
    )
    los_t.done()
    cte_t = ctl.table("cte")
    cte = CteGains(
        lambda1=cte_t.number("lambda1", CteGains().lambda1, positive=True),
        lambda2=cte_t.number("lambda2", CteGains().lambda2, positive=True),
        eta=cte_t.number("eta", CteGains().eta, positive=True),
        phi=cte_t.number("phi", CteGains().phi, positive=True),
        cos_guard=cte_t.number("cos_guard", CteGains().cos_guard, positive=True),
    )
    cte_t.done()
    sw = SwitchGains(
        to_los_rad=math.radians(ctl.number("los_above_deg", 40.0, positive=True)),
        to_cte_rad=math.radians(
            ctl.number("cte_below_deg", ctl.data.get("los_above_deg", 40.0), positive=True)
        ),
    )
    ctl.done()

    reference = HeadingProfile((0.0,), (0.0,))
    waypoints: tuple[Waypoint, ...] = ()
    if kind == "waypoint":
        if not top.has("mission"):
            top.fail("mission", 'is required for controller.type = "waypoint"')
        mt = top.table("mission")
        waypoints = tuple(_mission(mt, file))
        mt.boolean("stop_on_complete", True)
        mt.done()
        stop = bool(mt.data.get("stop_on_complete", True))
    else:
        if not top.has("reference"):
            top.fail("reference", f'is required for controller.type = "{kind}"')
        rt = top.table("reference")
        pts = rt.rows("heading", 2)
        try:
            reference = HeadingProfile(
                tuple(p[0] for p in pts), tuple(math.radians(p[1]) for p in pts)
            )
        except ValueError as exc:
            rt.fail("reference.heading", str(exc))
        rt.done()
        stop = False
    top.done()

    ctl_cfg = ControllerConfig(
        kind=kind,
        dt_s=dt,
        smc=smc,
        observer=ObserverGains(obs_poles) if obs_poles else ObserverGains(),
        observer_initial=obs_init,
        estimator=estimator,
        reference=reference,
        waypoints=waypoints,
        los=los,
        cte=cte,
        switch=sw,
        actuator=actuator,
        rudder_norm_rad=actuator.limit_rad or DEFAULT_RUDDER_LIMIT_RAD,
    )
    return Scenario(
        name=name,
        description=description,
        source=fname,
        raw=raw,
        duration_s=duration,
        dt_s=dt,
        params=params,
        perturbation=factors,
        initial=initial,
        actuator=actuator,
        current_ne_mps=current,
        noise=noise,
        controller=ctl_cfg,
        stop_on_complete=stop,
        figures=figures, mode=mode, speed=speed, origin=origin, faults=faults,
    )


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def builtin_dir() -> Path:
    return Path(str(resources.files("sim") / "scenarios"))


def builtin_scenarios() -> dict[str, Path]:
    """Name -> path of the scenarios shipped with the package."""
    return {p.stem: p for p in sorted(builtin_dir().glob("*.toml"))}


def load_scenario(name_or_path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """A built-in scenario by name, or a TOML file by path."""
    p = Path(name_or_path)
    if not p.exists():
        known = builtin_scenarios()
        if str(name_or_path) in known:
            p = known[str(name_or_path)]
        else:
            raise ScenarioError(
                f"{name_or_path}: no such scenario file or built-in name (see `auvlog scenarios`)"
            )
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{p}: cannot read: {exc}") from None
    return parse_scenario(text, p, overrides)
