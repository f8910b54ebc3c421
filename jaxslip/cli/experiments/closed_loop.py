"""The closed loop's config sections, shared by the kinds that build an omni robot in
closed loop (``robot``, ``tune_gains``) or its plant (``fit_dynamics``, ``sonar_course``):
``model`` (:class:`RobotModelConfig`), ``controller``, ``reference``, ``initial_state``
and the solver, validated into library objects; and :class:`RobotBuilder`, which turns
a member's swept scalars into a ``jaxslip.ClosedLoop`` inside the trace. The keys: see
:mod:`jaxslip.cli.experiments.robot`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Annotated, Any, ClassVar

import equinox as eqx
import numpy as np
from pydantic import Field, PlainValidator, field_validator

import jaxslip
from jaxslip.cli.config import ExperimentConfig, KindSolverSection, SweepConfig
from jaxslip.cli.fields import (
    Allowed,
    Finite,
    Flag,
    Integer,
    StrictModel,
    Text,
    _bounds_text,
    _fail,
    _fail_at,
    _finite_number,
    _got,
)
from jaxslip.cli.specs import SPEC_BASES, ModuleSpec, registry_field

__all__ = [
    "ClosedLoopConfig",
    "ControllerConfig",
    "InitialStateConfig",
    "RobotBuilder",
    "RobotModelConfig",
    "RobotSolverSection",
    "RobotSweepConfig",
]


# --------------------------------------------------------------------------------------
# Field types


def Gain(*, gt: float | None = None, ge: float | None = None, optional: bool = False) -> Any:
    """A controller gain: a finite number, or a list of 3 (per axis ``x, y, psi``)."""
    bounds = _bounds_text(gt, ge, None, None, "")
    one = "a finite number" + (f" {bounds}" if bounds else "")
    desc = f"{one}, or a list of 3 such numbers (x, y, psi)"
    if optional:
        desc = f"null or {desc}"

    def check(v: Any) -> float | list[float] | None:
        if v is None and optional:
            return None
        if isinstance(v, list):
            if len(v) != 3:
                raise _fail(f"must be {desc}, got a list of {len(v)}")
            bad = [
                ((i,), f"must be {one}, got {_got(x)}", x)
                for i, x in enumerate(v)
                if _finite_number(x, gt=gt, ge=ge) is None
            ]
            if bad:
                raise _fail_at("gain", bad)
            return [float(x) for x in v]
        x = _finite_number(v, gt=gt, ge=ge)
        if x is None:
            raise _fail(f"must be {desc}, got {_got(v)}")
        return x

    return Annotated[float | list[float] | None, PlainValidator(check), Allowed(desc)]


def Triple(*, ge: float | None = None, unit: str = "", optional: bool = False) -> Any:
    """A list of exactly 3 finite numbers (optionally ``null``)."""
    bounds = _bounds_text(None, ge, None, None, unit)
    one = "a finite number" + (f" {bounds}" if bounds else "")
    desc = "a list of 3 finite numbers" + (f" ({bounds})" if bounds else "")
    if optional:
        desc = f"null or {desc}"

    def check(v: Any) -> list[float] | None:
        if v is None and optional:
            return None
        if not isinstance(v, list) or len(v) != 3:
            got = f"a list of {len(v)}" if isinstance(v, list) else _got(v)
            raise _fail(f"must be {desc}, got {got}")
        bad = [
            ((i,), f"must be {one}, got {_got(x)}", x)
            for i, x in enumerate(v)
            if _finite_number(x, ge=ge) is None
        ]
        if bad:
            raise _fail_at("triple", bad)
        return [float(x) for x in v]

    return Annotated[list[float] | None, PlainValidator(check), Allowed(desc)]


def OptionalFlag() -> Any:
    """``true``, ``false`` or ``null``."""

    def check(v: Any) -> bool | None:
        if v is not None and not isinstance(v, bool):
            raise _fail(f"must be true, false or null, got {_got(v)}")
        return v

    return Annotated[bool | None, PlainValidator(check), Allowed("true, false or null")]


# --------------------------------------------------------------------------------------
# Library objects from the sections


def _make_plant(
    plant, L, radius, mass, inertia, wheel_inertia, wheel_loads, slip_eps, gravity, traction,
    wheel_angles=True,
):  # fmt: skip
    """The plant of ``model``: ``OmniRobot`` (slip) or ``IdealOmniRobot`` (ideal)."""
    if plant == "ideal":
        return jaxslip.IdealOmniRobot(
            L=L, radius=radius, mass=mass, inertia=inertia, wheel_inertia=wheel_inertia
        )
    return jaxslip.OmniRobot(
        curve=traction,
        L=L,
        radius=radius,
        mass=mass,
        inertia=inertia,
        wheel_inertia=wheel_inertia,
        wheel_loads=wheel_loads,
        slip_eps=slip_eps,
        gravity=gravity,
        wheel_angles=wheel_angles,
    )


def _make_controller(law, kp, kv, ki, frame):
    """The control law of ``controller``; ``kv = null`` means ``2 sqrt(kp)`` (per axis).

    Works on NumPy values (validation) and on JAX tracers (inside a sweep), so a swept
    ``kp`` carries its ``kv`` along.
    """
    if kv is None:
        kv = 2.0 * kp**0.5  # critical damping of eq. (17), the paper's choice
    if law == "pid":
        return jaxslip.CartesianPID(kp=kp, kv=kv, ki=0.0 if ki is None else ki, frame=frame)
    if ki is not None:
        raise ValueError(
            "ki must be null for law model_based (only the pid law has an integral gain)"
        )
    return jaxslip.ModelBased(kp=kp, kv=kv, frame=frame)


class RobotModelConfig(ModuleSpec):
    """The robot (Balakrishna & Ghosal Sec. VI): builds ``OmniRobot`` or ``IdealOmniRobot``.

    Attributes:
        plant: ``slip`` (``OmniRobot``, eq. (5)-(11)) or ``ideal`` (``IdealOmniRobot``,
            eq. (13); ``traction``, ``wheel_loads``, ``slip_eps`` are then unused).
        L: wheel distance from the centre, m (paper: 0.5).
        radius: wheel radius, m (paper: 0.1).
        mass: ``M_p``, kg (paper: 50).
        inertia: ``I_p``, kg m^2 (paper: 5).
        wheel_inertia: ``I_i`` per wheel, kg m^2 (paper: 2).
        wheel_loads: normal loads ``[N_1, N_2, N_3]``, N; null -> ``M_p g / 3`` each (the
            paper does not give the split).
        slip_eps: slip regularisation, rad/s.
        gravity: ``g``, m/s^2, for the default ``wheel_loads``.
        traction: the traction curve, ``{model: NAME, ...}`` from ``jaxslip.TRACTION_CURVES``.
        wheel_angles: keep the wheel angles in the state (``false`` drops them, which
            feed back into nothing: cheaper implicit steps for large sweeps).
    """

    target: ClassVar = staticmethod(_make_plant)

    plant: Text(choices=("slip", "ideal")) = Field(
        "slip", description="slip (OmniRobot) or ideal (IdealOmniRobot)"
    )
    L: Finite(gt=0, unit="m") = Field(0.5, description="wheel distance from the centre, m")
    radius: Finite(gt=0, unit="m") = Field(0.1, description="wheel radius r, m")
    mass: Finite(gt=0, unit="kg") = Field(50.0, description="M_p, kg")
    inertia: Finite(gt=0, unit="kg m^2") = Field(5.0, description="I_p, kg m^2")
    wheel_inertia: Finite(gt=0, unit="kg m^2") = Field(2.0, description="I_i per wheel, kg m^2")
    wheel_loads: Triple(ge=0, unit="N", optional=True) = Field(
        None, description="[N_1, N_2, N_3], N; null -> M_p g / 3 each"
    )
    slip_eps: Finite(gt=0, unit="rad/s") = Field(
        jaxslip.tires.slip.DEFAULT_SLIP_EPS, description="slip regularisation, rad/s"
    )
    gravity: Finite(gt=0, unit="m/s^2") = Field(
        jaxslip.vehicles.STANDARD_GRAVITY, description="g, m/s^2 (for the default wheel_loads)"
    )
    traction: registry_field(jaxslip.TRACTION_CURVES, "model") = Field(
        description="traction curve: {model: NAME, PARAM: VALUE, ...} (unused by plant: ideal)"
    )
    wheel_angles: Flag() = Field(
        True, description="keep theta_1..3 in the state (false: 9 states, cheaper steps)"
    )


class ControllerConfig(ModuleSpec):
    """The control law: builds ``jaxslip.CartesianPID`` or ``jaxslip.ModelBased``.

    Attributes:
        law: ``pid`` (eq. (14)-(15)) or ``model_based`` (eq. (16)).
        kp: proportional gain, scalar or per axis ``[x, y, psi]`` (> 0).
        kv: derivative gain (> 0); null -> ``2 sqrt(kp)``, also per member of a sweep.
        ki: integral gain (>= 0), ``pid`` only; null -> 0.
        frame: ``body`` (exact at any heading) or ``paper`` (eq. (15)-(16) literally).
    """

    target: ClassVar = staticmethod(_make_controller)

    law: Text(choices=("pid", "model_based")) = Field(description="pid or model_based")
    kp: Gain(gt=0) = Field(description="K_p, scalar or [x, y, psi]")
    kv: Gain(gt=0, optional=True) = Field(None, description="K_v; null -> 2 sqrt(K_p)")
    ki: Gain(ge=0, optional=True) = Field(None, description="K_i (pid only); null -> 0")
    frame: Text(choices=("body", "paper")) = Field("body", description="body or paper")


class SplineSpec(ModuleSpec):
    """Base of the ``spline`` reference's spec: checks ``points`` (rows of 2 or 3 numbers)."""

    @field_validator("points", mode="before", check_fields=False)
    @classmethod
    def _rows(cls, v: Any) -> Any:
        desc = "a list of rows [x, y] or [x, y, psi] of finite numbers (m, m, rad)"
        if not isinstance(v, list) or not v:
            raise _fail(f"must be {desc}, got {_got(v)}")
        bad = []
        for i, row in enumerate(v):
            if not isinstance(row, list) or len(row) not in (2, 3):
                bad.append(((i,), f"must be a row [x, y] or [x, y, psi], got {_got(row)}", row))
                continue
            for j, x in enumerate(row):
                if _finite_number(x) is None:
                    bad.append(((i, j), f"must be a finite number, got {_got(x)}", x))
        if bad:
            raise _fail_at("points", bad)
        return [[float(x) for x in row] for row in v]


