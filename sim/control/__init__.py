"""The controller interface: what every steering controller of the testbed implements.

A controller is designed once from the *nominal* model (whatever the plant really is),
reset at the start of each task (a heading reference or a waypoint mission), then
stepped once per control period from the measurements it subscribed to, to a rudder
command that carries its parts for the logs::

    ctl = controller_class("smc")(context, params)   # design (may use scipy)
    ctl.reset(task)                                  # a fresh run
    cmd = ctl.step(measurement)                      # one step: Command (rad, SI)
    ctl.applied(rudder_rad)                          # what the plant will apply
    ctl.set_params(new_params)                       # optional: tuning during a run

The same object runs in the in-process loop and in the controller process; it does no
I/O and keeps its state explicit. The three controllers of the thesis
(``auvlog.sim.control.thesis``) implement it, and so can a user's own class.

Units: SI and radians throughout; a ``Measurement`` is the wire's ``SensorPacket``
(float32 values, NaN where a sensor is not subscribed).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, ClassVar, Protocol

from auvlog.sim.angles import wrap_angle
from auvlog.sim.frozen import frozen_dataclass
from auvlog.sim.reference import HeadingProfile, HeadingZigZag, ZigZagReference
from auvlog.sim.vehicles import Linearisation
from auvlog.sim.vehicles.model import Actuator
from auvlog.sim.vehicles.params import AriesParams, LinearModel
from auvlog.sim.waypoints import Waypoint
from auvlog.sim.wire import SensorPacket, f32, rudder_roundtrip

NAN = math.nan

#: One step's measurements (see ``auvlog.sim.wire.SensorPacket``).
Measurement = SensorPacket

#: What a controller can be asked to do.
HEADING_TASK, WAYPOINT_TASK = "heading", "waypoints"


@dataclass(frozen=True)
class Task:
    """A heading reference psi_d(t) (heading controllers) or a waypoint mission."""

    reference: HeadingProfile | None = None
    waypoints: tuple[Waypoint, ...] = ()
    """``waypoints[0]`` is the start of the first track line (home)."""
    zigzag: HeadingZigZag | None = None
    """A closed-loop zig-zag on ``reference`` (the base course): the loop switches the
    reference from the measured heading (:class:`Autopilot`, docs/manoeuvres.md)."""


@dataclass(frozen=True, eq=False)
class DesignContext:
    """What a controller is designed from: the nominal model and the loop around it."""

    params: AriesParams | Linearisation
    """The nominal model: anything with ``linear_model()``, the vehicle's steering form at
    its stated speed (``auvlog.sim.vehicles.Linearisation``; ARIES': the appendix A, B in
    thesis units, as printed)."""
    dt_s: float
    """Control period (s)."""
    actuator: Actuator
    """The rudder servo as the controller models it (limit rad, rate rad/s)."""
    rudder_norm_rad: float
    """Rudder (rad) per unit of HIL_ACTUATOR_CONTROLS.controls[0]."""

    @cached_property
    def thesis_model(self) -> LinearModel:
        """Nominal steering model in thesis units (v ft/s), where eq. 3.9/3.16 are posed."""
        return self.params.linear_model()

    @cached_property
    def model(self) -> LinearModel:
        """Nominal steering model, SI (v m/s, r rad/s, psi rad; u0 m/s)."""
        return self.thesis_model.to_si()

    def applied(self, command_rad: float, previous_rad: float) -> float:
        """The rudder (rad) the plant will apply for ``command_rad``: wire rounding, then
        the servo model from the previously applied angle."""
        sent = rudder_roundtrip(command_rad, self.rudder_norm_rad)
        return self.actuator.apply(sent, previous_rad, self.dt_s)


@frozen_dataclass
class GuidanceStatus:
    """Where a path-following controller is on its mission (logged on /controller/guidance)."""

    mode: str
    """"LOS", "CTE", "DONE" (thesis section 3.2) or "HEADING": the modes the
    /controller/guidance enum has (another name is logged as MODE_UNSPECIFIED); "DONE"
    once the mission is complete (the ``mission_complete`` metric)."""
    wp_index: int
    """Index of the target waypoint (the active leg is wp_index - 1 -> wp_index)."""
    xte_m: float
    """Cross-track error (m, + to starboard of the track)."""
    along_track_m: float
    """Distance to go along the track to the target (m; ``TrackGeometry.along_to_go_m``)."""
    wp_dist_m: float
    """Distance to the target waypoint (m)."""
    psi_track_rad: float
    """Direction of the active track (rad)."""


@dataclass
class Command:
    """A controller's output for one step: the rudder command and what led to it."""

    rudder_rad: float
    """Commanded rudder angle (rad), before the wire and the servo."""
    nominal_rad: float = NAN
    """Linear / equivalent-control part (rad), where the law has one."""
    switching_rad: float = NAN
    """Switching (nonlinear) part (rad), where the law has one."""
    sigma: float = NAN
    """Sliding variable, where the law has one."""
    psi_ref_rad: float = NAN
    """Heading the controller steers to (rad, wrapped)."""
    psi_ref_rate_radps: float = NAN
    estimate: tuple[float, float, float] | None = None
    """Observer estimate [v (m/s), r (rad/s), psi (rad)], if the controller observes."""
    psi_err_rad: float = NAN
    """Heading estimation error psi - psi_hat (rad), if the controller observes."""
    guidance: GuidanceStatus | None = None
    done: bool = False
    """The task is complete (a waypoint mission finished)."""
    events: list[str] = field(default_factory=list)
    internals: dict[str, float] = field(default_factory=dict)
    """Named internal values of the controller's own (logged on their own channel)."""


