"""The dynamics fits: :func:`fit_dynamics` (one model), :func:`fit_nested` (nested
sub-models in one program) and :func:`fit_multistart` (several starts)."""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from jaxslip._precision import float64_entry
from jaxslip.identification.dynamics._paths import _element_names
from jaxslip.identification.dynamics._prepare import _finish, _prepare, _z_of
from jaxslip.identification.dynamics._result import DynamicsFit
from jaxslip.identification.dynamics._solver import (
    _fanned_out,
    _lm_solve,
    _lm_solve_nested,
    _lm_solver,
)
from jaxslip.simulation.executors import InProcessExecutor
from jaxslip.simulation.integrate import SolverConfig
from jaxslip.vehicles.base import AbstractVehicleModel


def _check_budget(max_steps):
    if not (isinstance(max_steps, int) and max_steps > 0):
        raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")


@float64_entry
def fit_dynamics(
    model: AbstractVehicleModel | Sequence[AbstractVehicleModel],
    ts: Any,
    data: Mapping[str, Any] | Sequence[Mapping[str, Any]],
    *,
    params: Sequence[str],
    bounds: Mapping[str, tuple[float | None, float | None]] | None = None,
    sigma: Any = None,
    y0: Any = None,
    method: str = "single",
    n_segments: int = 8,
    continuity_weight: float = 100.0,
    config: SolverConfig | None = None,
    max_steps: int = 100,
    rtol: float = 1e-8,
    atol: float = 1e-8,
    stall_chi2: float | None = None,
    progress: Callable[[str], None] | None = None,
) -> DynamicsFit:
    """Fit model parameters to measured time series through the ODE solve.

    Arguments:
        model: the start model (its parameter values are the initial guess); or, to fit
            several runs of one vehicle together, a list with one model per run (the same
            vehicle under each run's inputs: one structure, e.g. ``Sampled`` inputs of equal
            length). The parameters are shared by all runs; their start is run 0's.
        ts: sample times, s, shape ``(n,)``, strictly increasing; the run starts at ``ts[0]``.
            With several runs, a list (one per run; lengths may differ).
        data: ``{channel: (n,) array}``: channels are state names (``model.state_names``) or
            keys of ``model.outputs``. Any subset; all finite. With several runs, a list
            (every run with the same channels).
        params: dotted paths of the fitted leaves (``"curve.mu_peak"``,
            ``"plant.wheel_loads"``, ...).
        bounds: ``{path: (lo, hi)}`` (either may be ``None``); the start must lie strictly
            inside. Without bounds a positive parameter is fitted in log (stays positive).
        sigma: noise standard deviation: a scalar for every channel, or per channel
            ``{channel: sigma}`` with a scalar or an ``(n,)`` array (per sample). Residuals
            are divided by it. A channel without one is normalised by the RMS of its data
            and the noise variance is then estimated from the residuals (``sigma2``). With
            several runs, one for all or a list (one per run).
        y0: initial state at ``ts[0]`` (known, not fitted); default
            ``model.default_initial_state()``. With several runs, one for all or a list.
        method: ``"single"`` or ``"multiple"`` shooting (see
            :mod:`jaxslip.identification.dynamics`; multiple shooting takes one run).
        n_segments: number of multiple-shooting segments (at most ``n - 1``).
        continuity_weight: weight of the scaled continuity residuals (multiple shooting).
        config: the solve (default :data:`DEFAULT_CONFIG`: Rodas4, rtol 1e-8, atol 1e-10,
            forward-mode adjoint); its ``adjoint`` picks forward- or reverse-mode Jacobians.
        max_steps, rtol, atol: Levenberg-Marquardt step budget and tolerances (on the
            unconstrained variables, of order one, and on the cost).
        stall_chi2: also stop at an accepted point whose next trial step would lower the
            chi-square (twice the cost) by less than this, by the Gauss-Newton model
            (default: never); such a fit counts as converged. A traced value: fits that
            differ only in it share one compiled program.
        progress: called on the host with a line after each Levenberg-Marquardt step
            (step, cost, wall time), e.g. ``print``. Its program has a host callback,
            which JAX does not keep in the persistent compilation cache, and each call
            with a new ``progress`` compiles anew: for watching a long fit, not for loops.

    Returns:
        A :class:`DynamicsFit`; it does not raise when the optimiser fails: check
        ``fit.success``.
    """
    _check_budget(max_steps)
    prep = _prepare(model, ts, data, params=params, bounds=bounds, sigma=sigma, y0=y0,
                    method=method, n_segments=n_segments, continuity_weight=continuity_weight,
                    config=config)  # fmt: skip
    problem = prep.problem
    ns = problem.y0.shape[1]
    z0 = jnp.asarray(np.concatenate([prep.z0_theta, np.zeros((prep.n_seg - 1) * ns)]))
    solver = _lm_solver(rtol, atol, stall_chi2, _step_reporter(progress, max_steps))
    jac_mode = "fwd" if problem.forward_jac() else "bwd"
    out = _lm_solve(problem, z0, solver, jnp.asarray(max_steps), jac_mode)
    return _finish(prep, problem, *out)