SPEC_BASES[jaxslip.SplinePath] = SplineSpec


class InitialStateConfig(StrictModel):
    """Where the robot starts (``ClosedLoop.initial_state``).

    Attributes:
        start: ``rest`` (at the reference pose at t0, not moving) or ``on_reference``
            (moving with the reference, wheels rolling without slip).
        offset: ``[dx, dy, dpsi]`` added to the start pose, m, m, rad.
        speed_fraction: if not null, overrides ``start``: the robot starts rolling at this
            fraction of the reference velocity (0: ``rest``, 1: ``on_reference``);
            dimensionless, sweepable.
    """

    start: Text(choices=("rest", "on_reference")) = "rest"
    offset: Triple() = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    speed_fraction: Finite(ge=0, optional=True) = None


_SOLVER_DEFAULTS = {"name": "Rodas5", "linear_solver": "gauss_jordan", "rtol": 1e-6, "atol": 1e-8}


class RobotSolverSection(KindSolverSection):
    """The solver, defaulting for this kind to jaxslip's Rodas5 (Rosenbrock) with
    ``linear_solver: gauss_jordan``, ``rtol 1e-6``, ``atol 1e-8``; any key may be overridden."""

    defaults: ClassVar[dict[str, Any]] = _SOLVER_DEFAULTS