class ParamTable(Protocol):
    """The typed getters a controller's ``parse_params`` may use (``auvlog.tomltable.Table``
    provides them; each names the file and field in its one-line error)."""

    where: str
    def has(self, key: str) -> bool: ...
    def get(self, key: str, default: Any = None) -> Any: ...
    def table(self, key: str) -> ParamTable: ...
    def number(self, key: str, default: float | None = None, **bounds: Any) -> float: ...
    def integer(self, key: str, default: int | None = None, **bounds: Any) -> int: ...
    def numbers(self, key: str, length: int | None = None) -> list[float]: ...
    def string(self, key: str, default: str | None = None,
               choices: tuple[str, ...] | None = None) -> str: ...
    def boolean(self, key: str, default: bool) -> bool: ...
    def fail(self, name: str, msg: str) -> Any: ...
    def fail_key(self, key: str, msg: str) -> Any: ...
    def done(self, hint: str = "") -> None: ...


class Controller(ABC):
    """Base class of every steering controller (see the module docstring)."""

    #: Which task it takes: ``HEADING_TASK`` or ``WAYPOINT_TASK``.
    task_kind: ClassVar[str] = HEADING_TASK
    #: Its parameters: a frozen dataclass (units in field names or docstrings).
    Params: ClassVar[type]

    @classmethod
    def parse_params(cls, t: ParamTable) -> Any:
        """The controller's parameters from its scenario table ``[controller]``.

        Default: each field of ``Params`` from the ``[controller.params]`` sub-table, by its
        annotation (float, int, bool, str, tuple of floats), the dataclass default where a
        key is absent; an unknown key is refused. Then ``Params.validate()``, if it exists,
        may raise ``ValueError("key: what is wrong")``. Each error is one line naming the
        file and the key. Override it to read other keys (the thesis controllers read
        theirs from ``[controller]`` itself).
        """
        return params_from_table(cls.Params, t.table("params"), cls.__name__)

    @classmethod
    @abstractmethod
    def sensors(cls, params: Any) -> str:
        """The sensor set it subscribes to (a key of ``auvlog.sim.wire.SENSOR_SETS``)."""

    @abstractmethod
    def __init__(self, ctx: DesignContext, params: Any) -> None:
        """Design from the nominal model; may be slow (scipy), done once per process."""

    @abstractmethod
    def reset(self, task: Task) -> None:
        """Start a fresh run of ``task`` on the same design."""

    @abstractmethod
    def step(self, m: Measurement) -> Command:
        """One control step from the measurements of step ``m.step`` (time ``m.t_s``)."""

    def set_params(self, params: Any) -> None:
        """Fly with ``params`` (a ``Params`` instance) from the next step on, keeping the
        task and the state (a ground station's PARAM_SET, a scenario's scripted change).
        Raise ``ValueError("what is wrong")`` to refuse them. Default: refused, the
        parameters are fixed for the run."""
        raise ValueError(f"{type(self).__name__} does not take new parameters during a run")

    def applied(self, rudder_rad: float) -> None:  # noqa: B027 (optional hook)
        """The rudder (rad) the plant will apply for the last command (after the wire
        and the servo model): observers feed on it. Default: nothing."""

    def design_summary(self) -> dict[str, Any]:
        """Gains as an engineer checks them, for manifests and reports."""
        return {}

    #: Optional, for the batch engine of campaigns and ``auvlog compare``:
    #: ``step_batch(self, m, t_s) -> (rudder_rad, psi_ref_rad)`` (a heading controller) or
    #: ``-> (rudder_rad, psi_ref_rad, wp_index, done)`` (a waypoint one: each run's target
    #: index, int, and whether its mission is complete, bool), one step of many runs at
    #: once. ``m`` maps the sensor set's ``Measurement`` field names (``yaw``,
    #: ``yawspeed``, ``x``, ``y``, ``vx``, ``vy``) to float64 arrays (one value per run,
    #: float32-rounded as the wire's); ``t_s`` is the step's time (s, shared). Return the
    #: commanded rudder (rad) per run and the heading reference (rad, wrapped: an array or
    #: one float). Per-run state lives in arrays the method makes on its first call after
    #: ``reset``. It must equal ``step`` run by run (docs/controllers.md: within 1e-9 rad
    #: of heading); the engine then steps every draw of a case together instead of one
    #: ``step`` call per run and step. ``applied_batch(self, rudder_rad)``: the applied
    #: rudder per run, as :meth:`applied`. None: the controller runs on the scalar loop.
    step_batch: ClassVar[Callable[..., tuple[Any, ...]] | None] = None
    applied_batch: ClassVar[Callable[..., None] | None] = None


