"""``fit_dynamics`` (:func:`jaxslip.fit_dynamics`): model parameters fitted through the ODE
solve to a measured run of a single wheel or of the three-omni-wheel robot in open loop.
``model.vehicle`` picks the vehicle: ``single_wheel`` (the default; the keys of the
``single_wheel`` kind's model) or ``omni_robot`` (``jaxslip.OmniRobot``; the keys of the
``robot`` kind's model). Input signals (the wheel's ``torque``, the robot's
``torques.0..2``, N m) may be data columns, turned into ``jaxslip.Sampled`` signals; the
run's time span is the data's time column::

    model:                      # the start model
      vehicle: omni_robot       # single_wheel (default) | omni_robot
      wheel_angles: false
      traction: {model: smooth_piecewise_linear, mu_peak: 0.45, lambda_peak: 0.225}
    initial_state: {}           # {state: value} (others 0, i.e. rest), or from_data: the
                                # measured states at the first sample, the others as given
    data:
      file: data/robot_run.csv
      time_column: t            # s, strictly increasing
      channels: {V1: V1, thetadot1: thetadot1}   # channel: column; null -> every other column
      sigma_columns: {V1: sigma_V1}              # per-sample noise sd columns (optional)
      inputs: {torques: [tau1, tau2, tau3]}      # target: column; a list: torques.0, .1, .2
                                                 # (single wheel: {torque: tau}, N m)
      input_interpolation: linear                # linear | cubic
    params: [curve.mu_peak, curve.lambda_peak]   # dotted paths into the library model
    bounds: {}
    sigma: null                 # a number, or {channel: number}
    method: single              # single | multiple (shooting)
    n_segments: 8               # multiple shooting
    solver: {name: Rodas4, rtol: 1e-8, atol: 1e-10, adjoint: forward}

``solver`` is the ODE solve (default Rodas4 at rtol 1e-8, atol 1e-10 with the forward
adjoint, for accurate sensitivities). A sweep runs one fit per member (e.g. over start
values); the data cannot be swept.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import (
    Field,
    PlainValidator,
    PrivateAttr,
    SerializeAsAny,
    ValidationInfo,
    create_model,
    model_serializer,
    model_validator,
)

import jaxslip
from jaxslip.cli.config import Plan, SolverSection, TimeConfig
from jaxslip.cli.data import DataFile
from jaxslip.cli.errors import Loc, Problem
from jaxslip.cli.experiments._fitting_common import (
    Bounds,
    NameMap,
    Names,
    Sigma,
    _FitConfig,
    _label,
    _status_of,
    _summary_solver,
    _title,
)
from jaxslip.cli.experiments.base import EXPERIMENTS, Experiment, MemberStatus, RunResult
from jaxslip.cli.experiments.closed_loop import RobotModelConfig
from jaxslip.cli.experiments.single_wheel import VEHICLE, SingleWheelModelConfig
from jaxslip.cli.fields import (
    Allowed,
    Finite,
    Flag,
    Integer,
    StrictModel,
    Text,
    _fail,
    _fail_at,
    _got,
)
from jaxslip.cli.specs import ModuleSpec, RegistryRef
from jaxslip.identification import dynamics
from jaxslip.io import runs as runs_io
from jaxslip.io.tables import CsvText, Table

_Wheel = jaxslip.VEHICLE_MODELS[VEHICLE]


__all__ = [
    "FitDynamicsConfig",
    "FitDynamicsData",
    "FitDynamicsExperiment",
    "FitInitialState",
    "FitRobotModelConfig",
    "FitWheelModelConfig",
]

# ======================================================================================
# fit_dynamics

_ROBOT = "omni_robot"
_INTERPOLATIONS = ("linear", "cubic")


def _optional_registry_field(registry: jaxslip.Registry, key: str) -> Any:
    """A :func:`registry_field` that may be left out (``None``)."""
    ref = RegistryRef(registry, key)

    def check(v: Any, info: ValidationInfo) -> ModuleSpec | None:
        return None if v is None else ref.validate(v, info)

    desc = f"null or a mapping with {key!r}: one of {', '.join(registry.names())}"
    return Annotated[
        SerializeAsAny[ModuleSpec] | None,
        PlainValidator(check, json_schema_input_type=dict | None),
        ref,
        Allowed(desc),
    ]


class _VehicleFirst(ModuleSpec):
    """Base of the ``model`` specs of ``fit_dynamics``: ``vehicle`` picks the spec, so it is
    no argument of the library class, and it comes first in the resolved config."""

    @classmethod
    def library_fields(cls) -> Sequence[str]:
        return [k for k in super().library_fields() if k != "vehicle"]

    @model_serializer(mode="wrap")
    def _vehicle_first(self, handler: Any) -> dict[str, Any]:
        out = handler(self)
        return {"vehicle": out.pop("vehicle"), **out}


class FitWheelModelConfig(_VehicleFirst, SingleWheelModelConfig):
    """``model`` of ``fit_dynamics`` for the single wheel (``vehicle: single_wheel``, the
    default): the keys of the ``single_wheel`` kind, where ``torque`` (N m) may instead be a
    data column (``data.inputs: {torque: COLUMN}``).
    """

    vehicle: Text(choices=(VEHICLE,)) = Field(VEHICLE, description="the vehicle model")
    torque: _optional_registry_field(jaxslip.SIGNALS, "signal") = Field(
        None, description="axle torque, N m: {signal: NAME, ...}; null: from data.inputs.torque"
    )


class FitRobotModelConfig(_VehicleFirst, RobotModelConfig):
    """``model`` of ``fit_dynamics`` for the open-loop robot (``vehicle: omni_robot``): the
    keys of the ``robot`` kind's model (:class:`~jaxslip.cli.experiments.robot.
    RobotModelConfig`), building ``jaxslip.OmniRobot``. Its wheel torques (N m) come from
    data columns, ``data.inputs: {torques: [COL1, COL2, COL3]}``; torques not given are 0.
    Only the slipping plant is fitted (the ideal one has no traction to identify).
    """

    vehicle: Text(choices=(_ROBOT,)) = Field(_ROBOT, description="the vehicle model")
    plant: Text(choices=("slip",)) = Field(
        "slip", description="slip (OmniRobot), the only plant fit_dynamics fits"
    )


_MODEL_SPECS: dict[str, type[ModuleSpec]] = {
    VEHICLE: FitWheelModelConfig,
    _ROBOT: FitRobotModelConfig,
}


class _VehicleRef(RegistryRef):
    """The ``model`` section of ``fit_dynamics``: the spec its ``vehicle`` key names
    (default ``single_wheel``), found the same way for validation, for the keys listed in
    error messages and for sweep paths."""

    def spec_for(self, value: Any) -> type[ModuleSpec] | None:
        if not isinstance(value, Mapping):
            return None
        name = value.get(self.key, VEHICLE)
        return _MODEL_SPECS.get(name) if isinstance(name, str) else None

    def validate(self, value: Any, info: ValidationInfo) -> ModuleSpec:
        if isinstance(value, ModuleSpec):
            return value
        allowed = ", ".join(_MODEL_SPECS)
        if not isinstance(value, Mapping):
            raise _fail(f"must be a mapping (vehicle: {allowed}, and its keys), got {_got(value)}")
        spec = self.spec_for(value)
        if spec is None:
            name = value.get(self.key)
            raise _fail_at(
                "model",
                [((self.key,), f"unknown vehicle {_got(name)}; allowed: {allowed}", name)],
            )
        return spec.model_validate(value, context=info.context)


_vehicle_ref = _VehicleRef(jaxslip.VEHICLE_MODELS, "vehicle")
FitModel = Annotated[
    SerializeAsAny[ModuleSpec],
    PlainValidator(_vehicle_ref.validate, json_schema_input_type=dict),
    _vehicle_ref,
    Allowed("a mapping: vehicle (single_wheel, the default, or omni_robot) and its keys"),
]


def _state_units() -> dict[str, str]:
    """State name -> unit of every vehicle ``fit_dynamics`` fits (the names are distinct)."""
    out = dict(zip(_Wheel.state_names, _Wheel.state_units, strict=True))
    robot = jaxslip.OmniRobot(wheel_angles=True)
    out.update(zip(robot.state_names, robot.state_units, strict=True))
    return out


class _InitialStateBase(StrictModel):
    from_data: Flag() = Field(
        False, description="measured states start at their first sample; the others as given"
    )

    @model_validator(mode="before")
    @classmethod
    def _shorthand(cls, data: Any) -> Any:
        if data == "from_data":
            return {"from_data": True}
        if isinstance(data, str):
            raise _fail(
                f"must be a mapping of state names to values, or from_data, got {_got(data)}"
            )
        return data

    @model_serializer(mode="wrap")
    def _given_only(self, handler: Any) -> dict[str, Any]:
        # The other vehicle's states stay null; the resolved config lists only this one's.
        out = handler(self)
        return {k: v for k, v in out.items() if v is not None and k != "from_data"} | (
            {"from_data": True} if self.from_data else {}
        )

    def given(self) -> dict[str, float]:
        """The states given a value, by name."""
        return {
            k: getattr(self, k)
            for k in type(self).model_fields
            if k != "from_data" and getattr(self, k) is not None
        }


FitInitialState = create_model(
    "FitInitialState",
    __base__=_InitialStateBase,
    __doc__="""``initial_state`` of ``fit_dynamics``: the known state at the first sample time.

    A mapping of the vehicle's state names to values in the states' units (states left out
    are 0, i.e. rest), or ``from_data`` (the same as ``{from_data: true}``): the states
    that are data channels start at their first measured sample, the others at the values
    given (default 0).
    """,
    **{
        name: (Finite(unit=unit, optional=True), Field(None, description=f"initial {name}, {unit}"))
        for name, unit in _state_units().items()
    },
)


def _input_map(v: Any) -> dict[str, str | list[str]]:
    desc = "a mapping from input targets (torque, torques.0, ...) to columns, or lists of columns"
    if not isinstance(v, Mapping):
        raise _fail(f"must be {desc}, got {_got(v)}")
    bad = []
    for k, c in v.items():
        if not isinstance(k, str) or not k:
            bad.append(((str(k),), "an input target must be a non-empty string", k))
        elif isinstance(c, list):
            if not c:
                bad.append(((k,), "must be a non-empty list of column names", c))
            bad += [
                ((k, i), f"must be a column name (a string), got {_got(x)}", x)
                for i, x in enumerate(c)
                if not isinstance(x, str) or not x
            ]
        elif not isinstance(c, str) or not c:
            bad.append(((k,), f"must be a column name or a list of them, got {_got(c)}", c))
    if bad:
        raise _fail_at("inputs", bad)
    return {k: list(c) if isinstance(c, list) else c for k, c in v.items()}


InputMap = Annotated[
    dict[str, str | list[str]],
    PlainValidator(_input_map),
    Allowed("a mapping from input targets to columns (a list: TARGET.0, TARGET.1, ...)"),
]


class FitDynamicsData(DataFile):
    """The measured run of ``fit_dynamics``: a time column, channel columns and input columns.

    Attributes:
        file, sha256: see :class:`~jaxslip.cli.data.DataFile`.
        time_column: sample times, s, strictly increasing; the run starts at the first.
        channels: channel -> column, channels being the model's states (single wheel:
            ``x``, ``v``, ``theta``, ``thetadot``; robot: ``V1``, ``psidot``,
            ``thetadot1``, ...) or derived outputs (``slip``, ``mu``, ``slip1``,
            ``traction1``, ...); null: every column besides the time, sigma and input
            columns, each named as a channel.
        sigma_columns: channel -> column of its per-sample noise standard deviation (in the
            channel's unit, > 0).
        inputs: input target -> column: the model's input signals taken from the data
            (single wheel: ``torque``; robot: ``torques.0``, ``torques.1``, ``torques.2``,
            N m), each a ``jaxslip.Sampled`` signal through the column's samples (held at
            the end values outside the data's time span). A list of columns stands for
            ``TARGET.0``, ``TARGET.1``, ... (``torques: [tau1, tau2, tau3]``).
        input_interpolation: ``linear`` (exact for piecewise-linear inputs sampled at
            their corners; the solver steps onto every sample) or ``cubic`` (C1 Hermite).
    """

    time_column: Text() = "time"
    channels: NameMap | None = None
    sigma_columns: NameMap = Field(default_factory=dict)
    inputs: InputMap = Field(default_factory=dict)
    input_interpolation: Text(choices=_INTERPOLATIONS) = "linear"
    _auto_channels: bool = PrivateAttr(False)
    _columns: Any = PrivateAttr(None)  # the library's RunColumns, once read

    def input_columns(self) -> dict[str, tuple[str, tuple[str | int, ...]]]:
        """Input target -> (column, its config location below ``data``), lists expanded."""
        return dict(self._columns.inputs)

    def read(self, text: CsvText) -> Table:
        cols = runs_io.read_columns(
            text,
            time_column=self.time_column,
            channels=self.channels,
            sigma_columns=self.sigma_columns,
            inputs=self.inputs,
        )
        self._columns = cols
        self._auto_channels = cols.auto_channels
        self.channels = cols.channels  # the resolved config records the channels read
        return cols.table

    @property
    def times(self) -> np.ndarray:
        return self.table[self.time_column]

    def series(self) -> dict[str, np.ndarray]:
        """channel -> measured values."""
        return self._columns.series()

    def input_signals(self) -> dict[str, jaxslip.Sampled]:
        """Input target -> the ``jaxslip.Sampled`` signal through its column's samples."""
        return self._columns.input_signals(self.input_interpolation)


_DYN_SOLVER_DEFAULTS = {"name": "Rodas4", "rtol": 1e-8, "atol": 1e-10, "adjoint": "forward"}


class FitDynamicsSolverSection(SolverSection):
    """The ODE solve of the fit, defaulting to Rodas4 at rtol 1e-8, atol 1e-10 with the
    ``forward`` adjoint (forward-mode Jacobian: few unknowns, many residuals); parameter
    gradients are only as accurate as the solve. Any key may be overridden."""

    @model_validator(mode="before")
    @classmethod
    def _fit_defaults(cls, data: Any) -> Any:
        if isinstance(data, Mapping):
            return {**_DYN_SOLVER_DEFAULTS, **data}
        return data


class FitDynamicsConfig(_FitConfig):
    """Config of the ``fit_dynamics`` experiment kind (see the module docstring).

    Attributes:
        model: the start model (its values are the start): ``vehicle: single_wheel`` (the
            default; the ``single_wheel`` kind's keys, :class:`FitWheelModelConfig`) or
            ``vehicle: omni_robot`` (the ``robot`` kind's model keys,
            :class:`FitRobotModelConfig`).
        initial_state: the known initial state at the first sample time
            (:class:`FitInitialState`).
        data: :class:`FitDynamicsData`.
        params: dotted paths of the fitted leaves of the library model
            (``curve.mu_peak``, ``inertia``, ``torque.peak``, ``wheel_loads``, ...).
        bounds: ``{path: [lo, hi]}``, null for no bound; without bounds a positive
            parameter is fitted in log (stays positive).
        sigma: noise standard deviation: a number for every channel, or ``{channel:
            number}`` (channel units); channels with neither this nor a sigma column are
            normalised by their data's RMS and the noise variance is estimated.
        method: ``single`` or ``multiple`` shooting.
        n_segments: multiple-shooting segments (2 .. samples - 1).
        continuity_weight: weight of the scaled continuity residuals (multiple shooting).
        max_steps, rtol, atol: Levenberg-Marquardt step budget and tolerances.
        solver: the ODE solve (:class:`FitDynamicsSolverSection`).

    After validation, :attr:`plant` is the start model with the data's input signals in
    place and :attr:`y0` the initial state vector.
    """

    unused_keys: ClassVar = {"time": "the run's time span is the data's time column"}
    plot_names: ClassVar[tuple[str, ...]] = ("fit",)
    default_plots: ClassVar[tuple[str, ...]] = ("fit",)

    experiment: Literal["fit_dynamics"]
    model: FitModel = Field(description="the start model: {vehicle: NAME, KEY: VALUE, ...}")
    initial_state: FitInitialState = Field(default_factory=FitInitialState)
    data: FitDynamicsData
    params: Names = Field(description="dotted paths into the model, e.g. curve.mu_peak")
    bounds: Bounds = Field(default_factory=dict, description="{path: [lo, hi]}")
    sigma: Sigma = Field(None, description="noise sd: a number or {channel: number}")
    method: Text(choices=("single", "multiple")) = "single"
    n_segments: Integer(ge=2, le=100_000) = 8
    continuity_weight: Finite(gt=0) = 100.0
    max_steps: Integer(ge=1, le=1_000_000) = 100
    rtol: Finite(gt=0) = 1e-8
    atol: Finite(gt=0) = 1e-8
    solver: FitDynamicsSolverSection = Field(
        default_factory=lambda: FitDynamicsSolverSection.model_validate({})
    )
    _plant: Any = PrivateAttr(None)
    _y0: Any = PrivateAttr(None)

    @property
    def plant(self) -> Any:
        """The start model with the data's input signals in place."""
        assert self._plant is not None, "the config was not validated"
        return self._plant

    @property
    def y0(self) -> np.ndarray:
        """The initial state at the first sample time, in ``plant.state_names`` order."""
        return self._y0

    @property
    def vehicle(self) -> str:
        return self.model.vehicle

    def _place_inputs(self, problems: list) -> Any:
        """The model with the data's input signals in place; unknown targets -> problems."""
        plant = self.model.module
        columns = self.data.input_columns()
        try:
            plant = runs_io.place_inputs(
                plant, self.data.input_signals(), {t: k for t, (_, k) in columns.items()}
            )
        except runs_io.RunFormatError as e:
            problems += [(("data", *p.key), p.message, p.value) for p in e.problems]
        if self.vehicle == VEHICLE:
            if self.model.torque is None and "torque" not in columns:
                problems.append(
                    (
                        ("model", "torque"),
                        "missing: the axle torque, N m: {signal: NAME, ...}, or a data column "
                        "(data.inputs: {torque: COLUMN})",
                        None,
                    )
                )
            elif self.model.torque is not None and "torque" in columns:
                problems.append(
                    (
                        ("data", *columns["torque"][1]),
                        "the torque is given by model.torque too; give one of the two",
                        None,
                    )
                )
        return plant

    def _initial_vector(self, plant: Any, problems: list) -> np.ndarray:
        """``y0`` from ``initial_state``; fills in the resolved config's values."""
        states = tuple(plant.state_names)
        init = self.initial_state
        first = {ch: float(x[0]) for ch, x in self.data.series().items()}
        try:
            y0 = runs_io.initial_state(
                plant, init.given(), from_data=init.from_data, first_samples=first
            )
        except runs_io.RunFormatError as e:
            problems += [(p.key, p.message, p.value) for p in e.problems]
            y0 = np.zeros(len(states))
        for i, name in enumerate(states):
            if getattr(init, name) is None and not (init.from_data and name in first):
                setattr(init, name, float(y0[i]))  # recorded in the resolved config
        return y0

    @model_validator(mode="after")
    def _check_fit(self) -> FitDynamicsConfig:
        problems: list[tuple[Loc, str, Any]] = []
        plant = self._place_inputs(problems)
        problems += dynamics.param_problems(
            plant, self.params, self.bounds, inputs=list(self.data.input_columns())
        )
        for p in runs_io.channel_problems(
            plant,
            list(self.data.channels or {}),
            auto=self.data._auto_channels,
            path=self.data.path,
        ):
            problems.append((("data", *p.key), p.message, p.value))
        try:
            self.sigma_argument()
        except runs_io.RunFormatError as e:
            problems += [(p.key, p.message, p.value) for p in e.problems]
        y0 = self._initial_vector(plant, problems)
        n = self.data.table.n_rows
        if self.method == "multiple" and self.n_segments > n - 1:
            problems.append((("n_segments",), f"must be <= samples - 1 = {n - 1}", self.n_segments))
        if problems:
            raise _fail_at("fit_dynamics", problems)
        self._plant, self._y0 = plant, y0
        t = self.data.times
        self.time = TimeConfig.model_construct(t0=float(t[0]), t1=float(t[-1]), n_save=int(n))
        return self

    def sigma_argument(self) -> dict[str, Any] | float | None:
        """``sigma`` of :func:`jaxslip.fit_dynamics`: scalars and per-sample columns."""
        return runs_io.noise_levels(
            list(self.data.channels or {}), self.sigma, self.data._columns.sigma_series()
        )


@dataclasses.dataclass
class _DynPrepared:
    ts: np.ndarray
    series: dict[str, np.ndarray]
    inputs: dict[str, np.ndarray]


@EXPERIMENTS.register("fit_dynamics")
class FitDynamicsExperiment(Experiment):
    """Single-wheel or open-loop robot parameters fitted to a measured run through the ODE
    (jaxslip.fit_dynamics)."""

    name: ClassVar[str] = "fit_dynamics"
    Config: ClassVar = FitDynamicsConfig
    sweepable: ClassVar[tuple[str, ...]] = (
        "model",
        "initial_state",
        "params",
        "bounds",
        "sigma",
        "method",
        "n_segments",
        "continuity_weight",
    )
    plots: ClassVar[dict[str, str]] = {
        "fit": "per channel the data, the start model's run and the fitted run, with "
        "residuals; the start and fitted traction curves over the visited slips",
    }

    def reserved_names(self, config: Any) -> set[str]:
        channels = set(config.plant.trajectory_units())
        prefixed = {f"{p}_{c}" for p in ("data", "start") for c in channels}
        inputs = {dynamics.input_variable(t) for t in config.data.input_columns()}
        return {*super().reserved_names(config), *channels, *prefixed, *inputs}

    def prepare(self, plan: Plan) -> _DynPrepared:
        # The members' runs share one dataset: the same vehicle and states for all.
        first = plan.members[0].config
        for m in plan.members[1:]:
            if m.config.plant.trajectory_units() != first.plant.trajectory_units():
                raise plan.error(
                    [
                        Problem(
                            ("model",),
                            f"sweep member {plan.label(m)} has other states or outputs than "
                            f"member {plan.label(plan.members[0])} (vehicle "
                            f"{m.config.vehicle} vs {first.vehicle}); the members must "
                            "share the vehicle and its states",
                        )
                    ]
                )
        data = first.data
        inputs = {t: data.table[c] for t, (c, _) in data.input_columns().items()}
        return _DynPrepared(data.times, data.series(), inputs)

    def run(self, plan: Plan, prepared: _DynPrepared, reporter: Any) -> RunResult:

        ts = prepared.ts
        n = len(plan.members)
        fits: list[Any] = []
        errors: list[str | None] = []
        method = plan.config.method
        with reporter.stage(
            "fit",
            f"fitting {n} member{'s' * (n != 1)} through the ODE ({method} shooting, "
            f"{plan.config.solver.name}; the first fit compiles)",
        ):
            for member in reporter.progress(plan.members, "fitting"):
                cfg = member.config
                try:
                    fit = jaxslip.fit_dynamics(
                        cfg.plant,
                        ts,
                        prepared.series,
                        params=cfg.params,
                        bounds={k: tuple(b) for k, b in cfg.bounds.items()} or None,
                        sigma=cfg.sigma_argument(),
                        y0=cfg.y0,
                        method=cfg.method,
                        n_segments=cfg.n_segments,
                        continuity_weight=cfg.continuity_weight,
                        config=cfg.solver.config,
                        max_steps=cfg.max_steps,
                        rtol=cfg.rtol,
                        atol=cfg.atol,
                        progress=reporter.info if reporter.verbose else None,
                    )
                except ValueError as e:
                    fit, err = None, str(e)
                else:
                    err = None
                fits.append(fit)
                errors.append(err)

        with reporter.stage("simulate", "simulating the start and fitted models on the data"):
            runs = [
                dynamics.fitted_runs(
                    m.config.plant, f, ts, m.config.y0, config=m.config.solver.config
                )
                for m, f in zip(plan.members, fits, strict=True)
            ]

        metrics, defs = dynamics.metric_table(fits, list(prepared.series))
        statuses, extra = [], []
        for member, fit, err, run in zip(plan.members, fits, errors, runs, strict=True):
            cfg = member.config
            if fit is None:
                statuses.append(MemberStatus(ok=False, result="error", message=err or ""))
                extra.append({"fit": {"error": err}})
                continue
            statuses.append(_status_of(fit.success, fit.status))
            state = dict(zip(cfg.plant.state_names, (float(x) for x in cfg.y0), strict=True))
            fit_record = fit.to_dict(start=cfg.plant) | {"simulation_ok": run["ok"]}
            extra.append({"fit": fit_record, "initial_state": state})

        cfg = plan.config
        columns = cfg.data.input_columns()
        ds = dynamics.fits_dataset(
            [m.config.plant for m in plan.members],
            fits,
            ts,
            prepared.series,
            [m.config.y0 for m in plan.members],
            inputs=prepared.inputs,
            input_columns={t: columns[t][0] for t in prepared.inputs},
            runs=runs,
        )
        ds = ds.assign_coords(plan.sweep_coords())
        ds.attrs.update(name=cfg.name, experiment=self.name, vehicle_model=cfg.vehicle)
        return RunResult(
            dataset=ds,
            members=statuses,
            metrics=metrics,
            metric_definitions=defs,
            extra={
                "member_extra": extra,
                "data": {
                    **cfg.data.describe(),
                    "channels": cfg.data.channels,
                    "inputs": {t: c for t, (c, _) in columns.items()},
                    "input_interpolation": cfg.data.input_interpolation,
                },
                "vehicle": cfg.vehicle,
                "solver": {
                    "ode": cfg.solver.model_dump(),
                    **_summary_solver(cfg, ("method", "n_segments", "max_steps", "rtol", "atol")),
                },
            },
            context={"fits": fits, "channels": list(prepared.series), "runs": runs},
        )

    def plot(self, name: str, plan: Plan, result: RunResult, path: Path, dpi: int) -> None:
        if name != "fit":  # pragma: no cover - names are validated in the config
            raise ValueError(f"unknown plot {name!r}")
        from jaxslip.plot.dynamics import fit as draw

        ds = result.dataset
        chans = result.context["channels"]
        fig = draw(
            result.context["fits"],
            [m.config.plant for m in plan.members],
            ds["time"].values,
            {c: ds[f"data_{c}"].values for c in chans},
            labels=[_label(plan, k).removesuffix(": ") for k in range(len(plan.members))],
            errors=[st.message for st in result.members],
            title=_title(plan, "data, start (dashed), fit (solid)"),
            runs=result.context["runs"],
        )
        fig.savefig(path, dpi=dpi)  # the format from the suffix (output.format)
