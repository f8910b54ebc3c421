"""The optimisation: optax optimisers by name, learning-rate schedules, the compiled step
(the robust loss and its gradient over every member, a step that skips a bad gradient),
:func:`tune_gains` and its :class:`TuneResult` (see :mod:`jaxslip.identification.tuning`)."""

from __future__ import annotations

import collections
import dataclasses
import functools
import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import ArrayLike

from jaxslip._precision import float64_entry
from jaxslip.control.closed_loop import ClosedLoop
from jaxslip.identification.dynamics._paths import _place
from jaxslip.identification.tuning._loss import TrackingLoss
from jaxslip.identification.tuning._problem import TuningProblem, make_problem
from jaxslip.simulation.integrate import SolverConfig

__all__ = [
    "SCHEDULES",
    "TRACE_COUNTS",
    "TuneResult",
    "learning_rates",
    "make_optimizer",
    "tune_gains",
]

TRACE_COUNTS: collections.Counter[str] = collections.Counter()
"""How often the compiled tuning step has been traced (a test hook for recompilation)."""

SCHEDULES = ("constant", "cosine", "exponential")


@functools.cache
def _named_optimizer(name: str) -> optax.GradientTransformation:
    # Cached per name, with the hyperparameters injected into the optimiser *state*: the
    # compiled step then sees the same static transformation on every call, and a new
    # learning rate (or schedule value) is just a new array, never a recompilation.
    fn = getattr(optax, name, None)
    if name.startswith("_") or not callable(fn):
        raise ValueError(f"unknown optax optimiser {name!r} (e.g. adam, adamw, sgd, rmsprop)")
    try:
        opt = optax.inject_hyperparams(fn)(learning_rate=1.0)
    except TypeError as e:
        raise ValueError(f"optax.{name} does not take a learning_rate: {e}") from None
    if not isinstance(opt, optax.GradientTransformation):
        raise ValueError(f"optax.{name} is not an optimiser (got {type(opt).__name__})")
    return opt


def make_optimizer(name: str | optax.GradientTransformation) -> optax.GradientTransformation:
    """An optax optimiser by name (any optax function taking ``learning_rate``: ``"adam"``,
    ``"adamw"``, ``"sgd"``, ``"rmsprop"``, ...), with the learning rate injected into its
    state; or a ready ``optax.GradientTransformation`` (returned as is, its own learning
    rate and schedule apply)."""
    if isinstance(name, optax.GradientTransformation):
        return name
    if not isinstance(name, str):
        raise TypeError(
            f"optimizer must be a name or an optax.GradientTransformation, got {name!r}"
        )
    return _named_optimizer(name)


def learning_rates(
    learning_rate: float, steps: int, schedule: str = "constant", final_fraction: float = 0.1
) -> np.ndarray:
    """Learning rate per evaluation: ``"constant"``, ``"cosine"`` (decays to
    ``final_fraction * learning_rate`` at the last step) or ``"exponential"`` (geometric
    decay to the same)."""
    if not (
        isinstance(learning_rate, (int, float))
        and math.isfinite(learning_rate)
        and learning_rate > 0
    ):
        raise ValueError(f"learning_rate must be finite and > 0, got {learning_rate!r}")
    if schedule not in SCHEDULES:
        raise ValueError(f"schedule must be one of {SCHEDULES}, got {schedule!r}")
    if not (0 < final_fraction <= 1):
        raise ValueError(f"final_fraction must be in (0, 1], got {final_fraction!r}")
    k = np.arange(steps) / max(steps - 1, 1)
    if schedule == "constant":
        f = np.ones(steps)
    elif schedule == "cosine":
        f = final_fraction + (1 - final_fraction) * 0.5 * (1 + np.cos(np.pi * k))
    else:
        f = final_fraction**k
    return learning_rate * f


@eqx.filter_jit
def _step(problem: TuningProblem, opt, z, state, lr):
    TRACE_COUNTS["tune_step"] += 1
    if isinstance(getattr(state, "hyperparams", None), dict):
        state = state._replace(hyperparams={**state.hyperparams, "learning_rate": lr})
    L, g, (ok, parts, codes, steps) = problem.member_values_and_grads(z)
    total, w = problem.combine(L, ok)
    grad = jnp.sum(w[:, None] * g, axis=0)
    good = jnp.any(ok) & jnp.isfinite(total) & jnp.all(jnp.isfinite(grad))
    grad = jnp.where(good, grad, 0.0)
    updates, new_state = opt.update(grad, state, z)
    new_z = jnp.where(good, z + updates, z)
    # A skipped step leaves the optimiser state as it was (no moments from a bad gradient).
    new_state = jax.tree.map(lambda a, b: jnp.where(good, a, b), new_state, state)
    info = dict(
        loss=jnp.where(jnp.any(ok), total, jnp.nan),
        grad=grad,
        ok=ok,
        member_loss=jnp.where(ok, L, jnp.nan),
        parts=parts,
        codes=codes,
        steps=steps,
        good=good,
    )
    return new_z, new_state, info


