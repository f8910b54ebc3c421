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

import equinox as eqx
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
    _conventional_period,
    _finite_or_none,
    _period_problem,
)
from jaxslip.cli.experiments.base import EXPERIMENTS, Experiment, MemberStatus, RunResult
from jaxslip.cli.experiments.closed_loop import RobotModelConfig
from jaxslip.cli.fields import Finite, FiniteList, Integer, StrictModel, Text, _fail_at
from jaxslip.cli.specs import ModuleSpec
from jaxslip.sensing import sonar
from jaxslip.sensing.avoidance import AvoidanceLaw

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

    target: ClassVar = AvoidanceLaw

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

        from jaxslip.sensing.avoidance import pole_course

        return pole_course(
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
        return float(math.ceil(_conventional_period(self.ring.module) / dt - 1e-9) * dt)

    def schedule(self, s: CourseSetup) -> sonar.AbstractSchedule:
        tp = self.period(s)
        if s.schedule == "eeruf":
            return self.timing.eeruf(tp, self.ring.n_sensors)
        return self.timing.conventional(tp)


COURSE_METRICS = {
    "poles_touched": "distinct poles whose surface came within the body radius at a control "
    "step's end (collisions; resolution one control step), mean over the course seeds",
    "max_lateral_deviation_m": "max |Y - start Y| along the path, m, mean over the seeds",
    "time_to_goal_s": "first step end within course.goal_tolerance of the goal, s, mean over "
    "the seeds that reached it (null: none did; resolution time.dt)",
    "reached_goal_fraction": "fraction of the course seeds that reached the goal",
    "path_length_m": "length of the path (step ends), m, mean over the seeds",
    "min_clearance_m": "smallest distance from the body edge to a pole surface, m, over the "
    "seeds (negative: collision)",
    "accepted_erroneous_readings": "erroneous readings passed on to the law per run, mean "
    "over the seeds",
    "max_abs_slip": "largest |slip| of the three wheels over the runs (dimensionless)",
}


def _result_names() -> dict[int, str]:
    import diffrax

    return {int(item._value): name for name, item in diffrax.RESULTS._name_to_item.items()}


@dataclasses.dataclass
class _CoursePrepared:
    plants: Any  # the members' robots, stacked
    worlds: Any  # the course seeds' worlds, stacked
    world0: sonar.World
    schedules: dict[str, sonar.AbstractSchedule]


@EXPERIMENTS.register("sonar_course")
class SonarCourseExperiment(Experiment):
    """The slipping omni robot through thin poles, fed by the sonar ring (run_course).

    Members: the sweep points of ``model`` (e.g. ``model.traction.mu_peak``); each runs every
    set-up of ``setups`` on every course seed (vmapped over members and seeds, one compile
    per set-up). :class:`jaxslip.sensing.avoidance.CourseResult` has no status field: a member's
    ``ok`` is derived from its per-step diffrax result codes (``CourseResult.result``), true
    when every control step's solve of every set-up and seed returned 0 (successful);
    otherwise its ``result`` names the first failing code and ``stats.failed_steps`` counts
    them. Collisions do not make a member fail: they are results (``poles_touched``).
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
        import jax
        import xarray as xr

        from jaxslip.sensing.avoidance import run_course

        cfg = plan.config
        ring, noise, law = cfg.ring.module, cfg.noise.module, cfg.avoidance.module
        dt, t1 = cfg.time.dt, cfg.time.t1
        seeds = np.asarray(cfg.course.seeds)
        start = np.asarray([*cfg.course.start, 0.0], dtype=np.float64)
        solver = cfg.solver.config
        n_mem, n_seed = len(plan.members), len(cfg.course.seeds)
        traces = {}
        for label, sch in prepared.schedules.items():

            def one(plant, world, seed, sch=sch):
                return run_course(
                    jax.random.key(seed), plant, ring, sch, noise, world, law, start, dt, t1,
                    body_radius=cfg.course.body_radius, solver=solver,
                )  # fmt: skip

            f = eqx.filter_jit(
                eqx.filter_vmap(
                    eqx.filter_vmap(one, in_axes=(None, eqx.if_array(0), 0)),
                    in_axes=(eqx.if_array(0), None, None),
                )
            )
            with reporter.stage(
                f"course_{label}",
                f"{label} (T_p = {float(sch.T_p):g} s): {n_mem} member(s) x {n_seed} course "
                f"seed(s), {cfg.time.n_steps} control steps (compiles first)",
            ):
                with float64_mode():
                    r = f(prepared.plants, prepared.worlds, seeds)
                    traces[label] = jax.tree.map(np.asarray, r)

        labels = list(traces)
        stack = {k: np.stack([getattr(traces[s], k) for s in labels], axis=1)
                 for k in ("pose", "speed", "clearance", "errors", "fired", "slip", "result",
                           "contacts")}  # fmt: skip
        # (member, setup, seed, step)
        pose = stack["pose"]
        t = np.asarray(traces[labels[0]].t)[0, 0]
        goal = np.asarray(cfg.avoidance.goal)
        reached = np.hypot(pose[..., 0] - goal[0], pose[..., 1] - goal[1]) <= (
            cfg.course.goal_tolerance
        )
        t_goal = np.where(reached.any(-1), t[np.argmax(reached, axis=-1)], np.nan)
        dev = np.abs(pose[..., 1] - cfg.course.start[1]).max(-1)
        seg = np.hypot(np.diff(pose[..., 0], axis=-1), np.diff(pose[..., 1], axis=-1))
        length = seg.sum(-1) + np.hypot(pose[..., 0, 0] - cfg.course.start[0],
                                        pose[..., 0, 1] - cfg.course.start[1])  # fmt: skip
        touched = stack["contacts"][..., -1]
        acc_err = stack["errors"].sum(-1)
        codes = stack["result"].astype(np.int64)

        names = _result_names()
        data: dict[str, Any] = {}
        dims = ("member", "setup", "seed", "step")
        for i, (nm, unit) in enumerate((("X", "m"), ("Y", "m"), ("psi", "rad"))):
            data[nm] = (dims, pose[..., i], {"units": unit})
        units = {"speed": "m/s", "clearance": "m", "errors": "1", "fired": "1", "slip": "1",
                 "contacts": "1"}  # fmt: skip
        for k, u in units.items():
            data[k] = (dims, stack[k], {"units": u})
        data["result"] = (
            dims,
            codes.astype(np.int16),
            {"long_name": "diffrax result code of the step's solve (0 = ok)"},
        )
        per = {
            "poles_touched": touched,
            "max_lateral_deviation_m": dev,
            "time_to_goal_s": t_goal,
            "path_length_m": length,
            "accepted_erroneous_readings": acc_err,
        }
        for k, v in per.items():
            data[k] = (("member", "setup", "seed"), v)
        member_ok = np.all(codes == 0, axis=(1, 2, 3))
        data["status"] = (
            ("member",),
            np.where(member_ok, 0, 1).astype(np.int16),
            {"long_name": "0: every control step's solve of the member was successful"},
        )
        coords: dict[str, Any] = {
            "member": ("member", np.arange(n_mem)),
            "setup": ("setup", np.asarray(labels)),
            "seed": ("seed", np.asarray(cfg.course.seeds)),
            "step": ("step", np.arange(t.size)),
            "time": ("step", t, {"units": "s", "long_name": "control step end time"}),
            "T_p": ("setup", [float(prepared.schedules[s].T_p) for s in labels], {"units": "s"}),
        }
        for path in plan.sweep_paths:
            vals = [m.values[path] for m in plan.members]
            numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in vals)
            arr = (
                np.asarray(vals, dtype=np.float64)
                if numeric
                else np.asarray([str(v) for v in vals])
            )
            coords[plan.coord_names[path]] = ("member", arr, {"config_path": path})
        ds = xr.Dataset(data, coords=coords)
        ds.attrs.update(name=cfg.name, experiment=self.name, vehicle_model="omni_robot")

        statuses, metrics, member_extra = [], [], []
        defs = {
            f"{s}.{k}": f"{s} (T_p = {float(prepared.schedules[s].T_p):g} s): {v}"
            for s in labels
            for k, v in COURSE_METRICS.items()
        }
        for k in range(n_mem):
            bad = codes[k][codes[k] != 0]
            ok = bool(member_ok[k])
            n_bad = int(bad.size)
            statuses.append(
                MemberStatus(
                    ok=ok,
                    result="successful" if ok else names.get(int(bad[0]), str(int(bad[0]))),
                    message="" if ok else f"{n_bad} control step solve(s) not successful",
                    stats={"failed_steps": n_bad, "steps": int(codes[k].size)},
                )
            )
            m: dict[str, float | None] = {}
            runs: dict[str, Any] = {}
            for j, s in enumerate(labels):
                tg = t_goal[k, j]
                m[f"{s}.poles_touched"] = float(touched[k, j].mean())
                m[f"{s}.max_lateral_deviation_m"] = float(dev[k, j].mean())
                m[f"{s}.time_to_goal_s"] = (
                    _finite_or_none(np.nanmean(tg)) if np.isfinite(tg).any() else None
                )
                m[f"{s}.reached_goal_fraction"] = float(np.isfinite(tg).mean())
                m[f"{s}.path_length_m"] = float(length[k, j].mean())
                m[f"{s}.min_clearance_m"] = float(stack["clearance"][k, j].min())
                m[f"{s}.accepted_erroneous_readings"] = float(acc_err[k, j].mean())
                m[f"{s}.max_abs_slip"] = float(stack["slip"][k, j].max())
                runs[s] = {
                    "T_p_s": float(prepared.schedules[s].T_p),
                    "poles_touched": touched[k, j].tolist(),
                    "max_lateral_deviation_m": dev[k, j].tolist(),
                    "time_to_goal_s": [_finite_or_none(x) for x in tg],
                    "accepted_erroneous_readings": acc_err[k, j].tolist(),
                    "min_clearance_m": stack["clearance"][k, j].min(-1).tolist(),
                }
            metrics.append(m)
            member_extra.append({"runs_per_seed": runs})
        return RunResult(
            dataset=ds,
            members=statuses,
            metrics=metrics,
            metric_definitions=defs,
            extra={
                "member_extra": member_extra,
                "time": {"t1_s": t1, "dt_s": dt, "n_steps": cfg.time.n_steps},
                "effective": {
                    "T_wind_s": float(ring.T_wind),
                    "setups_T_p_s": {s: float(prepared.schedules[s].T_p) for s in labels},
                    "conventional_crosstalk_free_T_p_s": _conventional_period(ring),
                    "poles_per_course": int(prepared.world0.circles.shape[0]),
                },
                "status_note": "ok per member: every control step's diffrax solve (all set-ups "
                "and course seeds) returned result code 0; run_course reports no other status",
            },
            context={"world0": prepared.world0},
        )

    def plot(self, name: str, plan: Plan, result: RunResult, path: Path, dpi: int) -> None:
        """:func:`jaxslip.plot.sonar.course` (course seed 0), titled and saved."""
        from jaxslip.plot import sonar as draw

        ds, cfg = result.dataset, plan.config
        body = cfg.course.body_radius or cfg.ring.ring_radius
        panels = {}
        for j, s in enumerate(str(s) for s in ds["setup"].values):
            runs = []
            for k in range(ds.sizes["member"]):
                lab = plan.label(plan.members[k]) if plan.sweep_paths else cfg.name
                touched = int(ds["poles_touched"].values[k, j, 0])
                xy = np.stack([ds["X"].values[k, j, 0], ds["Y"].values[k, j, 0]], axis=-1)
                runs.append((f"{lab} ({touched} poles touched)", xy))
            tp = float(ds["T_p"].values[j])
            name = (f"{s} (T_p = {tp:g} s), course seed {int(ds['seed'].values[0])}; "
                    f"body radius {body:g} m")  # fmt: skip
            panels[name] = runs
        fig = draw.course(result.context["world0"], panels, start=cfg.course.start,
                          goal=cfg.avoidance.goal, corridor=cfg.course.corridor,
                          title=_title(plan, "paths through the poles"))  # fmt: skip
        fig.savefig(path, dpi=dpi)  # the format from the suffix (output.format)
