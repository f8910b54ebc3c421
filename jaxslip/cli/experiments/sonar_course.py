"""``sonar_course``: the slipping omni robot driven through a corridor of thin poles by a
reactive law fed by the ring (:func:`jaxslip.sensing.avoidance.run_course`), for every firing
set-up of ``setups`` x every member (a sweep of ``model``, e.g. ``model.traction.mu_peak``) x
every course seed; collisions, path deviation and time to goal; plot ``paths``.

``sonar_course`` adds ``model`` (the robot, the keys of the ``robot`` kind's model; the slip
plant only), ``avoidance`` (:class:`jaxslip.sensing.avoidance.AvoidanceLaw`), ``course``, ``setups``
(``[{label, schedule: eeruf | conventional, T_p}]``), ``time: {t1, dt}`` (duration and control
step, s) and ``solver`` (each control step's solve). The ``ring``,
``noise`` and ``timing`` sections: :mod:`jaxslip.cli.experiments._sonar_common`.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field, model_validator

from jaxslip._precision import float64_mode
from jaxslip.cli.config import ExperimentConfig, KindSolverSection, Plan
from jaxslip.cli.errors import Problem
from jaxslip.cli.experiments._fitting_common import _title
from jaxslip.cli.experiments._sonar_common import (
    EerufTiming,
    SonarNoiseConfig,
    SonarRingConfig,
    _period_problem,
)
from jaxslip.cli.experiments.base import EXPERIMENTS, Experiment, MemberStatus, RunResult
from jaxslip.cli.experiments.closed_loop import RobotModelConfig
from jaxslip.cli.fields import Finite, FiniteList, Integer, StrictModel, Text, _fail_at
from jaxslip.cli.specs import ModuleSpec
from jaxslip.sensing import avoidance, sonar

__all__ = [
    "AvoidanceConfig",
    "CourseConfig",
    "CourseSetup",
    "CourseSolver",
    "CourseTime",
    "SonarCourseConfig",
    "SonarCourseExperiment",
]


# ======================================================================================
# sonar_course


class AvoidanceConfig(ModuleSpec):
    """The reactive law and velocity loop: builds :class:`jaxslip.sensing.avoidance.AvoidanceLaw`.

    Attributes:
        goal: world position to reach ``[X, Y]``, m.
        v_max: cruise speed, m/s.
        body_radius: robot radius of the free-corridor test, m.
        margin: extra clearance of the corridor, m.
        look_ahead: corridor length checked, m.
        d_slow: distance over which the speed ramps down before an obstacle, m.
        hold: how long an accepted range is remembered, s.
        k_v: velocity-loop gain, 1/s.
        a_max: acceleration command limit, m/s^2.
        k_psi: heading-hold gain, 1/s^2.
        n_headings: candidate headings around the circle.
    """

    target: ClassVar = avoidance.AvoidanceLaw

    goal: FiniteList(length=2) = Field(
        default_factory=lambda: [15.0, 0.0], description="[X, Y] to reach, m"
    )
    v_max: Finite(gt=0, le=20, unit="m/s") = Field(1.0, description="cruise speed, m/s")
    body_radius: Finite(gt=0, le=10, unit="m") = Field(0.6, description="robot radius, m")
    margin: Finite(ge=0, le=10, unit="m") = Field(0.15, description="extra clearance, m")
    look_ahead: Finite(gt=0, le=100, unit="m") = Field(1.5, description="corridor length, m")
    d_slow: Finite(gt=0, le=100, unit="m") = Field(1.0, description="speed ramp distance, m")
    hold: Finite(gt=0, le=100, unit="s") = Field(0.5, description="range memory, s")
    k_v: Finite(gt=0, le=1000, unit="1/s") = Field(3.0, description="velocity gain, 1/s")
    a_max: Finite(gt=0, le=100, unit="m/s^2") = Field(1.5, description="acceleration limit")
    k_psi: Finite(ge=0, le=1000, unit="1/s^2") = Field(4.0, description="heading gain, 1/s^2")
    n_headings: Integer(ge=4, le=3600) = Field(72, description="candidate headings")


class CourseConfig(StrictModel):
    """The pole course (:func:`jaxslip.sensing.avoidance.pole_course`) and the start.

    Attributes:
        seeds: course seeds; seed ``s`` lays out the poles with ``jax.random.key(100 + s)``
            and draws the sonar noise with ``jax.random.key(s)`` (as
            ``experiments/sonar_course.py``).
        rows: rows of poles, every ``spacing`` m from x = 2 m.
        spacing: distance between rows, m.
        gap: distance between poles across a row, m (alternate rows staggered by gap / 2).
        pole_diameter: m (the paper's thinnest: 8 mm).
        jitter: uniform jitter of every pole position, +- m.
        corridor: walls along ``Y = +-corridor``, m.
        start: start position ``[X, Y]``, m (at rest, heading 0).
        goal_tolerance: the goal counts as reached within this distance, m.
        body_radius: robot radius for collisions, m; null: ``ring.ring_radius``.
    """

    seeds: list[Integer(ge=0)] = Field(default_factory=lambda: [0, 1, 2], min_length=1)
    rows: Integer(ge=1, le=200) = Field(6, description="rows of poles")
    spacing: Finite(gt=0, le=100, unit="m") = Field(1.5, description="row spacing, m")
    gap: Finite(gt=0, le=100, unit="m") = Field(2.5, description="pole gap across a row, m")
    pole_diameter: Finite(gt=0, le=2, unit="m") = Field(0.008, description="pole diameter, m")
    jitter: Finite(ge=0, le=10, unit="m") = Field(0.2, description="position jitter, +- m")
    corridor: Finite(gt=0, le=100, unit="m") = Field(3.0, description="half width, m")
    start: FiniteList(length=2) = Field(
        default_factory=lambda: [0.0, 0.0], description="start [X, Y], m"
    )
    goal_tolerance: Finite(gt=0, le=100, unit="m") = Field(0.3, description="goal radius, m")
    body_radius: Finite(gt=0, le=10, unit="m", optional=True) = Field(
        None, description="collision radius, m; null: ring.ring_radius"
    )

    def world(self, seed: int) -> sonar.World:
        import jax

        return avoidance.pole_course(
            jax.random.key(100 + seed), rows=self.rows, spacing=self.spacing, gap=self.gap,
            diameter=self.pole_diameter, jitter=self.jitter, corridor=self.corridor,
        )  # fmt: skip


class CourseSetup(StrictModel):
    """One firing set-up.

    Attributes:
        label: its name in tables, metrics and plots.
        schedule: ``eeruf`` or ``conventional``.
        T_p: period, s (a whole number of control steps ``time.dt``); null: conventional
            firing's crosstalk-free period ``N (T_wind + T_idle)``
            (:func:`jaxslip.sensing.sonar.conventional_period`) rounded up to whole steps.
    """

    label: Text()
    schedule: Text(choices=("eeruf", "conventional"))
    T_p: Finite(gt=0, le=100, unit="s", optional=True) = None


class CourseTime(StrictModel):
    """Duration and control step of the closed loop.

    Attributes:
        t1: duration, s (from t = 0), a whole number of control steps.
        dt: control (sensor) step, s: the ring fires, the law updates the torques (held
            over the step) and the robot is integrated in steps of ``dt``.
    """

    t1: Finite(gt=0, le=3600, unit="s") = 25.0
    dt: Finite(gt=0, le=1, unit="s") = 0.05

    @model_validator(mode="after")
    def _whole_steps(self) -> CourseTime:
        n = self.t1 / self.dt
        if abs(n - round(n)) > 1e-9 * max(n, 1.0) or round(n) < 1:
            msg = (
                f"must be a whole number (>= 1) of control steps dt = {self.dt:g} s, "
                f"got {self.t1:g}"
            )
            raise _fail_at("time", [(("t1",), msg, self.t1)])
        if round(n) > 1_000_000:
            raise _fail_at("time", [(("t1",), "must be <= 1e6 control steps dt", self.t1)])
        return self

    @property
    def t0(self) -> float:
        return 0.0

    @property
    def n_steps(self) -> int:
        return int(round(self.t1 / self.dt))

    @property
    def n_save(self) -> int:
        """Saved points: the end of every control step."""
        return self.n_steps


class CourseSolver(KindSolverSection):
    """Each control step's solve; defaults Kvaerno5, rtol 1e-5, atol 1e-7, at most 4096
    steps per control step. An adaptive solver; ``adjoint`` must be ``forward`` (each step
    is solved forward-mode, nothing is differentiated)."""

    defaults: ClassVar[dict[str, Any]] = {
        "name": "Kvaerno5",
        "rtol": 1e-5,
        "atol": 1e-7,
        "max_steps": 4096,
        "adjoint": "forward",
    }

    @model_validator(mode="after")
    def _course_solver(self) -> CourseSolver:
        bad = []
        if self.module is not None and not self.module.adaptive:
            bad.append((("name",), f"must be an adaptive solver, got {self.name}", self.name))
        if self.adjoint != "forward":
            msg = f"must be forward (each control step is solved forward-mode), got {self.adjoint}"
            bad.append((("adjoint",), msg, self.adjoint))
        if bad:
            raise _fail_at("solver", bad)
        return self


class CourseModelConfig(RobotModelConfig):
    """The robot: the keys of the ``robot`` kind's ``model`` (``plant: slip`` only: the
    course reports the wheels' slip)."""


class SonarCourseConfig(ExperimentConfig):
    """Config of the ``sonar_course`` experiment kind (see the module docstring)."""

    plot_names: ClassVar[tuple[str, ...]] = ("paths",)
    default_plots: ClassVar[tuple[str, ...]] = ("paths",)

    experiment: Literal["sonar_course"]
    model: CourseModelConfig
    ring: SonarRingConfig = Field(default_factory=SonarRingConfig)
    noise: SonarNoiseConfig = Field(default_factory=SonarNoiseConfig)
    timing: EerufTiming = Field(default_factory=EerufTiming)
    avoidance: AvoidanceConfig = Field(default_factory=AvoidanceConfig)
    course: CourseConfig = Field(default_factory=CourseConfig)
    setups: list[CourseSetup] = Field(
        default_factory=lambda: [
            CourseSetup(label="eeruf_50ms", schedule="eeruf", T_p=0.05),
            CourseSetup(label="conventional_50ms", schedule="conventional", T_p=0.05),
        ],
        min_length=1,
    )
    time: CourseTime = Field(default_factory=CourseTime)
    solver: CourseSolver = Field(default_factory=CourseSolver)

    @model_validator(mode="after")
    def _check(self) -> SonarCourseConfig:
        ring = self.ring.module
        problems = self.timing.problems(ring)
        if self.model.plant != "slip":
            msg = "must be slip: the course drives the slipping OmniRobot"
            problems.append((("model", "plant"), msg, self.model.plant))
        seen: dict[str, int] = {}
        need = None if problems else self.timing.shortest_period(ring)
        for i, s in enumerate(self.setups):
            if s.label in seen:
                msg = f"duplicate label {s.label!r} (also setups[{seen[s.label]}])"
                problems.append((("setups", i, "label"), msg, s.label))
            seen.setdefault(s.label, i)
            if need is None:
                continue
            tp = self.period(s)
            where = ("setups", i, "T_p")
            if (msg := _period_problem(tp, need)) is not None:
                problems.append((where, msg, s.T_p))
            m = tp / self.time.dt
            if s.T_p is not None and abs(m - round(m)) > 1e-9 * max(m, 1.0):
                msg = (
                    f"must be a whole number of control steps time.dt = {self.time.dt:g} s, "
                    f"got {tp:g}"
                )
                problems.append((where, msg, s.T_p))
        if problems:
            raise _fail_at("sonar_course", problems)
        return self

    def period(self, s: CourseSetup) -> float:
        """``T_p`` of a set-up, s (null: the crosstalk-free period in whole steps)."""
        if s.T_p is not None:
            return float(s.T_p)
        dt = self.time.dt
        return float(math.ceil(sonar.crosstalk_free_period(self.ring.module) / dt - 1e-9) * dt)

    def schedule(self, s: CourseSetup) -> sonar.AbstractSchedule:
        tp = self.period(s)
        if s.schedule == "eeruf":
            return self.timing.eeruf(tp, self.ring.n_sensors)
        return self.timing.conventional(tp)


@dataclasses.dataclass
class _CoursePrepared:
    plants: Any  # the members' robots, stacked
    worlds: Any  # the course seeds' worlds, stacked
    world0: sonar.World
    schedules: dict[str, sonar.AbstractSchedule]


@EXPERIMENTS.register("sonar_course")
class SonarCourseExperiment(Experiment):
    """The slipping omni robot through thin poles, fed by the sonar ring
    (:func:`jaxslip.sensing.avoidance.run_courses`).

    Members: the sweep points of ``model`` (e.g. ``model.traction.mu_peak``); each runs every
    set-up of ``setups`` on every course seed (vmapped over members and seeds, one compile
    per set-up). :class:`jaxslip.sensing.avoidance.CourseResult` has no status field: a member's
    ``ok`` is derived from its per-step diffrax result codes
    (:func:`jaxslip.sensing.avoidance.course_statuses`), true when every control step's solve
    of every set-up and seed returned 0 (successful); otherwise its ``result`` names the first
    failing code and ``stats.failed_steps`` counts them. Collisions do not make a member
    fail: they are results (``poles_touched``).
    """

    name: ClassVar[str] = "sonar_course"
    Config: ClassVar = SonarCourseConfig
    sweepable: ClassVar[tuple[str, ...]] = ("model",)
    plots: ClassVar[dict[str, str]] = {
        "paths": "the robot's paths through the poles, one panel per firing set-up, one line "
        "per member, first course seed",
    }

    def reserved_names(self, config: ExperimentConfig) -> set[str]:
        names = {"setup", "seed", "step", "T_p", "X", "Y", "psi", "speed", "clearance"}
        names |= {"errors", "fired", "slip", "result", "contacts"}
        return {*super().reserved_names(config), *names}

    def prepare(self, plan: Plan) -> _CoursePrepared:
        import jax

        import jaxslip

        cfg = plan.config
        try:
            plants = jaxslip.stack_models([m.config.model.module for m in plan.members])
        except ValueError as e:
            raise plan.error(
                [
                    Problem(
                        ("sweep",),
                        f"the members cannot be solved in one vmapped call ({e}): sweep only "
                        "values that keep the robot's structure",
                    )
                ]
            ) from None
        with float64_mode():
            worlds = [cfg.course.world(s) for s in cfg.course.seeds]
        stacked = jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *worlds)
        schedules = {s.label: cfg.schedule(s) for s in cfg.setups}
        return _CoursePrepared(plants, stacked, worlds[0], schedules)

    def run(self, plan: Plan, prepared: _CoursePrepared, reporter: Any) -> RunResult:
        with float64_mode():  # the sonar library computes in float64, as its scripts do
            return self._run(plan, prepared, reporter)

    def _run(self, plan: Plan, prepared: _CoursePrepared, reporter: Any) -> RunResult:
        cfg = plan.config
        ring, noise, law = cfg.ring.module, cfg.noise.module, cfg.avoidance.module
        start = [*cfg.course.start, 0.0]
        n_mem, n_seed = len(plan.members), len(cfg.course.seeds)
        runs = {}
        for label, sch in prepared.schedules.items():
            with reporter.stage(
                f"course_{label}",
                f"{label} (T_p = {float(sch.T_p):g} s): {n_mem} member(s) x {n_seed} course "
                f"seed(s), {cfg.time.n_steps} control steps (compiles first)",
            ):
                runs[label] = avoidance.run_courses(
                    prepared.plants, prepared.worlds, cfg.course.seeds, ring, sch, noise, law,
                    start, cfg.time.dt, cfg.time.t1, body_radius=cfg.course.body_radius,
                    solver=cfg.solver.config,
                )  # fmt: skip
        T_p = {s: float(sch.T_p) for s, sch in prepared.schedules.items()}
        ds = avoidance.courses_dataset(runs, T_p, cfg.course.seeds, start=cfg.course.start,
                                       goal=cfg.avoidance.goal,
                                       goal_tolerance=cfg.course.goal_tolerance)  # fmt: skip
        ds = ds.assign_coords(plan.sweep_coords())
        ds.attrs.update(name=cfg.name, experiment=self.name, vehicle_model="omni_robot")
        metrics, defs = avoidance.course_metrics(ds)
        return RunResult(
            dataset=ds,
            members=[MemberStatus(**st) for st in avoidance.course_statuses(ds)],
            metrics=metrics,
            metric_definitions=defs,
            extra={
                "member_extra": [{"runs_per_seed": r} for r in avoidance.course_runs(ds)],
                "time": {"t1_s": cfg.time.t1, "dt_s": cfg.time.dt, "n_steps": cfg.time.n_steps},
                "effective": {
                    "T_wind_s": float(ring.T_wind),
                    "setups_T_p_s": T_p,
                    "conventional_crosstalk_free_T_p_s": sonar.crosstalk_free_period(ring),
                    "poles_per_course": int(prepared.world0.circles.shape[0]),
                },
                "status_note": "ok per member: every control step's diffrax solve (all set-ups "
                "and course seeds) returned result code 0; run_course reports no other status",
            },
            context={"world0": prepared.world0},
        )

    def plot(self, name: str, plan: Plan, result: RunResult, path: Path, dpi: int) -> None:
        """:func:`jaxslip.plot.sonar.course_paths` (course seed 0), titled and saved."""
        from jaxslip.plot import sonar as draw

        cfg = plan.config
        labels = [plan.label(m) if plan.sweep_paths else cfg.name for m in plan.members]
        fig = draw.course_paths(
            result.dataset, result.context["world0"], member_labels=labels,
            body_radius=cfg.course.body_radius or cfg.ring.ring_radius, start=cfg.course.start,
            goal=cfg.avoidance.goal, corridor=cfg.course.corridor,
            title=_title(plan, "paths through the poles"),
        )  # fmt: skip
        fig.savefig(path, dpi=dpi)  # the format from the suffix (output.format)
