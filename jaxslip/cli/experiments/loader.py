"""Experiment kinds of the unsprung backhoe loader (:mod:`jaxslip.vehicles.loader`).

* ``loader_ride``: a ride at one speed with the bucket loads of ``ride.payloads_kg`` over
  the ISO 8608 road realisations of ``road.seeds``, each beside its smooth-road twin; plots
  ``fig5`` (rear wheels' normalised dynamic pressure), ``fig6`` (front wheels), ``fig7``
  (speed over the smooth-road speed), after the loader paper.
* ``loader_speed_sweep``: the same for every speed of ``ride.speeds_kmh``, all rides in one
  compiled solve (ride after ride with ``solver.group_size: 1``); per speed and load: the
  time fraction with a wheel off the ground per axle and the mean speed loss; plots
  ``liftoff`` and ``speed_loss``.
* ``loader_optimise``: :func:`jaxslip.identification.loader_opt.optimise_loader` over the
  parameters of ``optimise.parameters`` (with bounds), then the rides before and after
  (:func:`~jaxslip.identification.loader_opt.compare_rides`); plots ``history`` and
  ``before_after``.

Common sections (besides ``name``, ``time``, ``solver``, ``output``)::

    machine: {c1: 7.676e5, c2: 1.383e6, delta: 0.2, f1: 0.03, f2: 0.03, mu_max: 0.7,
              s_kr: 0.15, mu_max_lateral: 0.6, s_kr_lateral: 0.3, ballast_mass: 0,
              ballast_x: -1.9491, wheel_inertia: 40, beta: 20}
    road: {road_class: D, seeds: [0], num_waves: 96, fade_in: 5.0, start: 2.0}

The members of these kinds are the rides themselves (no ``sweep`` section).
"""

from __future__ import annotations

import abc
import dataclasses
from pathlib import Path
from typing import Any, ClassVar, Literal

from pydantic import Field

import jaxslip
from jaxslip.cli.config import ExperimentConfig, KindSolverSection, Plan
from jaxslip.cli.experiments.base import EXPERIMENTS, Experiment, MemberStatus, RunResult
from jaxslip.cli.fields import Finite, Integer, StrictModel, Text
from jaxslip.identification import loader_opt
from jaxslip.identification.loader_opt import OPT_PARAMETERS, ride_too_short
from jaxslip.io.store import append_jsonl
from jaxslip.vehicles.roads import ISO8608_GD0

__all__ = [
    "LoaderMachineConfig",
    "LoaderRoadConfig",
    "LoaderRideConfig",
    "LoaderSweepConfig",
    "LoaderOptimiseConfig",
    "LoaderRideExperiment",
    "LoaderSpeedSweepExperiment",
    "LoaderOptimiseExperiment",
]


class LoaderMachineConfig(StrictModel):
    """The machine's parameters that differ from the paper's (see ``jaxslip.BackhoeLoader``).

    Attributes:
        c1, c2: radial tire stiffness per wheel, front and rear, N/m (paper 7.676e5, 1.383e6).
        delta: dissipation coefficient of eq. (14) (paper 0.2).
        f1, f2: rolling-resistance factors of eq. (13) (paper 0.03).
        mu_max, s_kr: bi-parametric longitudinal adhesion curve, eq. (17)-(18).
        mu_max_lateral, s_kr_lateral: the same curve for the lateral slip, eq. (20).
        ballast_mass: ballast mass, kg.
        ballast_x: the ballast's body-frame x, m.
        wheel_inertia: ``J_a``, kg m^2.
        beta: ``J_theta / J_a`` (eq. (11)).
    """

    c1: Finite(gt=0, unit="N/m") = 7.676e5
    c2: Finite(gt=0, unit="N/m") = 1.383e6
    delta: Finite(ge=0, le=1) = 0.2
    f1: Finite(ge=0, le=0.5) = 0.03
    f2: Finite(ge=0, le=0.5) = 0.03
    mu_max: Finite(gt=0, le=2) = 0.7
    s_kr: Finite(gt=0, le=1) = 0.15
    mu_max_lateral: Finite(gt=0, le=2) = 0.6
    s_kr_lateral: Finite(gt=0, le=1) = 0.3
    ballast_mass: Finite(ge=0, le=5000, unit="kg") = 0.0
    ballast_x: Finite(ge=-5, le=5, unit="m") = -1.9491
    wheel_inertia: Finite(gt=0, unit="kg m^2") = 40.0
    beta: Finite(ge=2) = 20.0

    def params(self) -> dict[str, Any]:
        """Keyword arguments of ``jaxslip.BackhoeLoader``."""
        from jaxslip.tires.traction import BiParametric

        return {
            "c1": self.c1,
            "c2": self.c2,
            "delta": self.delta,
            "f1": self.f1,
            "f2": self.f2,
            "traction": BiParametric(mu_max=self.mu_max, s_kr=self.s_kr),
            "lateral": BiParametric(mu_max=self.mu_max_lateral, s_kr=self.s_kr_lateral),
            "ballast_mass": self.ballast_mass,
            "ballast_position": (self.ballast_x, 0.0, 0.0),
            "wheel_inertia": self.wheel_inertia,
            "beta": self.beta,
        }


