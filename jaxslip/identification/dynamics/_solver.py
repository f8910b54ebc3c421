"""Levenberg-Marquardt for the dynamics fits: optimistix's with a traced step budget and
a stall test (:class:`_Budgeted`), one fit's compiled program, the vmapped program of
nested sub-models and its fan-out over an executor."""

from __future__ import annotations

import dataclasses
import math
import numbers
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jax.flatten_util import ravel_pytree

from jaxslip._batching import vmap_skip_one
from jaxslip._precision import float64_mode
from jaxslip.identification.dynamics._problem import _value_and_jac
from jaxslip.simulation.executors import ChunkFailed

REJECTED_STALL_FACTOR = 10.0
"""See :class:`_Budgeted`: after a rejected step, a trial promising less than this many
times the stall threshold ends the fit."""


class _Budgeted(optx.AbstractLeastSquaresSolver):
    """``solver`` stopped after ``budget`` steps (result ``nonlinear_max_steps_reached``),
    or, as converged, at an accepted point whose next trial step, by the Gauss-Newton model
    there, would lower the chi-square (twice the cost) by less than ``stall``:
    ``|r|^2 - |r + J d|^2`` for the residuals ``r``, the Jacobian ``J`` and the proposed
    step ``d`` (``stall = -inf``: never).

    Both are traced arrays: optimistix's own ``max_steps`` is static, so fits that differ
    only in their step budget (a screening batch and a converged refit) would otherwise each
    compile their own program (measured: 7-15 s each for the wheel).

    The stall test: optimistix stops only once the unknowns have settled as well, and a
    parameter that runs off towards a value where it no longer matters (an actuator lag's
    log T towards -inf) never settles: measured, 30 steps, 20 of them rejected, for a
    chi-square change of 0.03, while the damping grew until the trial steps promised
    nothing. A far start, where the damping is still growing onto a good step, is promised
    much and goes on (measured: a torque limit whose first 7 trial steps were rejected went
    on to halve its chi-square). The undamped Gauss-Newton decrement would not do: it does
    not depend on a parameter's scale, so a parameter whose sensitivity has vanished (that
    lag) still promises the whole projection of the residuals.

    After a rejected trial step the fit also stops, at its accepted point, once the next
    trial promises less than ``REJECTED_STALL_FACTOR * stall``: the model has just been
    wrong about a gain of that size. With a Jacobian that is accurate to a fraction of a
    percent (``SolverConfig(differentiate_jacobian=False)``) the Gauss-Newton step at the
    optimum promises the error's share of the gradient, is rejected, and optimistix's step
    size, grown by every accepted step, takes a long run of rejections to bite: measured
    on a robot's calibration, 28 rejected trial steps each promising 0.005 of chi-square
    before one gaining 7e-5 was accepted (48 steps instead of 20)."""

    solver: optx.AbstractLeastSquaresSolver
    budget: jax.Array
    stall: jax.Array
    # Called on the host as ``report(step, cost)`` after each step (a host callback: such a
    # program is not kept in JAX's persistent cache, so only when progress is asked for).
    report: Any = eqx.field(static=True, default=None)

    @property
    def rtol(self):
        return self.solver.rtol

    @property
    def atol(self):
        return self.solver.atol

    @property
    def norm(self):
        return self.solver.norm

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        inner = self.solver.init(fn, y, args, options, f_struct, aux_struct, tags)
        r0 = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), f_struct)
        return inner, jnp.zeros((), jnp.int32), jnp.zeros((), bool), r0

    def step(self, fn, y, args, options, state, tags):
        inner, k, stalled, r0 = state
        before = getattr(inner, "num_accepted_steps", None)
        y, inner, aux = self.solver.step(fn, y, args, options, inner, tags)
        f_info = getattr(inner, "f_info", None)
        # (a state that is not Gauss-Newton's never stalls and keeps no start residuals)
        if before is not None and isinstance(f_info, optx.FunctionInfo.ResidualJac):
            r, J = f_info.residual, f_info.jac.as_matrix()
            d = ravel_pytree(inner.y_eval)[0] - ravel_pytree(y)[0]
            gain = jnp.sum(jnp.square(r)) - jnp.sum(jnp.square(r + J @ d))
            accepted = inner.num_accepted_steps > before
            promise = jnp.where(accepted, self.stall, REJECTED_STALL_FACTOR * self.stall)
            stalled = stalled | (gain < promise)
            # The first step evaluates the start (and accepts it): its residuals are the
            # start's, so the fit's initial cost needs no solve of its own.
            r0 = jax.tree.map(lambda a, b: jnp.where(k == 0, a, b), r, r0)
            if self.report is not None:
                jax.debug.callback(self.report, k + 1, 0.5 * jnp.sum(jnp.square(r)))
        return y, (inner, k + 1, stalled, r0), aux

    def terminate(self, fn, y, args, options, state, tags):
        inner, k, stalled, _ = state
        done, result = self.solver.terminate(fn, y, args, options, inner, tags)
        spent = k >= self.budget
        result = optx.RESULTS.where(
            spent & jnp.invert(done | stalled), optx.RESULTS.nonlinear_max_steps_reached, result
        )
        return done | stalled | spent, result

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return self.solver.postprocess(fn, y, aux, args, options, state[0], tags, result)


