"""Tuned gains put to the test: the start and the tuned gains run on every scenario member
(:func:`compare_runs`, :func:`run_table`), and a grid search over the same gains with the
same loss (:func:`grid_losses`, :func:`grid_search`), for comparison with the gradient's
result (see :mod:`jaxslip.identification.tuning`)."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float

from jaxslip._precision import float64_entry
from jaxslip.control.closed_loop import ClosedLoop
from jaxslip.control.references import Circle
from jaxslip.identification.dynamics._paths import _place
from jaxslip.identification.tuning._loss import TrackingLoss
from jaxslip.identification.tuning._optimize import TuneResult
from jaxslip.identification.tuning._problem import TuningProblem
from jaxslip.simulation.integrate import SolverConfig, simulate_batch, stack_models

if TYPE_CHECKING:
    import xarray as xr

__all__ = [
    "RUN_METRICS",
    "GridSearch",
    "compare_runs",
    "evaluate_runs",
    "grid_losses",
    "grid_search",
    "run_table",
]

RUN_METRICS = {
    "loss": "the run's tracking loss (the problem's TrackingLoss): w_mse mse + w_max smooth_max "
    "+ w_effort effort",
    "mse_m2": "mean over the save grid of the squared tracking error, m^2",
    "smooth_max_radial_error_m": "power mean (p = TrackingLoss.power) of the radial error "
    "(circle) or tracking error, m: a smooth surrogate of its maximum",
    "max_radial_error_m": "maximum over the save grid of the radial error (circle) or tracking "
    "error, m",
    "effort_N2m2": "mean over the save grid of tau1^2 + tau2^2 + tau3^2, (N m)^2",
}
"""The figures of one run in :func:`compare_runs` and :func:`run_table`, with their units."""

_STATES = {"x": "X", "y": "Y", "psi": "psi"}  # dataset name -> state of the closed loop
_NOT_SCENARIO = ("run", "time", "gains", "scenario")


# --------------------------------------------------------------------------------------
# Runs of a batch, and the start and tuned gains on every member
# --------------------------------------------------------------------------------------


@float64_entry
def evaluate_runs(
    models: ClosedLoop,
    ts: Float[ArrayLike, " n"],
    ys: Float[ArrayLike, "b n s"],
    loss: TrackingLoss | None = None,
) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Loss, its parts and the outputs of a batch of solved runs (float64).

    Arguments:
        models: a stacked batch of closed loops (:func:`jaxslip.stack_models`), ``b`` members.
        ts: the shared save times, s, shape ``(n,)``.
        ys: the solved states, shape ``(b, n, s)``.
        loss: the per-run loss (default :class:`TrackingLoss`).

    Returns:
        ``(loss (b,), parts {mse, max, effort: (b,)}, outputs {name: (b, n)})``.
    """
    loss = TrackingLoss() if loss is None else loss
    ts = jnp.asarray(ts, dtype=jnp.float64)
    ys = jnp.asarray(ys, dtype=jnp.float64)
    outs = eqx.filter_vmap(lambda m, y: m.evaluate_outputs(ts, y))(models, ys)
    total, parts = eqx.filter_vmap(lambda m, y: loss(m, ts, y))(models, ys)
    to_np = lambda d: {k: np.asarray(v) for k, v in d.items()}  # noqa: E731
    return np.asarray(total), to_np(parts), to_np(outs)