class LoaderRoadConfig(StrictModel):
    """The road: ISO 8608 realisations (``jaxslip.vehicles.roads.iso8608_road``).

    Attributes:
        road_class: ISO 8608 class A..H.
        seeds: one road realisation per seed (uncorrelated left and right tracks).
        num_waves: sinusoids per track.
        fade_in: smooth fade-in length of the roughness, m.
        start: the road is level up to this ``x``, m; the machine's centre starts at 0
            and its front wheels about 1 m ahead, which must start on the level (>= 1.5).
    """

    road_class: Text(choices=tuple(ISO8608_GD0)) = "D"
    seeds: list[Integer(ge=0)] = Field(default_factory=lambda: [0], min_length=1)
    num_waves: Integer(ge=4, le=2000) = 96
    fade_in: Finite(gt=0, unit="m") = 5.0
    start: Finite(ge=1.5, le=1000, unit="m") = 2.0


class LoaderSolver(KindSolverSection):
    """The solver; defaults for the loader: Rodas5, rtol 1e-5, forward-mode solves."""

    defaults: ClassVar[dict[str, Any]] = {
        "name": "Rodas5",
        "rtol": 1e-5,
        "atol": 1e-7,
        "max_steps": 200_000,
        "adjoint": "forward",
    }


Speed = Finite(gt=0, le=40, unit="km/h")
Payload = Finite(ge=0, le=4000, unit="kg")


class RideSection(StrictModel):
    """The ride.

    Attributes:
        speed_kmh: target speed, km/h (sets the gear ratio).
        alpha: fuel dose (0.6 .. 1).
        payloads_kg: bucket loads, kg: one ride each.
    """

    speed_kmh: Speed = 20.0
    alpha: Finite(ge=0.6, le=1.0) = 1.0
    payloads_kg: list[Payload] = Field(default_factory=lambda: [0.0, 2000.0], min_length=1)


class SweepRideSection(StrictModel):
    """The sweep.

    Attributes:
        speeds_kmh: target speeds, km/h.
        alpha: fuel dose (0.6 .. 1).
        payloads_kg: bucket loads, kg: rides at every speed for each.
    """

    speeds_kmh: list[Speed] = Field(
        default_factory=lambda: [5.0, 10.0, 15.0, 20.0, 25.0, 30.0], min_length=1
    )
    alpha: Finite(ge=0.6, le=1.0) = 1.0
    payloads_kg: list[Payload] = Field(default_factory=lambda: [0.0, 2000.0], min_length=1)


class _LoaderBase(ExperimentConfig):
    machine: LoaderMachineConfig = Field(default_factory=LoaderMachineConfig)
    road: LoaderRoadConfig = Field(default_factory=LoaderRoadConfig)
    solver: LoaderSolver = Field(default_factory=LoaderSolver)


class LoaderRideConfig(_LoaderBase):
    """Config of ``loader_ride``."""

    plot_names: ClassVar[tuple[str, ...]] = ("fig5", "fig6", "fig7")
    default_plots: ClassVar[tuple[str, ...]] = ("fig5", "fig6", "fig7")
    experiment: Literal["loader_ride"]
    ride: RideSection = Field(default_factory=RideSection)