def _lm_solver(rtol, atol, stall_chi2=None, report=None) -> _Budgeted:
    """Levenberg-Marquardt with its tolerances, step budget and stall test as arrays
    (traced): a loose screening fit and a converged refit share one compiled program. The
    budget is set by :func:`_lm_core`."""
    for name, v in (("rtol", rtol), ("atol", atol)) + (
        () if stall_chi2 is None else (("stall_chi2", stall_chi2),)
    ):
        ok = isinstance(v, numbers.Real) and not isinstance(v, bool)
        if not (ok and math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive finite number, got {v!r}")
    lm = optx.LevenbergMarquardt(rtol=jnp.asarray(float(rtol)), atol=jnp.asarray(float(atol)))
    stall = -math.inf if stall_chi2 is None else float(stall_chi2)
    return _Budgeted(lm, jnp.zeros((), jnp.int32), jnp.asarray(stall), report)


def _lm_core(problem, z0, solver, max_steps, jac_mode):
    """Levenberg-Marquardt from ``z0`` (``max_steps`` a traced integer: see
    :class:`_Budgeted`); returns the optimum, the optimistix result and step
    count, and, at the optimum, all residuals and their Jacobian w.r.t. ``z``, and the
    residuals at the start.

    The residuals and Jacobian at the optimum are the ones the last accepted step computed
    (optimistix keeps them in its state), so no further differentiated solve is compiled:
    compiling one costs as much as the whole Levenberg-Marquardt program (10-20 s for the
    robot). Only if the solver's state does not carry them (another optimistix version)
    are they recomputed. The residuals at the start are the first step's (its evaluation
    point is the start), so a fit compiles one differentiated solve and no other."""
    TRACE_COUNTS["lm"] += 1
    sol = optx.least_squares(
        problem.residuals,
        eqx.tree_at(lambda b: b.budget, solver, jnp.asarray(max_steps, jnp.int32)),
        z0,
        options={"jac": jac_mode},
        max_steps=None,
        throw=False,
    )
    f_info = getattr(sol.state[0], "f_info", None)  # the inner state of _Budgeted's
    if isinstance(f_info, optx.FunctionInfo.ResidualJac):
        r, jac = f_info.residual, f_info.jac.as_matrix()
        r0 = sol.state[3]  # kept by _Budgeted from the first step (max_steps >= 1)
    else:  # pragma: no cover - optimistix versions without the state field
        r, jac = _value_and_jac(problem.raw_residuals, sol.value, problem.forward_jac())
        r0 = problem.raw_residuals(z0)
    return sol.value, sol.result, sol.stats["num_steps"], r, jac, r0


_lm_solve = eqx.filter_jit(_lm_core)


TRACE_COUNTS = {"fit_nested": 0, "lm": 0}
"""Traces of the vmapped nested-fit program and of any Levenberg-Marquardt fit (tests check
that a second call, with another step budget too, reuses its program)."""


@eqx.filter_jit
def _lm_solve_nested(problem, z0s, solver, max_steps, jac_mode):
    """:func:`_lm_core` vmapped over sub-models: ``problem.free_idx``, ``problem.z_fixed``
    and the starts ``z0s`` carry a leading sub-model axis."""
    TRACE_COUNTS["fit_nested"] += 1
    axes = eqx.tree_at(
        lambda p: (p.free_idx, p.z_fixed),
        jax.tree.map(lambda _: None, problem),
        (0, 0),
        is_leaf=lambda x: x is None,
    )
    fn = lambda p, z0: _lm_core(p, z0, solver, max_steps, jac_mode)  # noqa: E731
    return vmap_skip_one(fn, (axes, 0))(problem, z0s)


@dataclasses.dataclass(frozen=True)
class _NestedGroup:
    """A group of sub-models of one nested fit, run as an executor task: the shared
    ``problem`` (model, data, transforms) and solver, ``self(piece)`` for the group's
    ``(free_idx, z_fixed, z0s)`` (each with a leading sub-model axis). Returns the
    optimiser's outputs as NumPy (the result codes as ints), so nothing JAX-specific
    travels back."""

    problem: Any
    solver: Any
    max_steps: int
    jac_mode: str

    def __call__(self, piece):
        free_idx, z_fixed, z0s = piece
        with float64_mode():
            problem = eqx.tree_at(
                lambda p: (p.free_idx, p.z_fixed),
                self.problem,
                (jnp.asarray(free_idx), jnp.asarray(z_fixed)),
            )
            outs = _lm_solve_nested(
                problem, jnp.asarray(z0s), self.solver, jnp.asarray(self.max_steps), self.jac_mode
            )
            z, res, *rest = outs
            return (np.asarray(z), np.asarray(res._value), *(np.asarray(x) for x in rest))


def _fanned_out(problem, free_idx, z_fixed, z0s, solver, max_steps, jac_mode, executor, group):
    """The nested fit's sub-models in groups of ``group`` (the last padded with copies of
    its last sub-model, so every task has one shape and a worker compiles once), one task
    per group through ``executor``. A group whose task failed gives ``None`` outputs for
    its sub-models (with the error), the others are kept."""
    N = free_idx.shape[0]
    fn = _NestedGroup(
        eqx.tree_at(lambda p: (p.free_idx, p.z_fixed), problem, (free_idx[:1], z_fixed[:1])),
        solver,
        max_steps,
        jac_mode,
    )
    pieces = []
    for lo in range(0, N, group):
        idx = np.minimum(np.arange(lo, lo + group), N - 1)
        pieces.append((free_idx[idx], z_fixed[idx], z0s[idx]))
    per: list[Any] = [None] * N
    errors: dict[int, str] = {}
    for g, out in executor.map_shared(fn, pieces):
        lo = g * group
        for k in range(min(group, N - lo)):
            if isinstance(out, ChunkFailed):
                errors[lo + k] = out.message
            else:
                per[lo + k] = [x[k] for x in out]
    return per, errors