@dataclasses.dataclass(frozen=True, eq=False)
class TuneResult:
    """The result of :func:`tune_gains`.

    Attributes:
        model: the closed loop with the best gains found (lowest evaluated loss).
        gains: best gains by path (float, or ``(3,)`` array for per-axis gains).
        initial_gains: the start gains by path.
        loss, initial_loss: robust loss at the best and at the start gains.
        history: per evaluation ``k = 0..K-1`` (the gains at which the loss and gradient
            were computed): ``loss`` (K,), ``gains`` {path: (K, ...)}, ``grad_norm`` (K,),
            ``num_failed`` (K,), ``skipped`` (K,) bool, ``member_loss`` (K, M),
            ``parts`` {mse, max, effort: (K, M)}.
        status: ``"converged"`` (gradient norm below ``gtol``), ``"max_steps"`` or
            ``"failed"`` (see :attr:`message`).
        message: why it stopped, and which members failed and how.
        num_simulations: member solves done (each with its derivative: tangents in forward
            mode, an adjoint solve in reverse mode): evaluations x members.
        best_iteration: index into the history of the evaluation whose gains are
            returned (0-based; :meth:`summary` counts evaluations from 1).
        scenario_paths, scenario_values: the members (paths, and ``(M,)`` values each).
        risk: the risk measure over the members that :attr:`loss` is (``"mean"``,
            ``"cvar"``, ``"max"``).
        wall_time_s: the tuning's wall time, s (compilation included).
    """

    model: ClosedLoop
    gains: dict[str, Any]
    initial_gains: dict[str, Any]
    loss: float
    initial_loss: float
    history: dict[str, Any]
    status: str
    message: str
    num_simulations: int
    best_iteration: int
    scenario_paths: tuple[str, ...]
    scenario_values: tuple[np.ndarray, ...]
    risk: str = "mean"
    wall_time_s: float = float("nan")

    @property
    def success(self) -> bool:
        return self.status in ("converged", "max_steps")

    @property
    def num_members(self) -> int:
        """The number of scenario members ``M`` (1 without scenarios)."""
        return len(self.scenario_values[0]) if self.scenario_values else 1

    def to_dict(self) -> dict[str, Any]:
        """The result as plain numbers (JSON-ready): ``status``, ``message``,
        ``tuned_gains`` and ``initial_gains`` (by path; a per-axis gain a list of 3),
        ``loss`` and ``initial_loss`` (the robust loss), ``loss_reduction`` (``1 - loss /
        initial_loss``), ``best_evaluation`` (counted from 1), ``evaluations``,
        ``num_simulations``, ``scenario_members``, ``scenarios`` (``{path: values}``),
        ``risk``, ``wall_time_s`` (s) and ``history`` (per evaluation: ``loss``,
        ``grad_norm``, ``gains`` by path, ``num_failed``)."""
        h = self.history
        return {
            "status": self.status,
            "message": self.message,
            "tuned_gains": _plain(self.gains),
            "initial_gains": _plain(self.initial_gains),
            "loss": self.loss,
            "initial_loss": self.initial_loss,
            "loss_reduction": 1 - self.loss / self.initial_loss,
            "best_evaluation": self.best_iteration + 1,
            "evaluations": len(h["loss"]),
            "num_simulations": self.num_simulations,
            "scenario_members": self.num_members,
            "scenarios": _plain(dict(zip(self.scenario_paths, self.scenario_values, strict=True))),
            "risk": self.risk,
            "wall_time_s": self.wall_time_s,
            "history": {
                "loss": np.asarray(h["loss"]).tolist(),
                "grad_norm": np.asarray(h["grad_norm"]).tolist(),
                "gains": _plain(h["gains"]),
                "num_failed": np.asarray(h["num_failed"]).tolist(),
            },
        }

    def summary(self) -> str:
        lines = [
            f"status {self.status}: {self.message}",
            f"loss {self.initial_loss:.6g} -> {self.loss:.6g} (best at evaluation "
            f"{self.best_iteration + 1} of {len(self.history['loss'])}, "
            f"{self.num_simulations} simulations)",
        ]
        for n in self.gains:
            lines.append(f"  {n}: {_fmt(self.initial_gains[n])} -> {_fmt(self.gains[n])}")
        return "\n".join(lines)


def _plain(d: Mapping[str, Any]) -> dict[str, Any]:
    return {n: np.asarray(v).tolist() for n, v in d.items()}