class RobotSweepConfig(SweepConfig):
    """Members (see :class:`~jaxslip.cli.config.SweepConfig`), solved ``chunk_size`` at a time.

    Attributes:
        chunk_size: members per compiled, vmapped solve (the last chunk is padded); the
            run uses ``min(chunk_size, members)``.
    """

    chunk_size: Integer(ge=1, le=1_000_000) = 64


class ClosedLoopConfig(ExperimentConfig):
    """The sections that build a :class:`jaxslip.ClosedLoop` and its start state (shared by
    the kinds that run the robot in closed loop: ``robot``, ``tune_gains``)."""

    model: RobotModelConfig
    controller: ControllerConfig
    reference: registry_field(jaxslip.REFERENCES, "path") = Field(
        description="reference trajectory: {path: NAME, PARAM: VALUE, ...}"
    )
    initial_state: InitialStateConfig = Field(default_factory=InitialStateConfig)


# --------------------------------------------------------------------------------------
# The builder: swept scalars -> ClosedLoop, inside the trace


def _is_number_tree(v: Any) -> bool:
    if isinstance(v, float):
        return True
    if isinstance(v, list | tuple) and v:
        return all(_is_number_tree(x) for x in v)
    return False


class _Recipe(eqx.Module):
    """How to construct one library object: ``target(**kwargs)``; numbers are arrays."""

    target: Callable[..., Any] = eqx.field(static=True)
    rename: tuple[tuple[str, str], ...] = eqx.field(static=True)
    kwargs: dict[str, Any]

    @classmethod
    def of(cls, spec: ModuleSpec) -> _Recipe:
        kwargs: dict[str, Any] = {}
        for key in spec.library_fields():
            v = getattr(spec, key)
            if isinstance(v, ModuleSpec):
                kwargs[key] = cls.of(v)
            elif _is_number_tree(v):
                kwargs[key] = np.asarray(v, dtype=np.float64)
            else:
                kwargs[key] = v  # strings, flags, integers, None: static
        to_lib = tuple((v, k) for k, v in type(spec).rename.items())
        return cls(type(spec).target, to_lib, kwargs)

    def construct(self, prefix: tuple[str, ...], values: Mapping[tuple[str, ...], Any]) -> Any:
        to_lib = dict(self.rename)
        kwargs = {}
        for key, v in self.kwargs.items():
            path = (*prefix, key)
            if isinstance(v, _Recipe):
                v = v.construct(path, values)
            elif path in values:
                v = values[path]
            kwargs[to_lib.get(key, key)] = v
        return self.target(**kwargs)