def _step_reporter(progress: Callable[[str], None] | None, max_steps: int):
    """``report(step, cost)`` for :class:`_Budgeted` that tells ``progress`` the step, its
    cost and the wall time since the first step (the first includes compilation)."""
    if progress is None:
        return None
    start: list[float] = []

    def report(step, cost) -> None:
        now = time.perf_counter()
        start[:] = start or [now]
        progress(
            f"Levenberg-Marquardt step {int(step)}/{max_steps}: cost {float(cost):.6g}, "
            f"{now - start[0]:.1f} s since the first step"
        )

    return report


@float64_entry
def fit_nested(
    model: AbstractVehicleModel | Sequence[AbstractVehicleModel],
    ts: Any,
    data: Mapping[str, Any] | Sequence[Mapping[str, Any]],
    *,
    params: Sequence[str],
    subsets: Sequence[Sequence[str]],
    values: Sequence[Mapping[str, Any]] | None = None,
    typical: Mapping[str, float] | None = None,
    bounds: Mapping[str, tuple[float | None, float | None]] | None = None,
    sigma: Any = None,
    y0: Any = None,
    config: SolverConfig | None = None,
    max_steps: int = 100,
    rtol: float = 1e-8,
    atol: float = 1e-8,
    stall_chi2: float | None = None,
    num_free: int | None = None,
    executor: Any = None,
    group_size: int | None = None,
) -> list[DynamicsFit | None]:
    """Fit several nested sub-models of one model, vmapped in one compiled program.

    Each sub-model frees a subset of ``params`` and holds the others at given values: the
    candidate models of a discrepancy diagnosis (a superset model with every candidate
    effect, each sub-model freeing one effect's parameters besides the baseline's and
    holding the others where they are absent). Every fit is single shooting (as
    :func:`fit_dynamics`, which is the case of one subset freeing everything); the
    programme is compiled once for a given number of sub-models and free slots, so
    later calls with other subsets, values and starts reuse it.

    Arguments:
        model, ts, data, sigma, y0, config, max_steps, rtol, atol, bounds: as for
            :func:`fit_dynamics` (one run or several).
        params: every parameter any sub-model frees (dotted paths); the transforms are
            built from the values in ``model``.
        subsets: per sub-model, the paths it frees (a subset of ``params``).
        stall_chi2: also stop a fit at an accepted point whose next trial step would lower
            its chi-square (the sum of squared normalised residuals) by less than this, by
            the Gauss-Newton model (a screening fit that can no longer improve by much;
            default: never).
            Such a fit counts as converged.
        values: per sub-model, ``{path: value}``: the start of a freed parameter or the
            held value of another (default: the value in ``model``).
        typical: ``{path: scale}`` for parameters started at 0 (their unknown is
            ``value / scale``).
        num_free: free slots per sub-model (default the largest subset); give a fixed
            number to reuse one compiled programme across calls with different subsets.
        executor: run the sub-models as tasks of a
            :class:`jaxslip.simulation.executors.AbstractExecutor`
            (``ProcessExecutor``, ``DaskExecutor``: other processes or machines), in
            groups of ``group_size``; default: all in one vmapped program here. The numbers
            are the same either way. A group whose task fails gives ``None`` for its
            sub-models (with a warning naming them and the error); the rest are kept.
        group_size: sub-models per task (default: spread evenly over the executor's
            workers). Every group has this size (the last one padded), so each worker
            compiles the program once.

    Returns:
        One :class:`DynamicsFit` per sub-model (its ``param_names`` the subset), or ``None``
        for a sub-model whose start does not solve.
    """
    _check_budget(max_steps)
    if group_size is not None and not (
        isinstance(group_size, int) and not isinstance(group_size, bool) and group_size >= 1
    ):
        raise ValueError(f"group_size must be a positive integer, got {group_size!r}")
    prep = _prepare(model, ts, data, params=params, bounds=bounds, sigma=sigma, y0=y0,
                    method="single", n_segments=1, continuity_weight=1.0, config=config,
                    typical=typical)  # fmt: skip
    names, start, problem = prep.names, prep.start, prep.problem
    kinds, lo, hi, scale = (
        problem.kinds, np.asarray(problem.lo), np.asarray(problem.hi), np.asarray(problem.scale)
    )  # fmt: skip
    offsets, k = {}, 0
    for nm in names:
        size = int(np.size(start[nm]))
        offsets[nm] = np.arange(k, k + size)
        k += size
    P = k
    # A subset may free a whole parameter or single elements of one ("coef[2]").
    offsets.update({e: np.asarray([i]) for i, e in enumerate(_element_names(names, start))})
    subsets = [list(s) for s in subsets]
    if not subsets:
        raise ValueError("subsets: give at least one sub-model")
    values = [dict(v) for v in values] if values is not None else [{} for _ in subsets]
    if len(values) != len(subsets):
        raise ValueError(f"values: {len(values)} entries for {len(subsets)} subsets")
    idx_rows = []
    for j, sub in enumerate(subsets):
        unknown = [s for s in sub if s not in offsets]
        if unknown:
            raise ValueError(f"subsets[{j}] frees {unknown}, which are not in params")
        idx_rows.append(np.concatenate([offsets[s] for s in sub]) if sub else np.zeros(0, int))
    F = max(max(len(r) for r in idx_rows), 1) if num_free is None else int(num_free)
    if any(len(r) > F for r in idx_rows):
        raise ValueError(f"num_free={F} is smaller than the largest subset")
    free_idx = np.stack([np.pad(r, (0, F - len(r)), constant_values=P) for r in idx_rows])
    z_fixed = np.tile(prep.z0_theta, (len(subsets), 1))
    for j, v in enumerate(values):
        for nm, x in v.items():
            if nm not in offsets:
                raise ValueError(f"values[{j}] names {nm!r}, which is not in params")
            a = np.broadcast_to(np.asarray(x, np.float64), start[nm].shape).ravel()
            o = offsets[nm]
            z_fixed[j, o] = _z_of(f"values[{j}][{nm!r}]", a, [kinds[i] for i in o], lo[o],
                                  hi[o], scale[o])  # fmt: skip
    for j in range(len(subsets)):
        bad = [e for e, i in zip(range(F), free_idx[j], strict=True)
               if i < P and not np.isfinite(z_fixed[j, i])]  # fmt: skip
        if bad:
            raise ValueError(f"subsets[{j}] frees an element started at 0 on a log scale")
    z0s = np.stack(
        [
            np.where(free_idx[j] < P, z_fixed[j, np.minimum(free_idx[j], P - 1)], 0.0)
            for j in range(len(subsets))
        ]  # fmt: skip
    )
    problem = eqx.tree_at(
        lambda p: (p.free_idx, p.z_fixed), problem, (jnp.asarray(free_idx), jnp.asarray(z_fixed))
    )
    solver = _lm_solver(rtol, atol, stall_chi2)
    jac_mode = "fwd" if problem.forward_jac() else "bwd"
    N = len(subsets)
    if executor is None or (isinstance(executor, InProcessExecutor) and group_size is None):
        outs = _lm_solve_nested(problem, jnp.asarray(z0s), solver, jnp.asarray(max_steps), jac_mode)
        per = [
            [outs[0][j], jax.tree.map(lambda x, j=j: x[j], outs[1])]
            + [np.asarray(x)[j] for x in outs[2:]]
            for j in range(N)
        ]
        errors = {}
    else:
        workers = getattr(executor, "workers", None) or getattr(executor, "n_workers", 1)
        group = group_size or -(-N // max(1, int(workers)))
        per, errors = _fanned_out(problem, free_idx, z_fixed, z0s, solver, max_steps,
                                  jac_mode, executor, group)  # fmt: skip
        for j, o in enumerate(per):
            if o is not None:  # the result code back as an optimistix result
                per[j] = [o[0], _result_of(o[1]), *o[2:]]
    if errors:
        lines = "; ".join(f"sub-model {j} ({subsets[j]}): {m}" for j, m in errors.items())
        warnings.warn(f"fit_nested: {len(errors)} sub-model fits failed: {lines}", stacklevel=2)
    fits = []
    for j in range(N):
        if per[j] is None:
            fits.append(None)
            continue
        pj = eqx.tree_at(
            lambda p: (p.free_idx, p.z_fixed),
            problem,
            (jnp.asarray(free_idx[j]), jnp.asarray(z_fixed[j])),
        )
        try:
            fits.append(_finish(prep, pj, *per[j]))
        except ValueError:
            fits.append(None)
    return fits


def _result_of(code) -> optx.RESULTS:
    """The optimistix result whose code is ``code``."""
    ok = optx.RESULTS.successful
    return eqx.tree_at(lambda r: r._value, ok, jnp.asarray(code, dtype=ok._value.dtype))


@dataclasses.dataclass(frozen=True, eq=False)
class MultiStartFit:
    """The result of :func:`fit_multistart`.

    Attributes:
        best: the fit of least cost among the successful ones (else among all that solved);
            ``None`` if no start solved.
        best_index: its start's index (``-1`` if none).
        fits: one :class:`DynamicsFit` per start (``None``: the start did not solve, or its
            task failed).
        costs: per start, the final cost ``0.5 * sum(r**2)`` (NaN for ``None``).
        starts: the starts, as given.
    """

    best: DynamicsFit | None
    best_index: int
    fits: list[DynamicsFit | None]
    costs: np.ndarray
    starts: list[dict[str, Any]]

    @property
    def success(self) -> bool:
        return self.best is not None and self.best.success

    @property
    def status(self) -> str:
        if self.best is None:
            return "no start solved"
        return self.best.status


@float64_entry
def fit_multistart(
    model: AbstractVehicleModel | Sequence[AbstractVehicleModel],
    ts: Any,
    data: Mapping[str, Any] | Sequence[Mapping[str, Any]],
    *,
    params: Sequence[str],
    starts: Sequence[Mapping[str, Any]],
    executor: Any = None,
    group_size: int | None = None,
    **kwargs: Any,
) -> MultiStartFit:
    """Fit the same parameters from several starts and keep the best (a local optimiser
    on a non-convex cost: a traction curve whose peak the runs barely reach, say).

    The starts run as one vmapped, once-compiled Levenberg-Marquardt program here, or, with
    ``executor``, as tasks of a :class:`jaxslip.simulation.executors.AbstractExecutor` in groups of
    ``group_size`` (see :func:`fit_nested`; the numbers are the same).

    Arguments:
        model, ts, data, params: as for :func:`fit_dynamics` (single shooting; one run or
            several).
        starts: per start, ``{path: value}`` for some or all of ``params`` (the others
            start at the model's value).
        executor, group_size: see :func:`fit_nested`.
        kwargs: ``bounds``, ``sigma``, ``y0``, ``config``, ``max_steps``, ``rtol``, ``atol``,
            ``typical``, as for :func:`fit_nested`.
    """
    starts = [dict(s) for s in starts]
    if not starts:
        raise ValueError("starts: give at least one start")
    params = [params] if isinstance(params, str) else list(params)
    for j, s in enumerate(starts):
        bad = [k for k in s if k not in params]
        if bad:
            raise ValueError(f"starts[{j}] names {bad}, which are not in params {params}")
    fits = fit_nested(model, ts, data, params=params, subsets=[params] * len(starts),
                      values=starts, executor=executor, group_size=group_size,
                      **kwargs)  # fmt: skip
    costs = np.asarray([np.nan if f is None else f.cost for f in fits])
    pool = [j for j, f in enumerate(fits) if f is not None and f.success]
    pool = pool or [j for j, f in enumerate(fits) if f is not None]
    best = min(pool, key=lambda j: costs[j]) if pool else -1
    return MultiStartFit(fits[best] if pool else None, best, fits, costs, starts)