class LoaderSweepConfig(_LoaderBase):
    """Config of ``loader_speed_sweep``."""

    plot_names: ClassVar[tuple[str, ...]] = ("liftoff", "speed_loss")
    default_plots: ClassVar[tuple[str, ...]] = ("liftoff", "speed_loss")
    experiment: Literal["loader_speed_sweep"]
    ride: SweepRideSection = Field(default_factory=SweepRideSection)


class Bound(StrictModel):
    """Search interval of one parameter, and optionally its start value.

    Attributes:
        lower: the interval's lower end, in the parameter's unit.
        upper: the interval's upper end.
        initial: the start value; null: the machine's value.
    """

    lower: Finite()
    upper: Finite()
    initial: Finite(optional=True) = None


class OptimiseSection(StrictModel):
    """The optimisation (see ``jaxslip.identification.loader_opt.optimise_loader``).

    Attributes:
        parameters: name -> ``{lower, upper, initial}``; names: c1, c2, delta,
            ballast_mass, ballast_x, speed_kmh, alpha.
        weights: ``{acc, pitch, liftoff, speed}`` of the objective.
        optimizer: an optax optimiser name.
        learning_rate: the optimiser's step size (the parameters are scaled to their
            intervals).
        steps: evaluations of the objective and its gradient.
        gradient: ``reverse`` (adjoint) or ``forward`` (jacfwd).
        speed_kmh, alpha, payload_kg: the ride's operating point.
    """

    parameters: dict[Text(choices=tuple(OPT_PARAMETERS)), Bound] = Field(min_length=1)
    weights: dict[Text(choices=("acc", "pitch", "liftoff", "speed")), Finite(ge=0)] = Field(
        default_factory=dict
    )
    optimizer: Text() = "adam"
    learning_rate: Finite(gt=0) = 0.1
    steps: Integer(ge=1, le=1000) = 10
    gradient: Text(choices=("reverse", "forward")) = "reverse"
    speed_kmh: Speed = 20.0
    alpha: Finite(ge=0.6, le=1.0) = 1.0
    payload_kg: Payload = 0.0


class LoaderOptimiseConfig(_LoaderBase):
    """Config of ``loader_optimise``."""

    plot_names: ClassVar[tuple[str, ...]] = ("history", "before_after")
    default_plots: ClassVar[tuple[str, ...]] = ("history", "before_after")
    experiment: Literal["loader_optimise"]
    optimise: OptimiseSection


@dataclasses.dataclass
class _Prepared:
    batch: Any


class _RideKind(Experiment):
    sweepable: ClassVar[tuple[str, ...]] = ()

    @abc.abstractmethod
    def _speeds(self, cfg) -> list[float]:
        """The target speeds of the rides, km/h (each ride kind says where they come from)."""

    def prepare(self, plan: Plan) -> _Prepared:
        from jaxslip.cli.errors import Problem

        cfg = plan.config
        # Lift-off, speed loss and vibration are reduced over the rough part of each ride;
        # a ride that ends before it has nothing to reduce.
        short = ride_too_short(cfg.time.t1, min(self._speeds(cfg)), cfg.road.start,
                               cfg.road.fade_in)  # fmt: skip
        if short:
            raise plan.error([Problem(("time", "t1"), short)])
        batch = loader_opt.ride_models(
            self._speeds(cfg),
            cfg.ride.payloads_kg,
            cfg.road.road_class,
            cfg.road.seeds,
            alpha=cfg.ride.alpha,
            num_waves=cfg.road.num_waves,
            fade_in=cfg.road.fade_in,
            start=cfg.road.start,
            params=cfg.machine.params(),
        )
        return _Prepared(batch)

    def run(self, plan: Plan, prepared: _Prepared, reporter: Any) -> RunResult:
        cfg = plan.config
        batch = prepared.batch
        n = len(batch.index)
        with reporter.stage("solve", f"solving {n} rides in one compiled call (first compiles)"):
            sol = jaxslip.simulate_batch(
                batch.models,
                t0=cfg.time.t0,
                t1=cfg.time.t1,
                n_save=cfg.time.n_save,
                config=cfg.solver.config,
            )
            sol.ys.block_until_ready()
        with reporter.stage("outputs", "pressures, speeds, lift-off"):
            rows, out = loader_opt.ride_metrics(batch, sol)
        ds = batch.to_xarray(sol, out)
        ds.attrs.update(name=cfg.name, experiment=self.name, vehicle_model="backhoe_loader")
        table = loader_opt.speed_table(batch, rows)
        values, defs = loader_opt.speed_table_metrics(table)
        rides = [dict(r, **m) for r, m in zip(batch.index, rows, strict=True)]
        return RunResult(
            dataset=ds,
            members=[MemberStatus(**loader_opt.ride_status(sol))],
            metrics=[values],
            metric_definitions=defs,
            extra={
                "table": table,
                "rides": rides,
                "ride_metric_definitions": dict(loader_opt.RIDE_METRICS),
            },
            context={"batch": batch, "rows": rows},
        )