@float64_entry
def compare_runs(
    problem: TuningProblem, result: TuneResult, *, config: SolverConfig | None = None
) -> xr.Dataset:
    """The start and the tuned gains run on every scenario member, as a Dataset with units.

    The ``2 M`` runs (``M = problem.num_members``) are solved in one vmapped batch from the
    members' start states, on the problem's save grid, and scored with its loss.

    Arguments:
        problem: the tuning problem (:func:`make_problem`): the start gains, the members,
            the save grid and the loss.
        result: :func:`tune_gains`'s result on it: the tuned gains.
        config: the solve (default ``problem.config``); forward mode is used whatever its
            adjoint (no gradient is taken).

    Returns:
        Dims ``(run, time)``: runs ``0..M-1`` at the start gains, ``M..2M-1`` at the tuned
        ones. Coordinates ``time`` (s), ``gains`` (``"initial"``, ``"tuned"``),
        ``scenario`` (the member's index) and one per scenario path, named by its last
        part (``mu_peak``). Over ``(run, time)``: ``x``, ``y`` (m), ``psi`` (rad),
        ``x_ref``, ``y_ref``, ``tracking_error`` and, on a circle, ``radial_error`` (m).
        Over ``run``: ``status`` (the solve's diffrax result: ``"successful"``,
        ``"max_steps_reached"``, ...) and the figures of :data:`RUN_METRICS` (``loss``;
        ``mse_m2``, m^2; ``smooth_max_radial_error_m``, ``max_radial_error_m``, m;
        ``effort_N2m2``, (N m)^2), NaN where the run failed.
    """
    import xarray as xr

    M = problem.num_members
    models = []
    for model in (problem.model, result.model):
        for i in range(M):
            if problem.scenario_paths:
                values = [v[i] for v in problem.scenario_values]
                model_i = _place(model, problem.scenario_paths, values)
            else:
                model_i = model
            models.append(model_i)
    batch = stack_models(models)
    config = problem.config if config is None else config
    sol = simulate_batch(
        batch,
        np.concatenate([np.asarray(problem.y0s)] * 2),
        t0=problem.t0,
        t1=problem.t1,
        ts=problem.ts,
        config=dataclasses.replace(config, adjoint="forward"),
    )
    ts = np.asarray(sol.ts)[0]  # the shared save grid
    totals, parts, outs = evaluate_runs(batch, ts, sol.ys, problem.loss)
    ok = np.asarray(sol.ok)
    circle = isinstance(problem.model.reference, Circle)
    r = np.asarray(outs["radial_error"] if circle else outs["tracking_error"])
    units = problem.model.trajectory_units()
    coords: dict[str, Any] = {
        "run": np.arange(2 * M),
        "time": ("time", ts, {"units": "s"}),
        "gains": ("run", np.repeat(["initial", "tuned"], M)),
        "scenario": ("run", np.tile(np.arange(M), 2)),
    }
    for p, v in zip(problem.scenario_paths, problem.scenario_values, strict=True):
        coords[p.split(".")[-1]] = ("run", np.tile(np.asarray(v), 2))
    ys = np.asarray(sol.ys)
    names = list(problem.model.state_names)
    data: dict[str, Any] = {
        k: (("run", "time"), ys[..., names.index(s)], {"units": units[s]})
        for k, s in _STATES.items()
    }
    signals = ["x_ref", "y_ref", "tracking_error"] + (["radial_error"] if circle else [])
    for k in signals:
        data[k] = (("run", "time"), np.asarray(outs[k]), {"units": units[k]})
    figures = {
        "loss": totals,
        "mse_m2": parts["mse"],
        "smooth_max_radial_error_m": parts["max"],
        "max_radial_error_m": np.max(r, axis=1),
        "effort_N2m2": parts["effort"],
    }
    data["status"] = (("run",), np.where(ok, "successful", sol.status_names()).astype(str))
    for k, v in figures.items():
        data[k] = (("run",), np.where(ok, v, np.nan), {"description": RUN_METRICS[k]})
    return xr.Dataset(data, coords=coords)


def run_table(runs: xr.Dataset) -> list[dict[str, Any]]:
    """The runs of :func:`compare_runs` as rows of plain numbers (JSON-ready).

    Returns:
        One dict per run: ``run``, ``gains``, ``scenario``, the scenario values by name,
        ``status``, and the figures of :data:`RUN_METRICS` (``None`` where it failed).
    """
    scen = [c for c in runs.coords if c not in _NOT_SCENARIO and runs[c].dims == ("run",)]
    rows = []
    for k in range(runs.sizes["run"]):
        status = str(runs["status"].values[k])
        row: dict[str, Any] = {
            "run": k,
            "gains": str(runs["gains"].values[k]),
            "scenario": int(runs["scenario"].values[k]),
            **{c: float(runs[c].values[k]) for c in scen},
            "status": status,
        }
        ok = status == "successful"
        row.update({m: float(runs[m].values[k]) if ok else None for m in RUN_METRICS})
        rows.append(row)
    return rows


