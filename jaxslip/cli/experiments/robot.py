"""Experiment kind ``robot``: Balakrishna & Ghosal's three-omni-wheel robot in closed loop.

The plant is ``jaxslip.OmniRobot`` (with slip, eq. (5)-(11)) or ``jaxslip.IdealOmniRobot``
(rolling without slip, eq. (13)), under the Cartesian PID law (eq. (14)-(15)) or the
model-based law (eq. (16)), tracking a reference path; all three in one
``jaxslip.ClosedLoop``. Config (besides the common ``name``, ``time``, ``solver``,
``sweep``, ``output``)::

    model:
      plant: slip            # slip (OmniRobot) | ideal (IdealOmniRobot)
      L: 0.5                 # m, wheel distance from the centre
      radius: 0.1            # m
      mass: 50.0             # kg
      inertia: 5.0           # kg m^2, body about the vertical
      wheel_inertia: 2.0     # kg m^2, per wheel
      wheel_loads: null      # N, [N1, N2, N3]; null -> M g / 3 each (not in the paper)
      slip_eps: 0.01         # rad/s
      gravity: 9.80665       # m/s^2 (only for the default wheel_loads)
      traction: {model: piecewise_linear, mu_peak: 0.8}     # any jaxslip.TRACTION_CURVES
    controller:
      law: model_based       # pid | model_based
      kp: 2.0                # scalar or per-axis [x, y, psi]
      kv: null               # null -> 2 sqrt(kp) (per member, also when kp is swept)
      ki: null               # pid only; null -> 0
      frame: body            # body | paper (see jaxslip.control.laws)
    reference: {path: circle, radius: 2.0, period: 20.0}    # any jaxslip.REFERENCES
    initial_state:
      start: rest            # rest | on_reference
      offset: [0.0, 0.0, 0.0]  # m, m, rad
      speed_fraction: null   # if set: start rolling at this fraction of the reference speed
    compare:                 # optional: figures from a paper, one per member
      table: table1
      source: Balakrishna & Ghosal (1995), Table I
      paper: {max_radial_error_m: [0.15, 0.58, 1.71]}
    sweep: {grid: {...}, zip: {...}, chunk_size: 64}
    executor: {kind: in_process}   # optional: in_process | processes | dask (see ExecutorConfig)
    output: {plots: [...], dpi: 150, keep_trajectories: null}

**How members are solved.** Every run, swept or not, goes through ``jaxslip.sweep``: the
members are solved ``sweep.chunk_size`` at a time in one compiled, vmapped solve, into the
resumable store ``DIR/sweep.zarr`` (a chunk's data is on disk before its done flag, so a
killed run resumes where it stopped; a different config there is refused). The builder
:class:`RobotBuilder` turns the swept scalars into a ``ClosedLoop`` inside the trace: it
holds the config's numbers as arrays and calls the library constructors, so derived
values follow the swept ones (``kv = 2 sqrt(kp)``, the default wheel loads from the mass).
Only numeric scalar keys of ``model``, ``controller`` and ``reference`` (and
``initial_state.speed_fraction``) can be swept.

Each member is reduced to ``jaxslip.control.metrics.tracking_metrics`` inside its chunk;
trajectories are kept (in the store, and named in ``trajectories.zarr``) when there are
at most 64 members or ``output.keep_trajectories: true``. With trajectories and the
model-based law on the slipping robot, the error dynamics of eq. (17)-(22) are evaluated
(``jaxslip.control.analysis.error_dynamics``) and summarised per member.

Plots: ``xy_time`` (x(t), y(t) and the tracking error beside the reference, like Fig. 5 and
6 of the paper), ``paths``, ``error_dynamics`` (the Lyapunov bound ``||A^-1 D||`` against
``||Y||``, and the traction margin, over time) and, for a two-axis grid sweep,
``heatmap`` (max radial error over the grid, log colour scale, failed members marked).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import equinox as eqx
import numpy as np
from pydantic import Field, PlainValidator, field_validator

import jaxslip
from jaxslip.cli.config import ExecutorConfig, ExperimentConfig, OutputConfig, Plan
from jaxslip.cli.errors import Problem, UsageError
from jaxslip.cli.experiments.base import EXPERIMENTS, Experiment, MemberStatus, RunResult
from jaxslip.cli.experiments.closed_loop import (
    ClosedLoopConfig,
    OptionalFlag,
    RobotBuilder,
    RobotSolverSection,
    RobotSweepConfig,
)
from jaxslip.cli.fields import Allowed, StrictModel, Text, _fail, _fail_at, _finite_number, _got
from jaxslip.control import runs

__all__ = [
    "METRIC_DEFINITIONS",
    "RobotConfig",
    "RobotExperiment",
    "SWEEP_STORE",
    "KEEP_TRAJECTORIES_UP_TO",
]

SWEEP_STORE = "sweep.zarr"
"""The resumable store of ``jaxslip.sweep`` in the output folder."""

KEEP_TRAJECTORIES_UP_TO = 64
"""With ``output.keep_trajectories: null``, trajectories are kept up to this many members."""

_SINGLE = "member_index"
"""Parameter name of the one-member "sweep" of a config without a sweep section."""

METRIC_DEFINITIONS = {
    "max_radial_error_m": (
        "max over the save grid of |R_d - |(x, y) - c|| (Table I; circle references only, "
        "else null), m"
    ),
    "rms_tracking_error_m": "RMS over the save grid of |(x, y) - (x_d, y_d)|, m",
    "peak_abs_slip": "largest |lambda_i| over wheels and save times (slip plant only)",
    "peak_abs_torque_Nm": "largest |tau_i| over wheels and save times, N m",
    "time_beyond_peak_s": (
        "time with any wheel's |lambda| above the traction curve's peak slip, s (trapezoidal "
        "rule on the save grid, so resolved to about one save interval; slip plant only)"
    ),
}
"""Key figures per member (``jaxslip.control.metrics.tracking_metrics``), as in ``summary.json``."""

_STATE_NAMES = (
    "X", "Y", "psi", "V1", "V2", "psidot", "theta1", "theta2", "theta3",
    "thetadot1", "thetadot2", "thetadot3", "int_ex", "int_ey", "int_epsi",
)  # fmt: skip
# Keys of summary.json written by the runner, which a comparison table must not replace.
_SUMMARY_KEYS = (
    "name", "description", "experiment", "status", "n_members", "n_failed", "config_file",
    "out_dir", "started", "finished", "versions", "platform", "time", "solver", "sweep",
    "members", "failures", "metric_definitions", "files", "plots_requested", "plots_error",
    "wall_time_s", "member_extra", "sweep_run", "compare", "error_dynamics_definitions",
)  # fmt: skip


class RobotOutputConfig(OutputConfig):
    """Output options (see :class:`~jaxslip.cli.config.OutputConfig`).

    Attributes:
        keep_trajectories: store every member's trajectory; null -> only with at most
            64 members. The plots other than ``heatmap`` need them.
    """

    keep_trajectories: OptionalFlag() = None


def _paper_values(v: Any) -> dict[str, list[float | None]]:
    names = ", ".join(METRIC_DEFINITIONS)
    if not isinstance(v, Mapping) or not v:
        raise _fail(f"must be a mapping from metric names ({names}) to lists, got {_got(v)}")
    bad, out = [], {}
    for k, vals in v.items():
        if k not in METRIC_DEFINITIONS:
            bad.append(((str(k),), f"unknown metric {k!r}; allowed: {names}", k))
        elif not isinstance(vals, list) or not vals:
            bad.append(
                ((k,), f"must be a list of numbers (one per member), got {_got(vals)}", vals)
            )
        else:
            for i, x in enumerate(vals):
                if x is not None and _finite_number(x) is None:
                    bad.append(((k, i), f"must be a finite number or null, got {_got(x)}", x))
            out[k] = [None if x is None else float(x) for x in vals]
    if bad:
        raise _fail_at("paper", bad)
    return out


class CompareConfig(StrictModel):
    """Published figures to set beside this run's, one per member (in member order).

    Attributes:
        table: key of the comparison list in ``summary.json`` (e.g. ``table1``).
        source: where the figures come from.
        paper: metric name -> one value per member (null where the paper has none).
    """

    table: Text() = "comparison"
    source: Text() = ""
    paper: Annotated[
        dict[str, list[float | None]],
        PlainValidator(_paper_values),
        Allowed("a mapping from metric names to one value per member"),
    ]

    @field_validator("table", mode="after")
    @classmethod
    def _table_name(cls, v: str) -> str:
        if not v.isidentifier():
            raise _fail(f"must be an identifier such as table1, got {v!r}")
        if v in _SUMMARY_KEYS:
            raise _fail(f"{v!r} is a key summary.json already has; choose another name")
        return v


class RobotConfig(ClosedLoopConfig):
    """Config of the ``robot`` experiment kind."""

    plot_names: ClassVar[tuple[str, ...]] = ("xy_time", "paths", "error_dynamics", "heatmap")
    default_plots: ClassVar[tuple[str, ...]] = ("xy_time", "paths", "error_dynamics", "heatmap")

    experiment: Literal["robot"]
    compare: CompareConfig | None = None
    solver: RobotSolverSection = Field(
        default_factory=lambda: RobotSolverSection.model_validate({})
    )
    sweep: RobotSweepConfig | None = None
    executor: ExecutorConfig | None = None
    output: RobotOutputConfig = Field(default_factory=RobotOutputConfig, validate_default=True)


# --------------------------------------------------------------------------------------
# The experiment


@dataclasses.dataclass
class _Prepared:
    builder: RobotBuilder
    grid: jaxslip.Grid | jaxslip.MemberList
    params: dict[str, str]  # parameter name -> config path
    keep: bool
    chunk_size: int
    state_names: tuple[str, ...]
    error_dynamics: bool
    fingerprint: dict[str, Any]
    out_dir: Path | None = None
    done_before: int = 0


def _identity(resolved: Mapping[str, Any]) -> dict[str, Any]:
    """The parts of a resolved config that decide the numbers (for resuming a store):
    all but ``name``, ``description``, ``compare``, ``executor`` and the plot options."""
    import yaml

    from jaxslip.cli.output import dump_yaml

    skip = ("name", "description", "compare", "executor")
    data = {k: v for k, v in resolved.items() if k not in skip}
    out = data.get("output")
    keep = out.get("keep_trajectories") if isinstance(out, Mapping) else None
    data["output"] = {"keep_trajectories": keep}
    return yaml.safe_load(dump_yaml(data))  # plain YAML data, as read back from a file


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(float(v))


@EXPERIMENTS.register("robot")
class RobotExperiment(Experiment):
    """Three-omni-wheel robot with slip in closed loop (Balakrishna & Ghosal Sec. V-VI)."""

    output_files: ClassVar[tuple[str, ...]] = (SWEEP_STORE,)

    name: ClassVar[str] = "robot"
    Config: ClassVar = RobotConfig
    sweepable: ClassVar[tuple[str, ...]] = ("model", "controller", "reference", "initial_state")
    plots: ClassVar[dict[str, str]] = {
        "xy_time": "x(t), y(t) and the tracking error beside the reference (Fig. 5 / 6)",
        "paths": "the paths in the plane beside the reference path",
        "error_dynamics": "per member: the Lyapunov bound ||A^-1 D|| against ||Y||, and the "
        "traction margin over time (eq. (17)-(22); model-based law, slip plant)",
        "heatmap": "max radial error over a two-axis grid sweep (log colour scale; failed "
        "members marked)",
    }

    def reserved_names(self, config: ExperimentConfig) -> set[str]:
        loop = jaxslip.ClosedLoop(
            config.model.module, config.controller.module, config.reference.module
        )
        return {
            *super().reserved_names(config),
            *_STATE_NAMES,
            *loop.output_units(),
            "radial_error",  # a swept reference may be a circle
            *jaxslip.control.analysis.ERROR_DYNAMICS_UNITS,
            *METRIC_DEFINITIONS,
            "num_steps",
            "done",
            "ys",
            "state",
            "chunk",
            _SINGLE,
        }

    # ---------------------------------------------------------------- prepare

    def prepare(self, plan: Plan) -> _Prepared:
        cfg: RobotConfig = plan.config  # type: ignore[assignment]
        n = len(plan.members)
        problems: list[Problem] = []

        # Only numbers can be swept: the members share one compiled solve.
        sweep = cfg.sweep
        modes = {p: m for m, p in sweep.axes()} if sweep is not None else {}
        values_of = {**sweep.grid, **sweep.zip} if sweep is not None else {}
        for path in plan.sweep_paths:
            for i, v in enumerate(values_of[path]):
                if not _is_number(v):
                    problems.append(
                        Problem(
                            ("sweep", modes[path], path, i),
                            f"must be a number, got {_got(v)}: the robot experiment sweeps "
                            "numeric parameters only (the members share one compiled solve)",
                        )
                    )
        if not problems and plan.members:
            member = plan.members[0].config
            for path in plan.sweep_paths:
                node: Any = member
                for part in path.split("."):
                    node = getattr(node, part, None)
                if not isinstance(node, float):
                    problems.append(
                        Problem(
                            ("sweep", modes[path], path),
                            f"{path} is not a numeric scalar parameter (got {_got(node)}); "
                            "only numbers such as model.traction.mu_peak, controller.kp or "
                            "reference.period can be swept",
                        )
                    )

        # Trajectories, plots.
        keep = cfg.output.keep_trajectories
        keep = n <= KEEP_TRAJECTORIES_UP_TO if keep is None else keep
        ed = keep and cfg.controller.law == "model_based" and cfg.model.plant == "slip"
        grid2d = sweep is not None and len(sweep.grid) == 2 and not sweep.zip
        why = {
            "xy_time": None if keep else "needs trajectories",
            "paths": None if keep else "needs trajectories",
            "error_dynamics": (
                None
                if ed
                else "needs controller.law: model_based, model.plant: slip and trajectories"
            ),
            "heatmap": None if grid2d else "needs a sweep with exactly two grid axes and no zip",
        }
        raw_out = plan.raw.get("output")
        given = isinstance(raw_out, Mapping) and raw_out.get("plots") is not None
        if given:
            for i, p in enumerate(cfg.output.plots or []):
                if why.get(p):
                    hint = (
                        f" ({n} members: set output.keep_trajectories: true)"
                        if why[p] == "needs trajectories"
                        else ""
                    )
                    problems.append(Problem(("output", "plots", i), f"{p} {why[p]}{hint}"))
        else:
            plots = [p for p in cfg.output.plots or [] if not why.get(p)]
            output = cfg.output.model_copy(update={"plots": plots})
            plan.config = cfg = cfg.model_copy(update={"output": output})

        # Comparison with a paper: one value per member.
        if cfg.compare is not None:
            for k, vals in cfg.compare.paper.items():
                if len(vals) != n:
                    problems.append(
                        Problem(
                            ("compare", "paper", k),
                            f"has {len(vals)} values but the run has {n} member"
                            f"{'s' * (n != 1)}; give one per member, in member order",
                        )
                    )
        if problems:
            raise plan.error(problems)

        # The members: a product grid where possible (so the store reshapes onto it).
        params = {plan.coord_names[p]: p for p in plan.sweep_paths}
        if not params:
            grid: Any = jaxslip.MemberList.from_dict({_SINGLE: [0.0]})
        elif sweep is not None and not sweep.zip:
            grid = jaxslip.Grid.from_dict(
                {plan.coord_names[p]: np.asarray(v, np.float64) for p, v in sweep.grid.items()}
            )
        else:
            grid = jaxslip.MemberList.from_dict(
                {
                    plan.coord_names[p]: np.asarray([m.values[p] for m in plan.members], np.float64)
                    for p in plan.sweep_paths
                }
            )
        builder = RobotBuilder.from_config(cfg, params)

        # Probe the closed loop abstractly (shapes only): catches what the sections'
        # own checks cannot see, such as a reference of the wrong dimension.
        first = {k: np.asarray(v[0]) for k, v in grid.members().items()}

        def probe(b, p):
            model, y0 = b(p)
            t = b.t0
            return model.reference(t), model.vector_field(t, y0, None), model.outputs(t, y0)

        try:
            with jaxslip.float64_mode():
                (xd, vd, ad), dy, _ = eqx.filter_eval_shape(probe, builder, first)
        except Exception as e:  # noqa: BLE001 - any failure here is the config's
            raise plan.error(
                [Problem(("reference",), f"the closed loop cannot be evaluated: {e}")]
            ) from None
        bad = [a.shape for a in (xd, vd, ad) if a.shape != (3,)]
        if bad:
            raise plan.error(
                [Problem(("reference",), f"must give a pose (x, y, psi), got shape {bad[0]}")]
            )
        chunk = min(sweep.chunk_size if sweep is not None else 64, n)
        model0 = builder.model(first)
        return _Prepared(
            builder=builder,
            grid=grid,
            params=params,
            keep=bool(keep),
            chunk_size=chunk,
            state_names=tuple(model0.state_names),
            error_dynamics=bool(ed),
            fingerprint={"experiment": self.name, "config": _identity(plan.resolved())},
        )

    stored_per_save: ClassVar[int] = 32

    def identity(self, resolved: Mapping[str, Any]) -> dict[str, Any]:
        return _identity(resolved)

    def stored_values_per_save(self, config: Any, n_members: int) -> int:
        # Without trajectories only the per-member metrics are kept.
        keep = config.output.keep_trajectories
        keep = n_members <= KEEP_TRAJECTORIES_UP_TO if keep is None else keep
        return self.stored_per_save if keep else 0

    # ---------------------------------------------------------------- resume

    def open_out_dir(self, plan: Plan, prepared: _Prepared, out: Path) -> None:
        """Count what an earlier run's sweep store in ``out`` has done: a store made by the
        same config is resumed. (One made by a different config never gets here: the
        runner's ``check_out_dir`` compares this kind's :meth:`identity` of the two
        configs first and refuses it, exit status 2.)
        """
        import xarray as xr

        prepared.out_dir = out
        store = out / SWEEP_STORE
        if not (store / "zarr.json").exists():
            return
        try:
            done = xr.open_zarr(store, consolidated=False)["done"].values
            prepared.done_before = int(np.count_nonzero(done))
        except Exception:  # noqa: BLE001 - an unreadable store is reported by the sweep
            prepared.done_before = 0

    # ---------------------------------------------------------------- run

    def run(self, plan: Plan, prepared: _Prepared, reporter: Any) -> RunResult:
        cfg: RobotConfig = plan.config  # type: ignore[assignment]
        n = len(plan.members)
        chunk = prepared.chunk_size
        n_chunks = -(-n // chunk)
        store = prepared.out_dir / SWEEP_STORE if prepared.out_dir is not None else None
        solver = cfg.solver
        computed = [0]
        bar = None
        if reporter.interactive and n_chunks - prepared.done_before > 0:
            from tqdm import tqdm

            bar = tqdm(
                total=n_chunks,
                initial=prepared.done_before,
                desc="jaxslip: sweep chunks",
                unit="chunk",
                file=reporter.stream or sys.stderr,
                leave=False,
            )
        step = max(1, n_chunks // 10)

        def progress(done: int, total: int) -> None:
            computed[0] += 1
            if bar is not None:
                bar.update(1)
            elif done == total or done % step == 0:
                reporter.info(f"  chunk {done}/{total} done")

        resume = (
            f"; resuming {store}: {prepared.done_before} of {n_chunks} chunks already done"
            if prepared.done_before
            else ""
        )
        message = (
            f"solving {n} member{'s' * (n != 1)} in {n_chunks} chunk{'s' * (n_chunks != 1)} "
            f"of {chunk} ({solver.name}, rtol {solver.rtol:g}, atol {solver.atol:g}; the "
            f"first chunk compiles){resume}"
        )
        try:
            with reporter.stage("solve", message), warnings.catch_warnings():
                # zarr notes that fixed-width strings (the state names) are not in the
                # zarr v3 spec yet; they read back fine with xarray.
                warnings.filterwarnings("ignore", message=".*Zarr V3 specification.*")
                res = jaxslip.sweep(
                    prepared.builder,
                    prepared.grid,
                    metrics=jaxslip.control.metrics.tracking_metrics,
                    t0=cfg.time.t0,
                    t1=cfg.time.t1,
                    n_save=cfg.time.n_save,
                    config=solver.config,
                    chunk_size=chunk,
                    store=store,
                    executor=cfg.executor.make() if cfg.executor is not None else None,
                    keep_trajectories=prepared.keep,
                    state_names=prepared.state_names,
                    fingerprint=prepared.fingerprint,
                    progress=progress,
                )
        except ValueError as e:
            if "holds a different sweep" in str(e):
                raise UsageError(f"--out {prepared.out_dir}: {e}") from None
            raise
        finally:
            if bar is not None:
                bar.close()

        sds = res.dataset
        codes = np.asarray(sds["status"].values, dtype=np.int64)
        failures = {f["member"]: f for f in res.failures()}
        ts = np.asarray(sds["time"].values) if prepared.keep else None
        statuses: list[MemberStatus] = []
        metrics: list[dict[str, float | None]] = []
        for k in range(n):
            ok = bool(codes[k] == 0)
            f = failures.get(k)
            result = "successful" if ok else (f["result"] if f else "not_run")
            statuses.append(
                MemberStatus(
                    ok=ok,
                    result=result,
                    message="" if ok else (f["message"] if f else "chunk not run"),
                    stats={"num_steps": int(sds["num_steps"].values[k])},
                )
            )
            row = {}
            for name in METRIC_DEFINITIONS:
                v = float(sds[name].values[k]) if name in sds else float("nan")
                row[name] = v if ok and math.isfinite(v) else None
            metrics.append(row)

        params = {k: np.asarray(v) for k, v in prepared.grid.members().items()}
        ok_mask = codes == 0
        ed_figures: list[dict[str, float | None]] | None = None
        with reporter.stage("outputs", "evaluating derived outputs"):
            ds, ed_figures = self._dataset(plan, prepared, sds, params, ok_mask, ts)

        loops = [
            jaxslip.ClosedLoop(c.model.module, c.controller.module, c.reference.module)
            for c in (m.config for m in plan.members)
        ]
        member_extra = []
        for k, loop in enumerate(loops):
            extra = {"effective_parameters": runs.effective_parameters(loop)}
            if ed_figures is not None:
                extra["error_dynamics"] = ed_figures[k]
            member_extra.append(extra)

        extra: dict[str, Any] = {
            "member_extra": member_extra,
            "sweep_run": {
                "store": SWEEP_STORE if store is not None else None,
                "chunk_size": chunk,
                "n_chunks": n_chunks,
                "chunks_computed": computed[0],
                "chunks_resumed": n_chunks - computed[0],
                "keep_trajectories": prepared.keep,
                "members_as": type(prepared.grid).__name__,
                "parameters": dict(prepared.params),  # store coordinate -> config path
                "store_parameters": list(prepared.grid.names),  # member_index: no sweep
                "first_chunk_s": round(res.timings.get("first_chunk_s", 0.0), 4),
                "other_chunks_s": round(res.timings.get("other_chunks_s", 0.0), 4),
            },
        }
        if ed_figures is not None:
            extra["error_dynamics_definitions"] = dict(
                jaxslip.control.analysis.ERROR_DYNAMICS_FIGURES
            )
        if cfg.compare is not None:
            extra["compare"] = {
                "table": cfg.compare.table,
                "source": cfg.compare.source,
                "metrics": list(cfg.compare.paper),
            }
            extra[cfg.compare.table] = runs.paper_comparison(
                loops,
                metrics,
                cfg.compare.paper,
                labels=[plan.label(m) for m in plan.members],
                parameters=[
                    {plan.coord_names[p]: v for p, v in m.values.items()} for m in plan.members
                ],
            )
        return RunResult(
            dataset=ds,
            members=statuses,
            metrics=metrics,
            metric_definitions=dict(METRIC_DEFINITIONS),
            extra=extra,
            context={"sweep": res, "prepared": prepared, "ok": ok_mask},
        )

    def _dataset(self, plan, prepared: _Prepared, sds, params, ok_mask, ts):
        """The named dataset of ``trajectories.zarr`` (and the error-dynamics figures)."""
        import jax.numpy as jnp
        import xarray as xr

        cfg = plan.config
        n = len(plan.members)
        coords: dict[str, Any] = {"member": ("member", np.arange(n)), **plan.sweep_coords()}
        data_vars: dict[str, Any] = {}
        for name, definition in METRIC_DEFINITIONS.items():
            v = np.where(ok_mask, np.asarray(sds[name].values, dtype=np.float64), np.nan)
            data_vars[name] = (("member",), v, {"description": definition})
        codes = np.asarray(sds["status"].values)
        present = sorted({int(c) for c in codes})
        names = {0: "successful"}
        names.update(
            {int(k): v for k, v in json.loads(sds["status"].attrs.get("codes", "{}")).items()}
        )
        data_vars["status"] = (
            ("member",),
            codes.astype(np.int16),
            {
                "long_name": "diffrax result code of the member's solve (0 = successful)",
                "flag_values": present,
                "flag_meanings": " ".join(names.get(c, "not_run") for c in present),
            },
        )
        data_vars["num_steps"] = (("member",), np.asarray(sds["num_steps"].values, np.int64), {})
        ed_figures = None
        if prepared.keep:
            with jaxslip.float64_mode():
                # Built in float64: kv = 2 sqrt(kp) traced in float32 would be rounded.
                jp = {k: jnp.asarray(v) for k, v in params.items()}
                models = eqx.filter_vmap(prepared.builder.model)(jp)
            traj = runs.runs_dataset(
                models, ts, sds["ys"].values, error_dynamics=prepared.error_dynamics
            )
            coords["time"] = traj["time"].variable
            data_vars |= {k: traj[k].variable for k in traj.data_vars}
            if prepared.error_dynamics:
                ed_figures = jaxslip.control.analysis.error_dynamics_figures(
                    traj, ok=ok_mask, t0=cfg.time.t0, t1=cfg.time.t1
                )
        ds = xr.Dataset(data_vars, coords=coords)
        ds.attrs.update(
            name=cfg.name,
            experiment=self.name,
            vehicle_model="closed_loop",
            plant=cfg.model.plant,
            controller=cfg.controller.law,
            reference=type(cfg.reference.module).__name__,
            sweep_store=SWEEP_STORE,
        )
        return ds, ed_figures

    # ---------------------------------------------------------------- plots

    def plot(self, name: str, plan: Plan, result: RunResult, path: Path, dpi: int) -> None:
        """Each figure is :mod:`jaxslip.plot`'s, titled and saved."""
        from jaxslip.plot import robot, sweeps

        what = {"xy_time": "position against time", "paths": "paths", "heatmap": "sweep",
                "error_dynamics": "error dynamics, eq. (17)-(22)"}  # fmt: skip
        title = f"{plan.config.name}: {what[name]}"
        desc = plan.config.description.strip().splitlines()
        if desc and len(desc[0]) <= 90:
            title += f"\n{desc[0]}"
        labels = [plan.label(m) for m in plan.members]
        if name == "heatmap":  # max radial error, or the RMS tracking error off a circle
            res = result.context["sweep"]
            metric = "max_radial_error_m"
            values = np.asarray(res.dataset[metric].values, dtype=np.float64)
            if not np.isfinite(values[np.asarray(result.context["ok"])]).any():
                metric = "rms_tracking_error_m"
            kind = "max radial error" if metric == "max_radial_error_m" else "RMS tracking error"
            fig = sweeps.heatmap(res, metric, units={metric: "m"}, log=True,
                                 title=f"{kind} over the grid ({res.grid.size} members)"
                                 )  # fmt: skip
            fig.suptitle(title)
        else:
            draw = {"xy_time": robot.xy_time, "paths": robot.paths,
                    "error_dynamics": robot.error_dynamics}[name]  # fmt: skip
            fig = draw(result.dataset, member_labels=labels, title=title)
        fig.savefig(path, dpi=dpi)  # the format from the suffix (output.format)
