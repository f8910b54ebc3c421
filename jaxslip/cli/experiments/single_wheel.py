"""Experiment kind ``single_wheel``: the wheel of Balakrishna & Ghosal under an axle torque.

Config (besides the common ``name``, ``time``, ``solver``, ``sweep``, ``output``)::

    model:
      mass: 2.0          # kg
      radius: 0.3        # m
      inertia: null      # kg m^2; null -> M r^2 / 2
      normal_load: null  # N; null -> M g
      slip_eps: 0.01     # rad/s
      gravity: 9.80665   # m/s^2 (only used for the default normal_load)
      traction: {model: piecewise_linear, mu_peak: 0.3}     # any jaxslip.TRACTION_CURVES
      torque: {signal: trapezoid, peak: 2.0, ...}           # any jaxslip.SIGNALS, N m
    initial_state: {x: 0, v: 0, theta: 0, thetadot: 0}     # m, m/s, rad, rad/s

All members are solved in one ``jaxslip.simulate_batch`` call. Key figures per member:
``peak_abs_slip``, ``final_v_over_r_thetadot``, ``time_beyond_peak_s``,
``max_deviation_from_rolling_rad_s`` and a few more (see ``METRIC_DEFINITIONS``). The plot
``fig4`` draws the four panels of Fig. 4 of the paper.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field

import jaxslip
from jaxslip.cli.config import ExperimentConfig, Plan, state_spec
from jaxslip.cli.errors import Problem
from jaxslip.cli.experiments.base import EXPERIMENTS, Experiment, MemberStatus, RunResult
from jaxslip.cli.fields import Finite
from jaxslip.cli.specs import ModuleSpec, registry_field
from jaxslip.simulation.metrics import WHEEL_METRIC_DEFINITIONS, wheel_run_metrics

__all__ = [
    "SingleWheelConfig",
    "SingleWheelExperiment",
    "SingleWheelModelConfig",
    "plot_fig4",
]

VEHICLE = "single_wheel"
"""Name of the vehicle model in ``jaxslip.VEHICLE_MODELS``."""

_Wheel = jaxslip.VEHICLE_MODELS[VEHICLE]


class SingleWheelModelConfig(ModuleSpec):
    """The wheel: builds ``jaxslip.VEHICLE_MODELS["single_wheel"]`` (``jaxslip.SingleWheel``).

    Attributes:
        mass: wheel mass ``M_w``, kg (paper: 2.0).
        radius: wheel radius ``r``, m (paper: 0.30).
        inertia: ``J_w``, kg m^2; null -> ``M_w r^2 / 2`` (not given in the paper).
        normal_load: ``N``, N; null -> ``M_w g`` (not given in the paper).
        slip_eps: slip regularisation, rad/s.
        gravity: ``g``, m/s^2, for the default ``normal_load``.
        traction: the traction curve, ``{model: NAME, ...}`` from ``jaxslip.TRACTION_CURVES``.
        torque: the axle torque, N m, ``{signal: NAME, ...}`` from ``jaxslip.SIGNALS``.
    """

    target: ClassVar = _Wheel
    rename: ClassVar = {"curve": "traction"}

    mass: Finite(gt=0, unit="kg") = Field(2.0, description="wheel mass M_w, kg")
    radius: Finite(gt=0, unit="m") = Field(0.3, description="wheel radius r, m")
    inertia: Finite(gt=0, unit="kg m^2", optional=True) = Field(
        None, description="J_w, kg m^2; null -> M_w r^2 / 2"
    )
    normal_load: Finite(ge=0, unit="N", optional=True) = Field(
        None, description="N, N; null -> M_w g"
    )
    slip_eps: Finite(gt=0, unit="rad/s") = Field(
        jaxslip.tires.slip.DEFAULT_SLIP_EPS, description="slip regularisation, rad/s"
    )
    gravity: Finite(gt=0, unit="m/s^2") = Field(
        jaxslip.vehicles.STANDARD_GRAVITY, description="g, m/s^2 (for the default normal_load)"
    )
    traction: registry_field(jaxslip.TRACTION_CURVES, "model") = Field(
        description="traction curve: {model: NAME, PARAM: VALUE, ...}"
    )
    torque: registry_field(jaxslip.SIGNALS, "signal") = Field(
        description="axle torque, N m: {signal: NAME, PARAM: VALUE, ...}"
    )


class SingleWheelConfig(ExperimentConfig):
    """Config of the ``single_wheel`` experiment kind."""

    plot_names: ClassVar[tuple[str, ...]] = ("fig4",)
    default_plots: ClassVar[tuple[str, ...]] = ("fig4",)

    experiment: Literal["single_wheel"]
    model: SingleWheelModelConfig
    initial_state: state_spec(_Wheel) = Field(default_factory=state_spec(_Wheel))


@dataclasses.dataclass
class _Prepared:
    models: Any  # the members' wheels, stacked along a leading axis
    y0: np.ndarray  # (members, 4)
    modules: list[Any]


@EXPERIMENTS.register("single_wheel")
class SingleWheelExperiment(Experiment):
    """A single wheel with slip (``jaxslip.SingleWheel``), members solved in one vmapped call."""

    name: ClassVar[str] = "single_wheel"
    Config: ClassVar = SingleWheelConfig
    plots: ClassVar[dict[str, str]] = {
        "fig4": "2x2 panels after Fig. 4 of Balakrishna & Ghosal: slip(t), v/r vs "
        "thetadot with the ideal-rolling line, torque(t), mu vs slip on the curve",
    }

    def reserved_names(self, config: ExperimentConfig) -> set[str]:
        outputs = set(_Wheel().output_units())
        return {*super().reserved_names(config), *_Wheel.state_names, *outputs, "num_steps"}

    def prepare(self, plan: Plan) -> _Prepared:
        modules = [m.config.model.module for m in plan.members]
        try:
            models = jaxslip.stack_models(modules)
        except ValueError as e:
            raise plan.error(
                [
                    Problem(
                        ("sweep",),
                        f"the members cannot be solved in one vmapped call ({e}): a swept "
                        "value changes a model's type, a static option or an array length; "
                        "sweep only values that keep the model's structure",
                    )
                ]
            ) from None
        y0 = np.stack([m.config.initial_state.vector() for m in plan.members])
        return _Prepared(models, y0, modules)

    def run(self, plan: Plan, prepared: _Prepared, reporter: Any) -> RunResult:
        import jax

        cfg = plan.config
        n = len(plan.members)
        solver = cfg.solver
        with reporter.stage(
            "solve",
            f"solving {n} member{'s' * (n != 1)} in one vmapped call ({solver.name}, "
            f"rtol {solver.rtol:g}, atol {solver.atol:g}; the first call compiles)",
        ):
            sol = jaxslip.simulate_batch(
                prepared.models,
                prepared.y0,
                t0=cfg.time.t0,
                t1=cfg.time.t1,
                n_save=cfg.time.n_save,
                config=solver.config,
                progress=reporter.interactive,  # diffrax's tqdm bar over time, on a terminal
            )
            jax.block_until_ready(sol.ys)
        names = np.asarray(sol.status_names())
        codes = np.asarray(sol.result_codes())
        with reporter.stage("outputs", "evaluating derived outputs"):
            ds = sol.to_xarray(prepared.models)
            metrics = wheel_run_metrics(sol, prepared.models, ds)
        if not (codes == 0).any():  # no member saved the grid (a failed one's may be inf)
            ds = ds.assign_coords(time=np.linspace(cfg.time.t0, cfg.time.t1, cfg.time.n_save))
            ds["time"].attrs["units"] = "s"
        failures = {f["member"]: f["message"] for f in sol.failures()}
        steps = {
            "num_steps": np.asarray(sol.num_steps),
            "num_accepted_steps": np.asarray(sol.num_accepted_steps),
            "num_rejected_steps": np.asarray(sol.num_rejected_steps),
        }
        ds = ds.assign_coords(plan.sweep_coords())
        ds.attrs.update(name=cfg.name, experiment=self.name, vehicle_model=VEHICLE)

        statuses, extra = [], []
        for k in range(n):
            ok = bool(codes[k] == 0)
            statuses.append(
                MemberStatus(
                    ok=ok,
                    result=str(names[k]),
                    message=failures.get(k, ""),
                    stats={key: int(val[k]) for key, val in steps.items()},
                )
            )
            extra.append({"effective_parameters": prepared.modules[k].effective_parameters()})
        return RunResult(
            dataset=ds,
            members=statuses,
            metrics=metrics,
            metric_definitions=dict(WHEEL_METRIC_DEFINITIONS),
            extra={"member_extra": extra},
            context={"solution": sol, "models": prepared.models},
        )

    def plot(self, name: str, plan: Plan, result: RunResult, path: Path, dpi: int) -> None:
        if name == "fig4":
            plot_fig4(plan, result, path, dpi)
        else:  # pragma: no cover - names are validated in the config
            raise ValueError(f"unknown plot {name!r}")


def plot_fig4(plan: Plan, result: RunResult, path: Path, dpi: int = 150) -> None:
    """The four panels of Fig. 4 of Balakrishna & Ghosal (:func:`jaxslip.plot.wheel.fig4`),
    one colour per member, saved as a PNG."""
    from jaxslip.plot.wheel import fig4

    title = plan.config.name
    desc = plan.config.description.strip().splitlines()
    if desc and len(desc[0]) <= 90:
        title += f": {desc[0]}"
    labels = [plan.label(m) for m in plan.members]
    fig = fig4(result.context["solution"], result.context["models"], member_labels=labels,
               title=title)  # fmt: skip
    fig.savefig(path, dpi=dpi)  # the format from the suffix (output.format)