@EXPERIMENTS.register("loader_ride")
class LoaderRideExperiment(_RideKind):
    """A backhoe-loader ride at one speed: Fig. 5-7 of the loader paper."""

    name: ClassVar[str] = "loader_ride"
    Config: ClassVar = LoaderRideConfig
    plots: ClassVar[dict[str, str]] = {
        "fig5": "normalised dynamic pressure of the rear wheels (2, 4) vs time",
        "fig6": "normalised dynamic pressure of the front wheels (1, 3) vs time",
        "fig7": "forward speed normalised to the smooth-road speed vs time",
    }

    def _speeds(self, cfg):
        return [cfg.ride.speed_kmh]

    def plot(self, name: str, plan: Plan, result: RunResult, path: Path, dpi: int) -> None:
        """:func:`jaxslip.plot.loader.ride_pressures` (``fig5``, ``fig6``) or
        :func:`~jaxslip.plot.loader.ride_speed` (``fig7``) of the first road, saved."""
        from jaxslip.plot import loader as draw

        ds, batch = result.dataset, result.context["batch"]
        road = plan.config.road.seeds[0]
        if name == "fig7":
            fig = draw.ride_speed(ds, batch, result.context["rows"], realisation=road)
        else:
            keys, what = {"fig5": (["p2", "p4"], "rear wheels (Fig. 5)"),
                          "fig6": (["p1", "p3"], "front wheels (Fig. 6)")}[name]  # fmt: skip
            fig = draw.ride_pressures(ds, batch, keys, realisation=road,
                                      title=f"{plan.config.name}: {what}")  # fmt: skip
        fig.savefig(path, dpi=dpi)  # the format from the suffix (output.format)


@EXPERIMENTS.register("loader_speed_sweep")
class LoaderSpeedSweepExperiment(_RideKind):
    """Lift-off and speed loss of the backhoe loader against speed (rides in one compiled solve)."""

    name: ClassVar[str] = "loader_speed_sweep"
    Config: ClassVar = LoaderSweepConfig
    plots: ClassVar[dict[str, str]] = {
        "liftoff": "time fraction with a wheel off the ground, per axle and load, vs speed",
        "speed_loss": "mean speed loss against the smooth road, per load, vs speed",
    }

    def _speeds(self, cfg):
        return list(cfg.ride.speeds_kmh)

    def plot(self, name: str, plan: Plan, result: RunResult, path: Path, dpi: int) -> None:
        from jaxslip.plot import loader as draw

        fig = draw.speed_sweep(result.extra["table"], name, title=plan.config.name)
        fig.savefig(path, dpi=dpi)  # the format from the suffix (output.format)


HISTORY = "history.jsonl"


@dataclasses.dataclass
class _OptPrepared:
    out: Path | None = None  # set by open_out_dir


