"""Monte Carlo campaigns: many SIL runs (or in-process runs) of varied scenarios.

A campaign spec is TOML data (``docs/campaigns.md``): base scenarios, one ``[[case]]`` per
controller to compare, what varies (coefficient perturbation, sensor noise, ocean current,
link faults, initial state), the number of runs, a seed, pass/fail limits and a keep
policy. ``load_spec`` validates it (a bad spec raises ``SpecError`` whose message is one
line naming the file and the field), ``generate`` turns it into ``RunTask`` objects (one
per run, drawn from a generator seeded by (seed, case, run), so a run is the same whatever
order or machine it runs on), and ``run_campaign`` executes them:

* locally on a ``concurrent.futures.ProcessPoolExecutor`` (each worker starts its SIL
  pairs on its own ephemeral loopback ports), or
* on a Dask distributed scheduler (``dask_address``, ``distributed.Client(address)``),

writing each run's result row atomically as ``rows/<run_id>.json`` as soon as it is back
(so ``resume=True`` skips finished runs and an interrupted campaign loses at most the runs
in flight), pruning run folders per the keep policy, and assembling ``results.parquet``
(and ``results.csv``) at the end.

Layout of a campaign folder: ``spec.toml`` (copy of the spec), ``campaign.json`` (spec hash,
mode, counts, wall time), ``rows/`` (one JSON row per finished run), ``runs/<run_id>/``
(kept SIL run folders), ``results.parquet``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
import threading
import time
import tomllib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sim.params import PERTURBABLE

__all__ = [
    "CampaignResult",
    "CampaignSpec",
    "CaseSpec",
    "Dist",
    "KeepPolicy",
    "RunTask",
    "SpecError",
    "assemble_table",
    "execute",
    "frame_inputs",
    "generate",
    "load_spec",
    "parse_spec",
    "run_campaign",
]

ROWS = "rows"
RUNS = "runs"
SPEC_COPY = "spec.toml"
META = "campaign.json"
TABLE = "results.parquet"
TABLE_CSV = "results.csv"

#: Fault keys a campaign may vary (auvlog.faults.FaultSpec, minus its seed).
FAULT_KEYS = ("loss", "burst_rate_hz", "burst_s", "delay_s", "jitter_s", "duplicate",
              "reorder", "corrupt")
PROBABILITY_KEYS = ("loss", "duplicate", "reorder", "corrupt")
#: Scalar inputs of ``[vary]``: key -> (unit, meaning).
SCALAR_INPUTS: dict[str, tuple[str, str]] = {
    "heading_noise_deg": ("deg", "white heading noise (1 sigma)"),
    "yaw_rate_noise_deg_s": ("deg/s", "white yaw-rate noise (1 sigma)"),
    "position_noise_m": ("m", "white position noise (1 sigma)"),
    "current_speed_mps": ("m/s", "ocean current speed"),
    "current_dir_deg": ("deg", "direction the current flows towards, from north to east"),
    "psi0_deg": ("deg", "initial heading"),
    "x0_m": ("m", "initial north offset"),
    "y0_m": ("m", "initial east offset"),
}
NONNEG_INPUTS = ("heading_noise_deg", "yaw_rate_noise_deg_s", "position_noise_m",
                 "current_speed_mps")
#: Metrics that only a SIL run has (link counters, wall-clock rates): not compared with
#: the in-process metrics.
SIL_ONLY_PREFIXES = ("link_", "latency_", "sim_steps_per_s", "realtime_factor")


class SpecError(ValueError):
    """A campaign spec that does not parse or validate; the message is one line."""


# --------------------------------------------------------------------------------------
# the spec


@dataclass(frozen=True)
class Dist:
    """A distribution of one scalar: ``const``, ``uniform`` [lo, hi], ``normal``
    [mean, sd] or ``choice`` [values...] (units of the quantity it draws)."""

    kind: str
    args: tuple[float, ...]

    def draw(self, rng: np.random.Generator) -> float:
        """One value (the generator advances by one draw whatever the kind)."""
        u = float(rng.random())
        if self.kind == "const":
            return self.args[0]
        if self.kind == "uniform":
            lo, hi = self.args
            return lo + (hi - lo) * u
        if self.kind == "choice":
            return self.args[min(int(u * len(self.args)), len(self.args) - 1)]
        mean, sd = self.args
        from statistics import NormalDist

        return mean + sd * NormalDist().inv_cdf(min(max(u, 1e-12), 1 - 1e-12))

    def bounds(self) -> tuple[float, float]:
        """Smallest and largest value it can draw (normal: +/- 6 sd)."""
        if self.kind == "normal":
            return self.args[0] - 6 * self.args[1], self.args[0] + 6 * self.args[1]
        return min(self.args), max(self.args)


@dataclass(frozen=True)
class Perturb:
    """Perturbation of the plant's coefficients: each factor is 1 + x with x uniform in
    +/- percent/100, or normal with sd percent/100 clipped to +/- 3 sd."""

    distribution: str = "uniform"
    percent: dict[str, float] = field(default_factory=dict)
    """Coefficient name -> percent (%)."""

    def draw(self, rng: np.random.Generator) -> dict[str, float]:
        from statistics import NormalDist

        out = {}
        for name in PERTURBABLE:  # fixed order: one draw per coefficient
            u = float(rng.random())
            if name not in self.percent:
                continue
            p = self.percent[name] / 100.0
            if self.distribution == "uniform":
                out[name] = 1.0 + p * (2.0 * u - 1.0)
            else:
                z = NormalDist().inv_cdf(min(max(u, 1e-12), 1 - 1e-12))
                out[name] = 1.0 + p * min(max(z, -3.0), 3.0)
        return out


@dataclass(frozen=True)
class KeepPolicy:
    """Which SIL run folders survive: the ``worst`` runs of each case by ``by`` (higher is
    worse unless ``worst_is = "min"``; NaN counts as worst) and, with ``failed``, the runs
    that failed a limit or errored (at most ``max_failed`` per case, worst first). With
    ``--in-process`` there are no folders: when ``sil_rerun`` is set the kept runs are run
    again as real SIL pairs at the end (their folders replayable, their metrics compared)."""

    worst: int = 3
    by: str = ""
    worst_is: str = "max"
    failed: bool = True
    max_failed: int = 20
    sil_rerun: bool = True


@dataclass(frozen=True)
class CaseSpec:
    """One controller (or configuration) to compare."""

    name: str
    scenario: str
    """Built-in scenario name or path of a scenario TOML."""
    overrides: dict[str, Any]
    """Scenario data merged into the base scenario (after the spec's [defaults])."""
    runs: int
    limits: tuple[str, ...]
    keep_by: str


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign spec (``docs/campaigns.md``)."""

    name: str
    description: str
    source: str
    text: str
    """The spec file's text (copied into the campaign folder)."""
    seed: int
    cases: tuple[CaseSpec, ...]
    perturb: Perturb | None
    scalars: dict[str, Dist]
    faults: dict[str, dict[str, Dist]]
    """Direction ("to_controller", "to_plant") -> fault key -> distribution."""
    keep: KeepPolicy

    @property
    def total_runs(self) -> int:
        return sum(c.runs for c in self.cases)

    @property
    def digest(self) -> str:
        """sha256 of the spec text: a resumed campaign must use the same spec."""
        return hashlib.sha256(self.text.encode()).hexdigest()


class _T:
    """A table being read: typed getters that name the field on error."""

    def __init__(self, data: Any, where: str, file: str) -> None:
        self.file, self.where = file, where
        if not isinstance(data, dict):
            self.fail(where or "(top level)", f"must be a table (got {type(data).__name__})")
        self.data: dict[str, Any] = data
        self.used: set[str] = set()

    def name(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def fail(self, name: str, msg: str) -> None:
        raise SpecError(f"{self.file}: {name}: {msg}")

    def table(self, key: str) -> _T:
        self.used.add(key)
        return _T(self.data.get(key, {}), self.name(key), self.file)

    def get(self, key: str, default: Any = None) -> Any:
        self.used.add(key)
        return self.data.get(key, default)

    def integer(self, key: str, default: int, minimum: int | None = None) -> int:
        v = self.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(self.name(key), f"must be an integer (got {v!r})")
        if minimum is not None and v < minimum:
            self.fail(self.name(key), f"must be >= {minimum} (got {v!r})")
        return int(v)

    def number(self, key: str, default: float, nonneg: bool = False) -> float:
        v = self.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            self.fail(self.name(key), f"must be a finite number (got {v!r})")
        if nonneg and v < 0:
            self.fail(self.name(key), f"must be >= 0 (got {v!r})")
        return float(v)

    def string(self, key: str, default: str | None = None,
               choices: tuple[str, ...] | None = None) -> str:
        v = self.get(key, default)
        if v is None:
            self.fail(self.name(key), "is required")
        if not isinstance(v, str):
            self.fail(self.name(key), f"must be a string (got {v!r})")
        if choices and v not in choices:
            self.fail(self.name(key), f"must be one of {', '.join(choices)} (got {v!r})")
        return v

    def boolean(self, key: str, default: bool) -> bool:
        v = self.get(key, default)
        if not isinstance(v, bool):
            self.fail(self.name(key), f"must be true or false (got {v!r})")
        return v

    def strings(self, key: str) -> list[str]:
        v = self.get(key, [])
        if not isinstance(v, list) or not all(isinstance(s, str) for s in v):
            self.fail(self.name(key), f"must be a list of strings (got {v!r})")
        return list(v)

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            self.fail(self.name(unknown[0]), "unknown key")


def _dist(t: _T, key: str, nonneg: bool = False, prob: bool = False) -> Dist:
    """``number`` | ``{uniform = [lo, hi]}`` | ``{normal = [mean, sd]}`` |
    ``{choice = [v, ...]}``."""
    v = t.get(key)
    name = t.name(key)

    def finite(x: Any) -> bool:
        return not isinstance(x, bool) and isinstance(x, int | float) and math.isfinite(x)

    if finite(v):
        d = Dist("const", (float(v),))
    elif isinstance(v, dict) and len(v) == 1:
        (kind, args), = v.items()
        if kind not in ("uniform", "normal", "choice"):
            t.fail(name, f"unknown distribution {kind!r} (uniform, normal or choice)")
        if not isinstance(args, list) or not args or not all(finite(a) for a in args):
            t.fail(f"{name}.{kind}", f"must be a list of finite numbers (got {args!r})")
        if kind in ("uniform", "normal") and len(args) != 2:
            t.fail(f"{name}.{kind}", f"must be 2 numbers (got {args!r})")
        if kind == "uniform" and args[0] > args[1]:
            t.fail(f"{name}.uniform", f"lower bound above upper bound (got {args!r})")
        if kind == "normal" and args[1] < 0:
            t.fail(f"{name}.normal", f"sd must be >= 0 (got {args[1]!r})")
        d = Dist(kind, tuple(float(a) for a in args))
    else:
        t.fail(name, "must be a number or one of {uniform = [lo, hi]}, {normal = [mean, sd]},"
                     f" {{choice = [v, ...]}} (got {v!r})")
    lo, hi = d.bounds()
    if d.kind == "normal" and (nonneg or prob):
        t.fail(name, "must not be normal (it can draw negative values); use uniform or choice")
    if nonneg and lo < 0:
        t.fail(name, f"must be >= 0 (got {lo:g})")
    if prob and (lo < 0 or hi > 1):
        t.fail(name, f"is a probability, must be within [0, 1] (got {lo:g}..{hi:g})")
    return d


def _check_limit(t: _T, key: str, expr: str, i: int) -> None:
    from replay.metrics import parse_check

    try:
        parse_check(expr)
    except ValueError as exc:
        t.fail(f"{t.name(key)}[{i}]", str(exc))


def _check_metric(t: _T, key: str, name: str) -> None:
    from replay.metrics import known_metric

    if name and not known_metric(name):
        t.fail(t.name(key), f"unknown metric {name!r} (see docs/metrics.md)")


def parse_spec(text: str, file: str | Path) -> CampaignSpec:
    """Parse and validate campaign TOML ``text``; ``file`` names it in errors."""
    fname = str(file)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{fname}: not valid TOML: {exc}") from None
    top = _T(raw, "", fname)
    name = top.string("name", Path(fname).stem)
    description = top.string("description", "")
    runs = top.integer("runs", 1, minimum=1)
    seed = top.integer("seed", 0, minimum=0)
    limits = top.strings("limits")
    for i, e in enumerate(limits):
        _check_limit(top, "limits", e, i)
    defaults = top.get("defaults", {})
    if not isinstance(defaults, dict):
        top.fail("defaults", "must be a table of scenario data")

    kt = top.table("keep")
    keep = KeepPolicy(
        worst=kt.integer("worst", 3, minimum=0),
        by=kt.string("by", ""),
        worst_is=kt.string("worst_is", "max", ("max", "min")),
        failed=kt.boolean("failed", True),
        max_failed=kt.integer("max_failed", 20, minimum=0),
        sil_rerun=kt.boolean("sil_rerun", True),
    )
    _check_metric(kt, "by", keep.by)
    kt.done()

    cases_raw = top.get("case")
    if not isinstance(cases_raw, list) or not cases_raw:
        top.fail("case", "give at least one [[case]] (a base scenario per controller)")
    cases: list[CaseSpec] = []
    names: set[str] = set()
    for i, c in enumerate(cases_raw):
        ct = _T(c, f"case[{i}]", fname)
        scen = ct.string("scenario")
        p = Path(scen)
        if p.suffix == ".toml" and not p.is_absolute():
            p = Path(fname).parent / p
            scen = str(p)
        over = ct.get("overrides", {})
        if not isinstance(over, dict):
            ct.fail(ct.name("overrides"), "must be a table of scenario data")
        over = _merge(defaults, over)
        if ct.data.get("controller") is not None:
            kind = ct.string("controller", choices=("smc", "observer_smc", "waypoint"))
            over = _merge(over, {"controller": {"type": kind}})
        cname = ct.string("name", f"case{i}")
        if cname in names or not cname or "/" in cname:
            ct.fail(ct.name("name"), f"must be unique, non-empty and without '/' "
                                     f"(got {cname!r})")
        names.add(cname)
        climits = ct.strings("limits")
        for j, e in enumerate(climits):
            _check_limit(ct, "limits", e, j)
        keep_by = ct.string("keep_by", keep.by)
        _check_metric(ct, "keep_by", keep_by)
        n = ct.integer("runs", runs, minimum=1)
        ct.done()
        _validate_base(scen, over, ct, fname)
        cases.append(CaseSpec(cname, scen, over, n, tuple(limits + climits), keep_by))

    vt = top.table("vary")
    perturb = None
    if "perturb" in vt.data:
        pt = vt.table("perturb")
        dist = pt.string("distribution", "uniform", ("uniform", "normal"))
        pct = pt.number("percent", 0.0, nonneg=True)
        coeffs = pt.strings("coefficients") if "coefficients" in pt.data else list(PERTURBABLE)
        for k in coeffs:
            if k not in PERTURBABLE:
                pt.fail(pt.name("coefficients"),
                        f"unknown coefficient {k!r} (known: {', '.join(PERTURBABLE)})")
        per = {k: pct for k in coeffs}
        bt = pt.table("percent_by")
        for k in list(bt.data):
            if k not in PERTURBABLE:
                bt.fail(bt.name(k), f"unknown coefficient (known: {', '.join(PERTURBABLE)})")
            per[k] = bt.number(k, 0.0, nonneg=True)
        bt.done()
        limit = 100.0 if dist == "uniform" else 100.0 / 3.0
        for k, v in per.items():
            if v >= limit:
                where = f"percent_by.{k}" if k in bt.data else "percent"
                pt.fail(pt.name(where), f"must be < {limit:g} for a {dist} perturbation "
                                        f"(a factor must stay > 0; got {v:g})")
        pt.done()
        perturb = Perturb(dist, per)
    scalars = {k: _dist(vt, k, nonneg=k in NONNEG_INPUTS) for k in SCALAR_INPUTS
               if k in vt.data}
    faults: dict[str, dict[str, Dist]] = {}
    lt = vt.table("link")
    for direction in ("to_controller", "to_plant", "both"):
        if direction in lt.data:
            ft = lt.table(direction)
            got = {}
            for k in list(ft.data):
                if k not in FAULT_KEYS:
                    ft.fail(ft.name(k), f"unknown fault key (known: {', '.join(FAULT_KEYS)})")
                got[k] = _dist(ft, k, nonneg=True, prob=k in PROBABILITY_KEYS)
            ft.done()
            for d in (("to_controller", "to_plant") if direction == "both" else (direction,)):
                faults[d] = {**faults.get(d, {}), **got}
    lt.done()
    vt.done()
    top.used.add("defaults")
    top.done()
    return CampaignSpec(name, description, fname, text, seed, tuple(cases), perturb, scalars,
                        faults, keep)


def _validate_base(scen: str, over: dict[str, Any], t: _T, fname: str) -> None:
    from sim.scenario import ScenarioError, load_scenario

    try:
        load_scenario(scen, over)
    except ScenarioError as exc:
        t.fail(t.name("scenario"), str(exc))


def load_spec(path: str | os.PathLike[str]) -> CampaignSpec:
    """Read and validate a campaign spec file (``SpecError``, one line, on any problem)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"{p}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    return parse_spec(text, p)


def _merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``over`` merged into ``base`` (tables recursively, anything else replaced)."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


# --------------------------------------------------------------------------------------
# runs


@dataclass(frozen=True)
class RunTask:
    """One run: what to load, how to vary it, where to put it (picklable, JSON-able)."""

    run_id: str
    case: str
    index: int
    scenario: str
    overrides: dict[str, Any]
    """Scenario data merged into the base scenario (case overrides + the run's draws)."""
    limits: tuple[str, ...]
    keep_by: str
    inputs: dict[str, float]
    """The varied inputs as drawn (``in.*`` columns of the table)."""
    mode: str = "sil"
    """"sil" (a real SIL pair, lockstep) or "in-process"."""
    run_dir: str = ""
    """SIL run folder (empty for in-process runs)."""

    def with_mode(self, mode: str, run_dir: str = "") -> RunTask:
        d = asdict(self)
        d.update(mode=mode, run_dir=run_dir)
        return RunTask(**d)


def _draw_run(spec: CampaignSpec, case_idx: int, index: int
              ) -> tuple[dict[str, Any], dict[str, float]]:
    """(scenario overrides, inputs) of run ``index`` of case ``case_idx``."""
    rng = np.random.default_rng([spec.seed, case_idx, index])
    over: dict[str, Any] = {}
    inputs: dict[str, float] = {}
    run_seed = int(rng.integers(0, 2**31 - 1))
    inputs["in.seed"] = float(run_seed)
    if spec.perturb is not None:
        factors = spec.perturb.draw(rng)
        over["vehicle"] = {"perturb": {"factors": factors}}
    vals = {k: d.draw(rng) for k, d in spec.scalars.items()}
    sensors: dict[str, Any] = {"seed": run_seed}
    for k in ("heading_noise_deg", "yaw_rate_noise_deg_s", "position_noise_m"):
        if k in vals:
            sensors[k] = vals[k]
    over["sensors"] = sensors
    if "current_speed_mps" in vals or "current_dir_deg" in vals:
        speed = vals.get("current_speed_mps", 0.0)
        dirn = math.radians(vals.get("current_dir_deg", 0.0))
        over["environment"] = {"current_north_mps": speed * math.cos(dirn),
                               "current_east_mps": speed * math.sin(dirn)}
        inputs["in.current_speed_mps"] = speed
        inputs["in.current_dir_deg"] = vals.get("current_dir_deg", 0.0)
    ini = {dst: vals[src] for src, dst in (("psi0_deg", "psi_deg"), ("x0_m", "x_m"),
                                           ("y0_m", "y_m")) if src in vals}
    if ini:
        over.setdefault("vehicle", {})["initial"] = ini
    link: dict[str, Any] = {}
    for di, (direction, keys) in enumerate(sorted(spec.faults.items())):
        link[direction] = {k: d.draw(rng) for k, d in sorted(keys.items())}
        link[direction]["seed"] = (run_seed + 1 + di) % (2**31 - 1)
        for k, v in link[direction].items():
            if k != "seed":
                inputs[f"in.{direction}.{k}"] = float(v)
    if link:
        over["link"] = link
    return over, inputs


def _scenario_inputs(sc: Any) -> dict[str, float]:
    """The inputs a built scenario actually has (``in.*``, SI units but degrees)."""
    out = {f"in.{k}": float(sc.perturbation.get(k, 1.0)) for k in PERTURBABLE}
    out["in.heading_noise_deg"] = math.degrees(sc.noise.heading_rad)
    out["in.yaw_rate_noise_deg_s"] = math.degrees(sc.noise.yaw_rate_radps)
    out["in.position_noise_m"] = sc.noise.position_m
    n, e = sc.current_ne_mps
    out["in.current_north_mps"], out["in.current_east_mps"] = n, e
    out["in.psi0_deg"] = math.degrees(sc.initial.psi)
    out["in.x0_m"], out["in.y0_m"] = sc.initial.x, sc.initial.y
    return out


def generate(spec: CampaignSpec, *, mode: str = "sil", out: Path | None = None,
             validate: bool = True) -> list[RunTask]:
    """Every run of the campaign, in order (case by case), each validated as a scenario
    (``SpecError`` naming the case and run when a draw makes a bad scenario)."""
    from sim.scenario import ScenarioError, load_scenario

    tasks = []
    for ci, case in enumerate(spec.cases):
        width = max(4, len(str(case.runs - 1)))
        for i in range(case.runs):
            run_id = f"{case.name}-{i:0{width}d}"
            draw, inputs = _draw_run(spec, ci, i)
            over = _merge(case.overrides, draw)
            if validate:
                try:
                    sc = load_scenario(case.scenario, over)
                except ScenarioError as exc:
                    raise SpecError(f"{spec.source}: case[{ci}] run {i}: {exc}") from None
                inputs = {**_scenario_inputs(sc), **inputs}
            run_dir = str(out / RUNS / run_id) if (out is not None and mode == "sil") else ""
            tasks.append(RunTask(run_id, case.name, i, case.scenario, over, case.limits,
                                 case.keep_by, inputs, mode, run_dir))
    return tasks


# --------------------------------------------------------------------------------------
# one run (in a worker)


def frame_inputs(result: Any) -> Any:
    """``replay.metrics.RunInputs`` from an in-process ``sim.closedloop.Result``: the frame
    mapped onto the MCAP channel fields (``/plant/state`` with the final state appended,
    ``/controller/command``, ``/controller/guidance``, ``/controller/estimate``,
    ``/controller/mission``) and a manifest holding the resolved scenario, so the same
    pure metric functions give the same numbers as for the SIL run folder."""
    import pandas as pd

    from replay.metrics import RunInputs
    from sim.angles import wrap_angle
    from sim.wire import mission_roundtrip

    sc, f = result.scenario, result.frame
    u0 = float(sc.params.linear_model().to_si().u0)
    st = pd.DataFrame({"v_mps": f["v_mps"], "r_radps": f["r_radps"], "psi_rad": f["psi_rad"],
                       "x_m": f["x_m"], "y_m": f["y_m"], "rudder_rad": f["rudder_prev_rad"],
                       "u0_mps": u0})
    fs = f.attrs.get("final_state")
    if fs is not None and len(f):
        t_last = round(float(f.index[-1]) * 1000 + sc.dt_s * 1000) / 1000.0
        st.loc[t_last] = [fs.v, fs.r, wrap_angle(fs.psi), fs.x, fs.y, fs.rudder, u0]
    st.index.name = "t_sim_s"
    cmd = f[["nominal_rad", "switching_rad", "total_rad", "applied_rad", "sigma",
             "psi_ref_rad"]].copy()
    cmd.index.name = "t_sim_s"
    topics: dict[str, pd.DataFrame] = {"/plant/state": st, "/controller/command": cmd}
    if sc.controller.kind == "waypoint":
        modes = {"HEADING": 1, "LOS": 2, "CTE": 3, "DONE": 4}
        g = f[["wp_index", "xte_m", "along_track_m", "wp_dist_m"]].copy()
        g["mode"] = f["mode"].map(modes).fillna(0).astype(int)
        g["psi_cmd_rad"] = f["psi_ref_rad"]
        g.index.name = "t_sim_s"
        topics["/controller/guidance"] = g
        wps = mission_roundtrip(sc.controller.waypoints)
        topics["/controller/mission"] = pd.DataFrame(
            {"waypoints": [[{"x_m": w.x_m, "y_m": w.y_m, "watch_radius_m": w.watch_radius_m}
                            for w in wps]]}, index=pd.Index([0.0], name="t_sim_s"))
    if f["v_hat_mps"].notna().any():
        est = f[["v_hat_mps", "r_hat_radps", "psi_hat_rad", "psi_err_rad"]].copy()
        est.index.name = "t_sim_s"
        topics["/controller/estimate"] = est
    manifest = {"scenario": sc.resolved(), "scenario_name": sc.name, "mode": "in-process"}
    return RunInputs(Path(sc.name), topics, manifest)


def _judge(flat: Mapping[str, float], limits: Iterable[str]) -> list[str]:
    from replay.metrics import parse_check

    fails = []
    for e in limits:
        lim = parse_check(e)
        v = flat.get(lim.name, math.nan)
        if not lim.holds(v):
            fails.append(str(lim))
    return fails


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def execute(task: RunTask) -> dict[str, Any]:
    """Run one task and return its result row (never raises for a failed run: the row
    says ``status = "error"`` with the message). Runs in a pool or Dask worker.

    A SIL pair needs the main thread (the launcher installs a SIGINT handler); in a
    worker thread (Dask) the run goes through a child ``python -m sim.campaign``."""
    if task.mode == "sil" and not _in_main_thread():
        return _execute_in_child(task)
    return _execute(task)


def _execute(task: RunTask) -> dict[str, Any]:
    t0 = time.perf_counter()
    row: dict[str, Any] = {"run_id": task.run_id, "case": task.case, "index": task.index,
                           "scenario": task.scenario, "mode": task.mode,
                           "host": os.uname().nodename, "pid": os.getpid(),
                           "started_at": time.time()}
    row.update(task.inputs)
    try:
        from sim.scenario import load_scenario

        sc = load_scenario(task.scenario, task.overrides)
        row["controller"] = sc.controller.kind
        if task.mode == "in-process":
            from replay.metrics import compute_inputs
            from sim.closedloop import run_in_process

            m = compute_inputs(frame_inputs(run_in_process(sc)))
            code = 0
        else:
            from replay.metrics import compute
            from sim.launcher import run_sil

            run_dir = Path(task.run_dir)
            if run_dir.exists():
                shutil.rmtree(run_dir)  # a run in flight when the campaign was stopped
            run_dir.parent.mkdir(parents=True, exist_ok=True)
            code, _ = run_sil(sc, out=run_dir, mode="lockstep", progress=False)
            m = compute(run_dir)
            row["run_dir"] = str(run_dir)
        flat = m.flat(per_leg=True)
        row.update(m.values)
        for lim in task.limits:  # per-segment/leg names used by a limit
            name = lim.split("<")[0].split(">")[0].split("=")[0].split("!")[0].strip()
            if name in flat and name not in row:
                row[name] = flat[name]
        fails = _judge(flat, task.limits)
        row["exit_code"] = int(code)
        if code != 0:
            row["status"], row["error"] = "error", f"SIL pair exited {code}"
            fails = ["run error", *fails]
        else:
            row["status"], row["error"] = "ok", ""
        row["warnings"] = "; ".join(m.warnings)
    except Exception as exc:  # the row records it; the campaign goes on
        row.update(status="error", exit_code=-1, error=f"{type(exc).__name__}: {exc}",
                   warnings="")
        row.setdefault("controller", "")
        fails = ["run error"]
    row["passed"] = not fails
    row["failed_limits"] = "; ".join(fails)
    row["wall_s"] = time.perf_counter() - t0
    return row


def _execute_in_child(task: RunTask) -> dict[str, Any]:
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "sim.campaign"], input=json.dumps(asdict(task)),
                       capture_output=True, text=True, check=False)
    try:
        row = json.loads(p.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        row = {"run_id": task.run_id, "case": task.case, "index": task.index,
               "scenario": task.scenario, "mode": task.mode, **task.inputs,
               "status": "error", "exit_code": p.returncode, "passed": False,
               "failed_limits": "run error", "controller": "", "warnings": "",
               "error": (p.stderr.strip().splitlines() or ["child failed"])[-1]}
    row["wall_s"] = time.perf_counter() - t0
    return row


# --------------------------------------------------------------------------------------
# the campaign


@dataclass
class CampaignResult:
    """What ``run_campaign`` did."""

    out: Path
    table: Any
    """pandas DataFrame: one row per run (``docs/campaigns.md`` lists the columns)."""
    total: int
    executed: int
    """Runs executed by this call (the others were already done: resume)."""
    skipped: int
    wall_s: float
    """Wall time of this call's runs (s): from the first submission to the last result."""
    run_wall_s: float
    """Sum of the wall times of the runs executed by this call (s)."""
    workers: int
    interrupted: bool = False
    sil_checks: list[dict[str, Any]] = field(default_factory=list)

    @property
    def overhead(self) -> float:
        """1 - sum(run wall) / (workers x campaign wall): time spent outside the runs."""
        if self.wall_s <= 0 or self.workers <= 0:
            return math.nan
        return 1.0 - self.run_wall_s / (self.workers * self.wall_s)


def _write_row(out: Path, row: Mapping[str, Any], suffix: str = "") -> None:
    """``rows/<run_id>.json`` written atomically (temp file + rename)."""
    d = out / ROWS
    final = d / f"{row['run_id']}{suffix}.json"
    tmp = d / f".{row['run_id']}{suffix}.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(dict(row), default=float))
    os.replace(tmp, final)


def read_rows(out: Path, suffix: str = "") -> dict[str, dict[str, Any]]:
    """run_id -> row of the finished runs of a campaign folder."""
    rows = {}
    for p in sorted((out / ROWS).glob(f"*{suffix}.json")):
        if not suffix and p.name.endswith(".sil.json"):
            continue
        try:
            row = json.loads(p.read_text())
        except (OSError, ValueError):
            continue  # cannot happen with the atomic writes; a foreign file
        rows[row["run_id"]] = row
    return rows


class _Progress:
    """``campaign: done/total runs, failures, ETA`` on stderr (live on a terminal)."""

    def __init__(self, total: int, already: int, workers: int, enabled: bool) -> None:
        self.total, self.done, self.fail, self.err = total, already, 0, 0
        self.already = already
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self.t0 = time.monotonic()
        self.last = 0.0

    def update(self, row: Mapping[str, Any], force: bool = False) -> None:
        self.done += 1
        self.fail += not row.get("passed", False)
        self.err += row.get("status") == "error"
        self.show(force)

    def show(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not (force or self.tty or now - self.last >= 10.0 or self.done == self.total):
            return
        self.last = now
        el = now - self.t0
        n = self.done - self.already
        rate = n / el * 60 if el > 0 else 0.0
        left = self.total - self.done
        eta = time.strftime("%H:%M:%S", time.gmtime(left / (n / el))) if n and el else "?"
        msg = (f"campaign: {self.done}/{self.total} runs, {self.fail} failed "
               f"({self.err} errors), {rate:.1f} runs/min, ETA {eta}")
        if self.tty:
            print("\r" + msg + "   ", end="" if self.done < self.total else "\n",
                  file=sys.stderr, flush=True)
        else:
            print(msg, file=sys.stderr, flush=True)

    def end(self) -> None:
        if self.enabled and self.tty and self.done < self.total:
            print(file=sys.stderr)


def _worst_order(rows: list[Mapping[str, Any]], by: str, worst_is: str
                 ) -> list[Mapping[str, Any]]:
    """Rows sorted worst first by metric ``by`` (NaN or missing first)."""
    def key(r: Mapping[str, Any]) -> tuple[int, float]:
        v = r.get(by)
        if v is None or not isinstance(v, int | float) or math.isnan(v):
            return (0, 0.0)
        return (1, -v if worst_is == "max" else v)

    return sorted(rows, key=key)


def keep_set(rows: Iterable[Mapping[str, Any]], keep: KeepPolicy) -> set[str]:
    """run_ids whose folders the keep policy keeps (per case: worst K by the case's
    metric, and failed runs up to ``max_failed``, worst first)."""
    by_case: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        by_case.setdefault(r["case"], []).append(r)
    out: set[str] = set()
    for rs in by_case.values():
        by = rs[0].get("keep_by") or keep.by
        order = _worst_order(rs, by, keep.worst_is) if by else rs
        if by:
            out.update(r["run_id"] for r in order[: keep.worst])
        if keep.failed:
            failed = [r for r in order if not r.get("passed", False)]
            out.update(r["run_id"] for r in failed[: keep.max_failed])
    return out


def _prune(out: Path, rows: Iterable[Mapping[str, Any]], keep: KeepPolicy) -> None:
    rows = list(rows)
    kept = keep_set(rows, keep)
    for r in rows:
        d = r.get("run_dir")
        if d and r["run_id"] not in kept and Path(d).is_dir():
            shutil.rmtree(d, ignore_errors=True)


def assemble_table(out: Path, tasks: list[RunTask] | None = None, csv: bool = False) -> Any:
    """``results.parquet`` (and ``results.csv``) from ``rows/``, in run order; a SIL run
    folder that was pruned says ``"pruned"``. Returns the DataFrame."""
    import pandas as pd

    rows = read_rows(out)
    sil = read_rows(out, ".sil")
    order = [t.run_id for t in tasks] if tasks else sorted(rows)
    recs = []
    for rid in order:
        if rid not in rows:
            continue
        r = dict(rows[rid])
        if rid in sil:
            s = sil[rid]
            r["run_dir"] = s.get("run_dir", "")
            r["sil_exit_code"] = s.get("exit_code")
            r["sil_max_rel_diff"] = _max_rel_diff(r, s)
        d = r.get("run_dir") or ""
        if d and not Path(d).is_dir():
            r["run_dir"] = "pruned"
        r.setdefault("run_dir", "")
        recs.append(r)
    df = pd.DataFrame.from_records(recs)
    if len(df):
        first = ["run_id", "case", "controller", "index", "mode", "status", "exit_code",
                 "passed", "failed_limits", "run_dir", "wall_s"]
        ins = sorted(c for c in df.columns if c.startswith("in."))
        rest = [c for c in df.columns if c not in first and c not in ins]
        df = df[[c for c in first if c in df.columns] + ins + rest]
        for c in df.columns:
            if df[c].dtype == object and c not in ("run_id", "case", "controller", "mode",
                                                   "status", "failed_limits", "run_dir",
                                                   "scenario", "host", "error", "warnings",
                                                   "keep_by"):
                with contextlib.suppress(ValueError, TypeError):
                    df[c] = pd.to_numeric(df[c])
    tmp = out / f".{TABLE}.tmp"
    df.to_parquet(tmp, index=False)
    os.replace(tmp, out / TABLE)
    if csv:
        df.to_csv(out / TABLE_CSV, index=False)
    return df


def _max_rel_diff(a: Mapping[str, Any], b: Mapping[str, Any]) -> float:
    """Largest relative difference of the metrics two rows share (SIL-only ones aside)."""
    from replay.metrics import METRICS

    worst = 0.0
    for k in METRICS:
        if k.startswith(SIL_ONLY_PREFIXES) or k not in a or k not in b:
            continue
        x, y = a[k], b[k]
        if not isinstance(x, int | float) or not isinstance(y, int | float):
            continue
        if math.isnan(x) and math.isnan(y):
            continue
        if math.isnan(x) or math.isnan(y):
            return math.inf
        worst = max(worst, abs(x - y) / max(1.0, abs(x)))
    return worst


def _pool(workers: int) -> Any:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    # fork: workers start in milliseconds and need no importable __main__ (the campaign
    # process has no threads of its own when it forks); spawn where there is no fork.
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    return ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_warm)


def _warm() -> None:
    """Pool worker start-up: import what a run needs once, not in the first run."""
    import scipy.signal  # noqa: F401 (the controller design imports it when it runs)

    import replay.metrics  # noqa: F401
    import sim.closedloop
    import sim.launcher  # noqa: F401


def _run_tasks(tasks: list[RunTask], workers: int, dask_address: str | None,
               on_row: Callable[[dict[str, Any]], None]) -> tuple[int, bool]:
    """Execute ``tasks`` (local pool or Dask), calling ``on_row`` as each finishes.
    Returns (workers used, interrupted)."""
    if not tasks:
        return workers, False
    if dask_address:
        from distributed import Client, as_completed

        with Client(dask_address, timeout="30s") as client:
            n = sum(w.get("nthreads", 1)
                    for w in client.scheduler_info()["workers"].values()) or 1
            futs = client.map(execute, tasks, pure=False,
                              key=[f"auvlog-{t.run_id}-{t.mode}-{time.time_ns()}"
                                   for t in tasks])
            try:
                for fut in as_completed(futs):
                    on_row(fut.result())
            except KeyboardInterrupt:
                client.cancel(futs)
                return n, True
        return n, False
    from concurrent.futures import FIRST_COMPLETED, wait

    ex = _pool(workers)
    try:
        # Keep 2 tasks per worker queued: results come back as they finish and an
        # interrupt leaves few submitted-but-unstarted runs.
        it = iter(tasks)
        pending = set()
        for t in it:
            pending.add(ex.submit(execute, t))
            if len(pending) >= 2 * workers:
                break
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                on_row(fut.result())
                nxt = next(it, None)
                if nxt is not None:
                    pending.add(ex.submit(execute, nxt))
    except KeyboardInterrupt:
        ex.shutdown(wait=False, cancel_futures=True)
        return workers, True
    ex.shutdown(wait=True)
    return workers, False


def run_campaign(spec: CampaignSpec, out: Path, *, workers: int = 2,
                 dask_address: str | None = None, resume: bool = False,
                 in_process: bool = False, csv: bool = False, progress: bool = True,
                 sil_rerun: bool | None = None) -> CampaignResult:
    """Run every run of ``spec`` not yet done into the campaign folder ``out``.

    ``workers``: local process pool size (ignored with ``dask_address``, where the
    scheduler's worker threads are used). ``resume``: reuse ``out`` and skip runs whose
    row exists (the spec must be the same). ``in_process``: the fast screening path
    (``sim.closedloop.run_in_process``, metrics through the same functions); its kept runs
    are then re-run as SIL pairs unless ``sil_rerun`` (default: the spec's keep policy)
    is false. Raises ``SpecError`` for a campaign folder that does not fit.
    """
    mode = "in-process" if in_process else "sil"
    out = Path(out)
    meta_path = out / META
    if out.exists() and any(out.iterdir()):
        if not resume:
            raise SpecError(f"{out}: campaign folder exists and is not empty (pass --resume "
                            "to continue it, or another --out)")
        if meta_path.is_file():
            meta = json.loads(meta_path.read_text())
            if meta.get("spec_sha256") != spec.digest:
                raise SpecError(f"{out}: was made from another spec (sha256 "
                                f"{str(meta.get('spec_sha256'))[:12]}); resume needs the "
                                "same spec file")
            if meta.get("mode") != mode:
                how = "with" if meta.get("mode") == "in-process" else "without"
                raise SpecError(f"{out}: was run in mode {meta.get('mode')!r}; resume it "
                                f"the same way ({how} --in-process)")
    (out / ROWS).mkdir(parents=True, exist_ok=True)
    (out / SPEC_COPY).write_text(spec.text)
    tasks = generate(spec, mode=mode, out=out)
    done_rows = read_rows(out)
    todo = [t for t in tasks if t.run_id not in done_rows]
    keep_by = {c.name: c.keep_by for c in spec.cases}
    meta = {"name": spec.name, "description": spec.description, "spec_source": spec.source,
            "spec_sha256": spec.digest, "mode": mode, "total": len(tasks),
            "cases": [{"name": c.name, "scenario": c.scenario, "runs": c.runs,
                       "limits": list(c.limits), "keep_by": c.keep_by} for c in spec.cases],
            "keep": asdict(spec.keep), "workers": workers, "dask": dask_address or "",
            "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    old = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    meta["sessions"] = [*old.get("sessions", []), {"started": meta["started"],
                                                    "skipped": len(tasks) - len(todo)}]
    _atomic_json(meta_path, meta)

    show = _Progress(len(tasks), len(tasks) - len(todo), workers, progress)
    show.fail = sum(not r.get("passed", False) for r in done_rows.values())
    show.err = sum(r.get("status") == "error" for r in done_rows.values())
    rows = dict(done_rows)
    run_wall = 0.0

    def on_row(row: dict[str, Any]) -> None:
        nonlocal run_wall
        row["keep_by"] = keep_by.get(row["case"], "")
        _write_row(out, row)
        rows[row["run_id"]] = row
        run_wall += float(row.get("wall_s", 0.0))
        show.update(row)
        if mode == "sil":
            _prune(out, [r for r in rows.values() if r["case"] == row["case"]], spec.keep)

    t0 = time.perf_counter()
    used, interrupted = _run_tasks(todo, workers, dask_address, on_row)
    wall = time.perf_counter() - t0
    show.end()
    checks: list[dict[str, Any]] = []
    do_rerun = spec.keep.sil_rerun if sil_rerun is None else sil_rerun
    if mode == "in-process" and do_rerun and not interrupted:
        kept = keep_set(rows.values(), spec.keep)
        have = read_rows(out, ".sil")
        again = [t.with_mode("sil", str(out / RUNS / t.run_id)) for t in tasks
                 if t.run_id in kept and t.run_id not in have]
        if again and progress:
            print(f"campaign: re-running the {len(again)} kept runs as SIL pairs",
                  file=sys.stderr, flush=True)

        def on_sil(row: dict[str, Any]) -> None:
            _write_row(out, row, ".sil")
            checks.append({"run_id": row["run_id"], "exit_code": row.get("exit_code"),
                           "max_rel_diff": _max_rel_diff(rows[row["run_id"]], row)})

        _, interrupted = _run_tasks(again, workers, dask_address, on_sil)
    table = assemble_table(out, tasks, csv=csv)
    meta["finished"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    meta["wall_s"] = old.get("wall_s", 0.0) + wall
    meta["done"] = len(table)
    meta["interrupted"] = interrupted
    _atomic_json(meta_path, meta)
    return CampaignResult(out, table, len(tasks), len(rows) - len(done_rows),
                          len(tasks) - len(todo), wall, run_wall, used, interrupted, checks)


def _atomic_json(path: Path, data: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str))
    os.replace(tmp, path)


def _child_main() -> int:
    """``python -m sim.campaign``: run the task JSON on stdin, print the row as JSON."""
    task = RunTask(**json.loads(sys.stdin.read()))
    print(json.dumps(_execute(task), default=float))
    return 0


if __name__ == "__main__":
    sys.exit(_child_main())