class RobotBuilder(eqx.Module):
    """``params -> (ClosedLoop, y0)`` for :func:`jaxslip.sweep`: a pure JAX function.

    It holds the base config's numbers as arrays (so the compiled chunk solve takes them
    as inputs and is shared by every config of the same structure) and, on each call,
    constructs the plant, controller and reference with the swept values in place, through
    the same constructors that validated the config.

    Fields:
        sections: a :class:`_Recipe` per section (``model``, ``controller``, ``reference``).
        params: ``(parameter name, config path)`` of each swept value.
        start: ``initial_state.start``.
        offset: ``initial_state.offset``, m, m, rad.
        speed_fraction: ``initial_state.speed_fraction`` (``None``: ``start`` decides).
        t0: start time, s.
    """

    sections: dict[str, _Recipe]
    params: tuple[tuple[str, tuple[str, ...]], ...] = eqx.field(static=True)
    start: str = eqx.field(static=True)
    offset: np.ndarray
    speed_fraction: np.ndarray | None
    t0: np.ndarray

    @classmethod
    def from_config(cls, config: ClosedLoopConfig, params: Mapping[str, str]) -> RobotBuilder:
        """From a validated config; ``params`` maps parameter names to dotted config paths."""
        return cls(
            sections={
                k: _Recipe.of(getattr(config, k)) for k in ("model", "controller", "reference")
            },
            params=tuple((name, tuple(path.split("."))) for name, path in params.items()),
            start=config.initial_state.start,
            offset=np.asarray(config.initial_state.offset, dtype=np.float64),
            speed_fraction=(
                None if (sf := config.initial_state.speed_fraction) is None else np.asarray(sf)
            ),
            t0=np.asarray(config.time.t0, dtype=np.float64),
        )

    def model(self, params: Mapping[str, Any]) -> jaxslip.ClosedLoop:
        values = {path: params[name] for name, path in self.params if name in params}
        parts = {k: r.construct((k,), values) for k, r in self.sections.items()}
        return jaxslip.ClosedLoop(parts["model"], parts["controller"], parts["reference"])

    def __call__(self, params: Mapping[str, Any]):
        model = self.model(params)
        speed = self.speed_fraction
        for name, path in self.params:
            if path == ("initial_state", "speed_fraction"):
                speed = params[name]
        kwargs = {} if speed is None else {"speed_fraction": speed}
        return model, model.initial_state(self.start, offset=self.offset, t0=self.t0, **kwargs)