def _fmt(v):
    a = np.asarray(v)
    return f"{float(a):.6g}" if a.ndim == 0 else "[" + ", ".join(f"{x:.6g}" for x in a) + "]"


_DIFFRAX_NAMES = {int(item._value): name for name, item in diffrax.RESULTS._name_to_item.items()}


@float64_entry
def tune_gains(
    model: ClosedLoop,
    *,
    params: Sequence[str] = ("controller.kp", "controller.kv"),
    per_axis: bool | Sequence[str] = False,
    scenarios: Mapping[str, ArrayLike] | None = None,
    risk: str = "mean",
    cvar_alpha: float = 0.25,
    loss: TrackingLoss | None = None,
    optimizer: str | optax.GradientTransformation = "adam",
    learning_rate: float = 0.1,
    schedule: str = "constant",
    final_fraction: float = 0.1,
    steps: int = 50,
    gtol: float = 1e-6,
    patience: int | None = None,
    ftol: float = 1e-3,
    max_failed_steps: int = 5,
    t0: float = 0.0,
    t1: float = 10.0,
    n_save: int = 201,
    ts: ArrayLike | None = None,
    y0: ArrayLike | Callable[[ClosedLoop], ArrayLike] | None = None,
    config: SolverConfig | None = None,
    callback: Callable[[int, dict[str, Any]], None] | None = None,
) -> TuneResult:
    """Tune controller gains by gradient descent through the closed-loop solves.

    Arguments:
        model: the closed loop; its controller's current gains are the start.
        params: dotted paths of the tuned gains (``"controller.kp"``, ``"controller.kv"``,
            ``"controller.ki"`` for PID).
        per_axis: tune a separate gain per axis (``x``, ``y``, ``psi``) for all (``True``) or
            the listed paths.
        scenarios: ``{path: (M,) values}``, e.g. ``{"plant.curve.mu_peak": [0.1, 0.2]}``;
            every member is solved (vmapped) at every evaluation. See
            :func:`scenario_points` for a distribution.
        risk, cvar_alpha: ``"mean"``, ``"cvar"`` (mean of the worst ``cvar_alpha`` fraction)
            or ``"max"`` over the members.
        loss: the per-run :class:`TrackingLoss`.
        optimizer, learning_rate: an optax optimiser by name (``"adam"`` default; any optax
            function taking ``learning_rate``) or a ready ``optax.GradientTransformation``.
            The learning rate acts on log gains (0.1 = about 10% per step).
        schedule, final_fraction: learning-rate schedule over ``steps`` (see
            :func:`learning_rates`); ignored for a ready optax transformation.
        steps: number of gradient evaluations (the budget; each costs ``M`` simulations).
        gtol: stop when the gradient norm (w.r.t. log gains) falls below it.
        patience, ftol: if ``patience`` is given, stop when the best loss has not improved
            by a relative ``ftol`` in the last ``patience`` evaluations.
        max_failed_steps: stop after this many consecutive skipped steps.
        t0, t1, n_save, ts: the run, s, and its save grid (the loss's samples).
        y0: start state (``(n,)``, ``(M, n)``, or a function of the member model); default
            each member's ``default_initial_state()``.
        config: the solve (default :data:`DEFAULT_CONFIG`, forward mode); any adjoint: the
            gradient is taken forward for ``"forward"``, in reverse for the others.
        callback: called after each evaluation with ``(k, record)`` (the history entry), e.g.
            to write progress so an interrupted run keeps what was done.

    Returns:
        A :class:`TuneResult`. Tuning does not raise when solves fail: see ``status``.
    """
    started = time.perf_counter()
    if not (isinstance(steps, int) and steps >= 1):
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    if not (isinstance(max_failed_steps, int) and max_failed_steps >= 1):
        raise ValueError(f"max_failed_steps must be a positive integer, got {max_failed_steps!r}")
    problem = make_problem(
        model,
        params=params,
        per_axis=per_axis,
        scenarios=scenarios,
        risk=risk,
        cvar_alpha=cvar_alpha,
        loss=loss,
        t0=t0,
        t1=t1,
        n_save=n_save,
        ts=ts,
        y0=y0,
        config=config,
    )
    if patience is not None and not (isinstance(patience, int) and patience >= 1):
        raise ValueError(f"patience must be None or a positive integer, got {patience!r}")
    if not (math.isfinite(ftol) and ftol >= 0):
        raise ValueError(f"ftol must be finite and >= 0, got {ftol!r}")
    opt = make_optimizer(optimizer)
    lrs = learning_rates(learning_rate, steps, schedule, final_fraction)
    z = jnp.zeros_like(problem.g0)
    state = opt.init(z)
    hist: dict[str, list] = {
        k: [] for k in ("loss", "grad_norm", "num_failed", "skipped", "member_loss", "z")
    }
    parts_hist: dict[str, list] = {"mse": [], "max": [], "effort": []}
    status, message, fails_in_row = "max_steps", f"used all {steps} evaluations", 0
    failures: dict[int, str] = {}
    M = problem.num_members
    for k in range(steps):
        z_eval = np.asarray(z)
        z, state, info = _step(problem, opt, z, state, jnp.asarray(lrs[k]))
        ok = np.asarray(info["ok"])
        gnorm = float(np.linalg.norm(np.asarray(info["grad"])))
        good = bool(info["good"])
        codes = np.asarray(info["codes"])
        for i in np.flatnonzero(~ok):
            failures.setdefault(int(i), _DIFFRAX_NAMES.get(int(codes[i]), str(codes[i])))
        hist["loss"].append(float(info["loss"]))
        hist["grad_norm"].append(gnorm if good else float("nan"))
        hist["num_failed"].append(int((~ok).sum()))
        hist["skipped"].append(not good)
        hist["member_loss"].append(np.asarray(info["member_loss"]))
        hist["z"].append(z_eval)
        for p in parts_hist:
            parts_hist[p].append(np.asarray(info["parts"][p]))
        if callback is not None:
            g = problem.gains(jnp.asarray(z_eval))
            callback(
                k,
                {
                    "loss": hist["loss"][-1],
                    "grad_norm": hist["grad_norm"][-1],
                    "num_failed": hist["num_failed"][-1],
                    "skipped": not good,
                    "gains": {
                        n: np.asarray(v).tolist() for n, v in zip(problem.names, g, strict=True)
                    },
                },
            )
        fails_in_row = 0 if good else fails_in_row + 1
        if fails_in_row >= max_failed_steps:
            status = "failed"
            message = f"{fails_in_row} consecutive evaluations gave no usable gradient"
            break
        if good and gnorm < gtol:
            status, message = "converged", f"gradient norm {gnorm:.3g} < gtol {gtol:g}"
            break
        if patience is not None and k >= patience:
            ls = np.asarray(hist["loss"])
            ls = np.where(np.isfinite(ls), ls, np.inf)
            before, recent = ls[: k + 1 - patience].min(), ls[k + 1 - patience :].min()
            if np.isfinite(before) and not recent < before * (1 - ftol):
                status = "converged"
                message = (
                    f"best loss improved by less than {ftol:g} (relative) in the last "
                    f"{patience} evaluations"
                )
                break
    losses = np.asarray(hist["loss"])
    finite = np.isfinite(losses)
    if not finite.any():
        status = "failed"
        message = "every member failed at every evaluation"
        best = 0
    else:
        best = int(np.nanargmin(np.where(finite, losses, np.inf)))
    if failures:
        desc = []
        for i, why in sorted(failures.items()):
            vals = ", ".join(
                f"{p}={float(v[i]):.4g}"
                for p, v in zip(problem.scenario_paths, problem.scenario_values, strict=True)
            )
            desc.append(f"member {i}" + (f" ({vals})" if vals else "") + f": {why}")
        message += "; failed solves (masked from the loss): " + "; ".join(desc)

    def by_name(zv):
        return {
            n: (float(v) if np.ndim(v) == 0 else np.asarray(v))
            for n, v in zip(problem.names, problem.gains(jnp.asarray(zv)), strict=True)
        }

    zs = np.stack(hist["z"])
    gains_hist = {n: np.stack([np.asarray(by_name(zz)[n]) for zz in zs]) for n in problem.names}
    best_gains = by_name(zs[best])
    tuned = _place(problem.model, problem.names, [np.asarray(best_gains[n]) for n in problem.names])
    history = {
        "loss": losses,
        "gains": gains_hist,
        "grad_norm": np.asarray(hist["grad_norm"]),
        "num_failed": np.asarray(hist["num_failed"]),
        "skipped": np.asarray(hist["skipped"]),
        "member_loss": np.stack(hist["member_loss"]),
        "parts": {p: np.stack(v) for p, v in parts_hist.items()},
    }
    return TuneResult(
        model=tuned,
        gains=best_gains,
        initial_gains=by_name(np.zeros_like(zs[0])),
        loss=float(losses[best]) if finite.any() else float("nan"),
        initial_loss=float(losses[0]),
        history=history,
        status=status,
        message=message,
        num_simulations=len(losses) * M,
        best_iteration=best,
        scenario_paths=problem.scenario_paths,
        scenario_values=tuple(np.asarray(v) for v in problem.scenario_values),
        risk=problem.risk,
        wall_time_s=time.perf_counter() - started,
    )