@EXPERIMENTS.register("loader_optimise")
class LoaderOptimiseExperiment(Experiment):
    """Gradient-based choice of loader parameters against vibration and lift-off."""

    output_files: ClassVar[tuple[str, ...]] = (HISTORY,)

    name: ClassVar[str] = "loader_optimise"
    Config: ClassVar = LoaderOptimiseConfig
    sweepable: ClassVar[tuple[str, ...]] = ()
    plots: ClassVar[dict[str, str]] = {
        "history": "objective and parameters per evaluation",
        "before_after": "rear and front pressures before and after, first realisation",
    }

    def prepare(self, plan: Plan) -> Any:
        from jaxslip.cli.errors import Problem

        opt = plan.config.optimise
        bad = [
            Problem(("optimise", "parameters", k), f"lower ({b.lower}) must be < upper ({b.upper})")
            for k, b in opt.parameters.items()
            if not b.lower < b.upper
        ]
        bad += [
            Problem(("optimise", "parameters", k, "initial"), "must lie strictly inside the bounds")
            for k, b in opt.parameters.items()
            if b.initial is not None and not b.lower < b.initial < b.upper
        ]
        cfg = plan.config
        speeds = [opt.speed_kmh]
        if "speed_kmh" in opt.parameters:
            speeds.append(opt.parameters["speed_kmh"].lower)
        short = ride_too_short(cfg.time.t1, min(speeds), cfg.road.start, cfg.road.fade_in)
        if short:
            bad.append(Problem(("time", "t1"), short))
        if bad:
            raise plan.error(bad)
        return _OptPrepared()

    def open_out_dir(self, plan: Plan, prepared: _OptPrepared, out: Path) -> None:
        prepared.out = out
        (out / HISTORY).unlink(missing_ok=True)

    def run(self, plan: Plan, prepared: Any, reporter: Any) -> RunResult:
        cfg = plan.config
        history = None if prepared is None or prepared.out is None else prepared.out / HISTORY

        def on_evaluation(k: int, loss: float, params: dict[str, float]) -> None:
            reporter.info(f"evaluation {k + 1}: objective {loss:.6g}")
            if history is not None:
                append_jsonl(history, {"evaluation": k + 1, "loss": loss, "params": params})

        opt = cfg.optimise
        common = {
            "speed_kmh": opt.speed_kmh,
            "payload_kg": opt.payload_kg,
            "road_class": cfg.road.road_class,
            "seeds": cfg.road.seeds,
            "t1": cfg.time.t1,
            "n_save": cfg.time.n_save,
            "config": cfg.solver.config,
            "params": {**cfg.machine.params(), "alpha": opt.alpha},
            "fade_in": cfg.road.fade_in,
            "start": cfg.road.start,
            "num_waves": cfg.road.num_waves,
        }
        with reporter.stage("optimise", f"{opt.steps} evaluations (the first compiles)"):
            res = loader_opt.optimise_loader(
                {k: (b.lower, b.upper) for k, b in opt.parameters.items()},
                initial={k: b.initial for k, b in opt.parameters.items() if b.initial is not None},
                weights=opt.weights,
                optimizer=opt.optimizer,
                learning_rate=opt.learning_rate,
                steps=opt.steps,
                gradient=opt.gradient,
                callback=on_evaluation,
                **common,
            )
        with reporter.stage("rides", "rides at the initial and the chosen parameters"):
            rides = loader_opt.compare_rides(res, **common)
        ds = rides.dataset
        ds.attrs.update(name=cfg.name, experiment=self.name, vehicle_model="backhoe_loader")
        values, defs = rides.metrics()
        return RunResult(ds, [MemberStatus(**rides.status)], [values], defs,
                         extra=res.summary(), context={"result": res})  # fmt: skip

    def plot(self, name: str, plan: Plan, result: RunResult, path: Path, dpi: int) -> None:
        from jaxslip.plot import loader as draw

        res = result.context["result"]
        if name == "history":
            params = plan.config.optimise.parameters
            fig = draw.history(res, {n: (p.lower, p.upper) for n, p in params.items()})
            title = f"status {res.status}, objective {res.initial_loss:.4g} -> {res.loss:.4g}"
        else:
            ds = result.dataset
            keys = ("p2", "p1")
            before = {k: ds[f"{k}_before"].values[0] for k in keys}
            after = {k: ds[f"{k}_after"].values[0] for k in keys}
            fig = draw.before_after(ds["time"].values, before, after, keys)
            title = f"road realisation {plan.config.road.seeds[0]} (seed)"
        fig.suptitle(f"{plan.config.name}: {title}")
        fig.savefig(path, dpi=dpi)  # the format from the suffix (output.format)