# --------------------------------------------------------------------------------------
# Grid search
# --------------------------------------------------------------------------------------


@eqx.filter_jit
def _grid_chunk(problem: TuningProblem, zs):
    def one(z):
        L, (ok, *_r) = problem.member_values(z)
        total, _ = problem.combine(L, ok)
        return jnp.where(jnp.any(ok), total, jnp.nan), jnp.sum(~ok)

    return jax.vmap(one)(zs)


@float64_entry
def grid_losses(
    problem: TuningProblem, gains: Float[ArrayLike, "k p"], chunk_size: int = 64
) -> tuple[np.ndarray, np.ndarray]:
    """The robust loss at each of ``k`` gain vectors (forward solves only, vmapped in chunks).

    Arguments:
        problem: from :func:`make_problem`.
        gains: shape ``(k, p)``, the flattened gains in the order of ``problem.names``
            (per-axis gains contribute 3 columns).
        chunk_size: gain vectors per compiled batch (the last chunk is padded).

    Returns:
        ``(loss, num_failed)``, shapes ``(k,)``; ``loss`` is NaN where every member failed.
    """
    g = np.asarray(gains, dtype=np.float64)
    p = int(problem.g0.shape[0])
    if g.ndim != 2 or g.shape[1] != p:
        raise ValueError(f"gains must have shape (k, {p}), got {g.shape}")
    if not np.all(g > 0):
        raise ValueError("gains must be > 0")
    fwd = dataclasses.replace(problem.config, adjoint="forward")
    prob = dataclasses.replace(problem, config=fwd)
    zs = np.log(g / np.asarray(problem.g0))
    out_l, out_f = [], []
    for i in range(0, zs.shape[0], chunk_size):
        chunk = zs[i : i + chunk_size]
        pad = chunk_size - chunk.shape[0]
        if pad:
            chunk = np.concatenate([chunk, np.repeat(chunk[-1:], pad, axis=0)])
        L, f = _grid_chunk(prob, jnp.asarray(chunk))
        out_l.append(np.asarray(L)[: chunk_size - pad])
        out_f.append(np.asarray(f)[: chunk_size - pad])
    return np.concatenate(out_l), np.concatenate(out_f)