def params_from_table(params_cls: type, t: ParamTable, owner: str = "") -> Any:
    """A parameter dataclass from a table, field by field (see ``parse_params``); ``owner``
    (the controller's name) is named in the errors of a missing or an unknown key."""
    hints = typing.get_type_hints(params_cls)
    kw: dict[str, Any] = {}
    fields = dataclasses.fields(params_cls)
    whose = f"{owner or params_cls.__name__}'s"
    for f in fields:
        if not t.has(f.name):
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                t.fail_key(f.name, f"is required ({owner or params_cls.__name__} has no "
                                   "default for it)")
            continue
        tp = hints[f.name]
        if typing.get_origin(tp) in (typing.Union, types.UnionType):  # X | None: an X
            tp = next(a for a in typing.get_args(tp) if a is not type(None))
        if tp is float:
            kw[f.name] = t.number(f.name)
        elif tp is int:
            kw[f.name] = t.integer(f.name)
        elif tp is bool:
            kw[f.name] = t.boolean(f.name, False)
        elif tp is str:
            kw[f.name] = t.string(f.name)
        elif typing.get_origin(tp) is tuple:
            kw[f.name] = tuple(t.numbers(f.name))
        else:
            t.fail_key(f.name, f"a {tp} cannot be set from a scenario (override parse_params)")
    t.done(f"{whose} parameters: {', '.join(sorted(f.name for f in fields)) or 'none'}")
    params = params_cls(**kw)
    check = getattr(params, "validate", None)
    if check is not None:
        try:
            check()
        except ValueError as exc:
            t.fail(t.where, str(exc))
    return params


# ---------------------------------------------------------------- registry

_REGISTRY: dict[str, type[Controller]] = {}


def register(name: str) -> Callable[[type[Controller]], type[Controller]]:
    """Class decorator: make a controller available as ``controller.type = name``."""

    def add(cls: type[Controller]) -> type[Controller]:
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(f"controller type {name!r} is registered twice")
        _REGISTRY[name] = cls
        return cls

    return add


def _load_builtins() -> None:
    # importing them registers them: the thesis' three, the zig-zag and rudder schedules
    import auvlog.sim.control.manoeuvres
    import auvlog.sim.control.thesis  # noqa: F401


def controller_types() -> dict[str, type[Controller]]:
    """Every registered controller type by name."""
    _load_builtins()
    return dict(_REGISTRY)


def controller_class(name: str) -> type[Controller]:
    """The controller type registered as ``name`` (KeyError naming the known ones)."""
    _load_builtins()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown controller type {name!r} (known: "
                       f"{', '.join(sorted(_REGISTRY))})") from None


# ---------------------------------------------------------------- running one


@dataclass
class ControlStep:
    """One step of a controller as run by an ``Autopilot`` (what the logs record)."""

    step: int
    t_s: float
    command: Command
    applied_rad: float
    """What the plant will apply: the command after wire rounding and the servo model."""