@dataclasses.dataclass(frozen=True, eq=False)
class GridSearch:
    """The result of :func:`grid_search`: the robust loss over a grid of gains.

    Attributes:
        names: the gains' paths, in the order of the grid's axes.
        axes: ``{path: (n_i,) values}``, in controller units.
        losses: the robust loss at every point, shape ``(n_1, ..., n_p)``; NaN where every
            member failed.
        num_failed: failed member solves at every point, same shape.
        num_members: the scenario members solved at every point, ``M``.
        wall_time_s: the search's wall time, s (compilation included).
        tuned: the gradient tuning compared with (:func:`tune_gains` on the same problem),
            or ``None``.
        status: ``"successful"`` (some point has a loss) or ``"failed"`` (every member
            failed at every point).
    """

    names: tuple[str, ...]
    axes: dict[str, np.ndarray]
    losses: np.ndarray
    num_failed: np.ndarray
    num_members: int
    wall_time_s: float
    tuned: TuneResult | None = None

    @property
    def status(self) -> str:
        return "successful" if self.best_index is not None else "failed"

    @property
    def num_points(self) -> int:
        return int(self.losses.size)

    @property
    def num_simulations(self) -> int:
        """Member solves done: points x members."""
        return self.num_points * self.num_members

    @property
    def best_index(self) -> tuple[int, ...] | None:
        """The grid index of the lowest loss (``None`` if every point failed)."""
        finite = np.isfinite(self.losses)
        if not finite.any():
            return None
        flat = int(np.argmin(np.where(finite, self.losses, np.inf)))
        return tuple(int(i) for i in np.unravel_index(flat, self.losses.shape))

    @property
    def best_loss(self) -> float | None:
        i = self.best_index
        return None if i is None else float(self.losses[i])

    @property
    def best_gains(self) -> dict[str, float] | None:
        """The gains at the lowest loss, by path (``None`` if every point failed)."""
        i = self.best_index
        if i is None:
            return None
        return {n: float(self.axes[n][j]) for n, j in zip(self.names, i, strict=True)}

    def to_dict(self) -> dict[str, Any]:
        """The search as plain numbers (JSON-ready), the losses left out: ``gains``
        (paths), ``axes`` (by the path's last part: ``kp``), ``num_points``,
        ``num_simulations``, ``num_failed_solves``, ``best_loss``, ``best_gains``,
        ``wall_time_s`` (s) and, against :attr:`tuned` (``None`` without it):
        ``tuned_loss``, ``tuned_over_grid_best`` (the loss ratio), ``within_5_percent``
        and ``simulation_ratio`` (the tuning's solves over the grid's)."""
        best, res = self.best_loss, self.tuned
        vs = best is not None and res is not None
        return {
            "gains": list(self.names),
            "axes": {n.split(".")[-1]: np.asarray(self.axes[n]).tolist() for n in self.names},
            "num_points": self.num_points,
            "num_simulations": self.num_simulations,
            "num_failed_solves": int(self.num_failed.sum()),
            "best_loss": best,
            "best_gains": self.best_gains,
            "wall_time_s": self.wall_time_s,
            "tuned_loss": None if res is None else res.loss,
            "tuned_over_grid_best": res.loss / best if vs else None,
            "within_5_percent": bool(res.loss <= 1.05 * best) if vs else None,
            "simulation_ratio": None if res is None else res.num_simulations / self.num_simulations,
        }

    def summary(self) -> str:
        """One line: the grid's best against the gradient tuning's loss and solves."""
        d = self.to_dict()
        if d["best_loss"] is None:
            return f"grid search: every member failed at all {self.num_points} points"
        line = f"grid best loss {d['best_loss']:.6g} with {d['num_simulations']} solves"
        if self.tuned is None:
            return line
        return (
            f"{line}; gradient tuning {self.tuned.loss:.6g} with "
            f"{self.tuned.num_simulations} solves (loss ratio {d['tuned_over_grid_best']:.4f}, "
            f"simulation ratio {d['simulation_ratio']:.3f})"
        )


def grid_search(
    problem: TuningProblem,
    axes: Mapping[str, Float[ArrayLike, " n"]],
    *,
    tuned: TuneResult | None = None,
    chunk_size: int = 64,
) -> GridSearch:
    """The robust loss over the product grid of the axes (forward solves only).

    Arguments:
        problem: the tuning problem (:func:`make_problem`), scalar gains only.
        axes: ``{gain path: (n_i,) values > 0}``, one per tuned gain (``problem.names``),
            in controller units; the grid's axes follow ``problem.names``.
        tuned: a :func:`tune_gains` result on the same problem, to compare with.
        chunk_size: gain points per compiled, vmapped batch (see :func:`grid_losses`).

    Returns:
        A :class:`GridSearch`.
    """
    if set(axes) != set(problem.names):
        raise ValueError(
            f"axes must give one axis per tuned gain {list(problem.names)}, got {list(axes)}"
        )
    per_axis = [n for n, s in zip(problem.names, problem.shapes, strict=True) if s != ()]
    if per_axis:
        raise ValueError(f"a grid search needs scalar gains; per-axis: {', '.join(per_axis)}")
    values = {n: np.asarray(axes[n], dtype=np.float64) for n in problem.names}
    for n, v in values.items():
        if v.ndim != 1 or v.size == 0:
            raise ValueError(f"axes[{n!r}] must be a non-empty 1-D array, got shape {v.shape}")
    grids = np.meshgrid(*values.values(), indexing="ij")
    mesh = np.stack(grids, axis=-1).reshape(-1, len(values))
    started = time.perf_counter()
    losses, failed = grid_losses(problem, mesh, chunk_size=chunk_size)
    shape = tuple(v.size for v in values.values())
    return GridSearch(
        names=tuple(problem.names),
        axes=values,
        losses=losses.reshape(shape),
        num_failed=failed.reshape(shape),
        num_members=problem.num_members,
        wall_time_s=time.perf_counter() - started,
        tuned=tuned,
    )