class Autopilot:
    """Runs any ``Controller`` in the loop: the command, then the rudder the plant will
    apply (fed back through ``Controller.applied``). The same object serves the
    in-process loop and the controller process."""

    def __init__(self, controller: Controller, ctx: DesignContext) -> None:
        self.controller, self.ctx = controller, ctx
        self._norm, self._servo, self._dt_s = ctx.rudder_norm_rad, ctx.actuator.apply, ctx.dt_s
        #: The controller has its own ``applied`` (the base class's does nothing): a call
        #: per step saved for those without.
        self._feeds = getattr(type(controller), "applied", None) is not Controller.applied
        self._prev_applied = 0.0
        #: Commands stepped that were / were not a finite number (the run's health).
        self.valid = self.invalid = 0
        self._bad_kind = ""
        self._zigzag: ZigZagReference | None = None

    def reset(self, task: Task) -> Autopilot:
        """A fresh run of ``task`` on the same design (returns self). A closed-loop
        zig-zag task gives the controller a :class:`ZigZagReference` as its reference."""
        self._zigzag = None
        if task.zigzag is not None and task.reference is not None:
            self._zigzag = ZigZagReference(task.reference, task.zigzag)
            task = dataclasses.replace(task, reference=self._zigzag)
        self.controller.reset(task)
        self._prev_applied = 0.0
        return self

    def set_params(self, params: Any) -> None:
        """New parameters from the next step on (``Controller.set_params``)."""
        self.controller.set_params(params)

    def centred(self, m: Measurement) -> ControlStep:
        """A step with the rudder centred and the controller not stepped (disarmed, or a
        ground station's HOLD / MANUAL mode); the servo model still runs."""
        applied = self.ctx.applied(0.0, self._prev_applied)
        self._prev_applied = applied
        self.controller.applied(applied)
        return ControlStep(m.step, m.t_s, Command(rudder_rad=0.0), applied)

    def step(self, m: Measurement) -> ControlStep:
        """One step. A command that is not a finite number is replaced by a centred
        rudder (fail safe), counted (``invalid``), and said in one event when it starts
        and whenever its kind changes (NaN, None, a string ...), not on every step; the
        controller's exceptions propagate. A closed-loop zig-zag's reference sees the
        measured heading first (and is logged as ``psi_ref_rad`` if the controller leaves
        it unset: the zig-zag's metrics read its switches there)."""
        zz = self._zigzag
        switched = zz.observe(m.t_s, m.yaw) if zz is not None else None
        cmd = self.controller.step(m)
        if not isinstance(cmd, Command):
            raise TypeError(f"{type(self.controller).__name__}.step returned "
                            f"{type(cmd).__name__}, not an auvlog.sim.control.Command")
        if zz is not None:
            if switched:
                cmd.events.append(switched)
            if math.isnan(cmd.psi_ref_rad):
                cmd.psi_ref_rad = wrap_angle(zz(m.t_s)[0])
        try:
            finite = math.isfinite(cmd.rudder_rad)
        except TypeError:
            finite = False
        if not finite:
            self.invalid += 1
            kind = type(cmd.rudder_rad).__name__ + (
                repr(cmd.rudder_rad) if isinstance(cmd.rudder_rad, float) else "")
            if kind != self._bad_kind:
                self._bad_kind = kind
                cmd.events.append(f"controller returned rudder {cmd.rudder_rad!r:.40} at t = "
                                  f"{m.t_s:.2f} s: rudder centred (fail safe; counted, "
                                  "said again only when it changes)")
            cmd.rudder_rad = 0.0
        else:
            self.valid += 1
            if self._bad_kind:
                self._bad_kind = ""
        # DesignContext.applied written out: the wire's rounding, then the servo
        applied = self._servo(f32(cmd.rudder_rad / self._norm) * self._norm,
                              self._prev_applied, self._dt_s)
        self._prev_applied = applied
        if self._feeds:
            self.controller.applied(applied)
        return ControlStep(m.step, m.t_s, cmd, applied)


def design(controller: str | type[Controller], params: Any, ctx: DesignContext) -> Autopilot:
    """A controller designed on ``ctx`` with ``params`` and wrapped in its
    :class:`Autopilot`, ready to reset: ``controller`` is a registered type name or a
    :class:`Controller` subclass (a plugin's, as ``auvlog.plugins`` resolves it)."""
    cls = controller_class(controller) if isinstance(controller, str) else controller
    return Autopilot(cls(ctx, params), ctx)


#: :func:`design` under a name no submodule shadows: importing the submodule
#: ``auvlog.sim.control.design`` (the margin search) rebinds the package attribute
#: ``design`` to that module, so ``from auvlog.sim.control import design`` after it gets
#: the module (a batch campaign's in-process fallback did: "'module' object is not
#: callable").
make_autopilot = design
