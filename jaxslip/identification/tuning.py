"""Gradient-based tuning of controller gains, robust over adhesion (mu_peak) scenarios.

:func:`tune_gains` minimises a tracking loss of a closed loop (:class:`~jaxslip.ClosedLoop`)
over chosen gains (dotted paths, ``"controller.kp"``) with any optax optimiser, by
gradients of the diffrax solves.

**Loss of one run** (:class:`TrackingLoss`), on the saved samples ``t_i``::

    L = w_mse mean_i e_i^2  +  w_max (mean_i r_i^p)^(1/p)  +  w_effort mean_i |tau_i|^2

``e`` is the tracking error (m, distance to the reference point), ``r`` the radial error
(m) on a :class:`~jaxslip.Circle` reference and the tracking error otherwise; the power mean
with ``p`` (default 8) is a smooth surrogate of ``max_i r_i`` (it lies between the RMS and
the maximum and tends to the maximum as ``p`` grows). ``tau`` are the three wheel torques,
N m.

**Scenarios and risk.** The loss is evaluated on ``M`` scenario members, each the model with
some leaves replaced (``{"plant.curve.mu_peak": [0.1, 0.2, 0.3]}``; a distribution is
turned into ``M`` members by :func:`scenario_points`), solved in one vmapped batch. The
members' losses are combined by ``risk="mean"`` or ``risk="cvar"`` (the mean of the worst
``cvar_alpha`` fraction, with the fractional member weighted: the conditional value at risk),
or ``risk="max"``. The selection weights of CVaR are held fixed when differentiating (the
usual subgradient).

**Positivity.** Gains are optimised in log space, ``g = g_0 exp(z)``: positive by
construction. ``per_axis=True`` (or a list of paths) turns a scalar start gain into a
per-axis ``(3,)`` one (``x``, ``y``, ``psi``).

**Failed solves.** A member whose solve fails (e.g. ``max_steps_reached``) is masked: its
loss and gradient are dropped (replaced by zero *after* differentiation, so a NaN in its
adjoint cannot leak) and the risk measure is taken over the remaining members. If the
gradient is non-finite anyway, or every member failed, the step is skipped (gains kept,
optimiser state unchanged) and the iteration is marked in the history; after
``max_failed_steps`` consecutive skips tuning stops with status ``"failed"``.

**Gradient accuracy.** A gradient through an adaptive solve is the derivative of the
discretised solution. The default solve (:data:`DEFAULT_CONFIG`: jaxslip's Rodas5, rtol
1e-8, atol 1e-10, forward mode: one tangent per tuned gain element, carried through the
solve) gives gradients that agree with a tight central finite difference within 1% for the
piecewise and the smooth curves (``tests/test_tuning.py``,
``tests/test_gradient_accuracy.py``); at rtol 1e-6 the error of the piecewise curve's
gradient can reach several percent. Forward mode is the default because a tuning run frees
a handful of gains: for the robot on a circle with two gains it compiled in 20 s against
36 s for reverse mode, ran an evaluation 1.6x faster, and was the more accurate of the two
(at kp 0.5, kv 5: d L / d log kp within 4e-4 of the tight difference, reverse mode through
``RecursiveCheckpointAdjoint`` 1.8 % off). For tens of gains (per-axis gains of several
laws) a reverse-mode adjoint (``recursive_checkpoint``, ``direct``) costs less per
evaluation: pass ``config=SolverConfig(..., adjoint="recursive_checkpoint")``.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, ArrayLike, Float

from jaxslip._compiled import compiled
from jaxslip._fields import concrete_value, param
from jaxslip._precision import float64_entry
from jaxslip.control.closed_loop import ClosedLoop
from jaxslip.control.references import Circle
from jaxslip.identification import dynamics as _identify
from jaxslip.simulation.integrate import SolverConfig, _check_times, _save_times, _solve_one

__all__ = [
    "DEFAULT_CONFIG",
    "RISKS",
    "TrackingLoss",
    "TuningProblem",
    "TuneResult",
    "make_problem",
    "scenario_points",
    "tune_gains",
    "grid_losses",
    "evaluate_runs",
    "learning_rates",
    "make_optimizer",
    "SCHEDULES",
]

DEFAULT_CONFIG = SolverConfig(
    solver="Rodas5", rtol=1e-8, atol=1e-10, max_steps=16384, adjoint="forward"
)
"""Default solve for tuning: tight enough that gradients are within 1% of the true ones;
forward mode (one tangent per gain element), the cheaper for a handful of gains."""

RISKS = ("mean", "cvar", "max")

TRACE_COUNTS: collections.Counter[str] = collections.Counter()
"""How often the compiled tuning step has been traced (a test hook for recompilation)."""


# --------------------------------------------------------------------------------------
# Loss of one run
# --------------------------------------------------------------------------------------


class TrackingLoss(eqx.Module):
    """Loss of one closed-loop run (see the module docstring).

    Fields (array leaves, so changing them never recompiles):
        mse_weight: weight of the mean squared tracking error, 1/m^2.
        max_weight: weight of the smooth maximum of the radial error, 1/m.
        effort_weight: weight of the mean squared wheel torque, 1/(N m)^2.
        power: exponent ``p`` of the power mean that stands in for the maximum (> 1).
    """

    mse_weight: Float[Array, ""] = param(1.0)
    max_weight: Float[Array, ""] = param(1.0)
    effort_weight: Float[Array, ""] = param(0.0)
    power: Float[Array, ""] = param(8.0)

    def __check_init__(self):
        for name in ("mse_weight", "max_weight", "effort_weight"):
            v = concrete_value(getattr(self, name))
            if v is not None and not (np.all(np.isfinite(v)) and np.all(v >= 0)):
                raise ValueError(f"TrackingLoss.{name} must be finite and >= 0, got {v.tolist()}")
        p = concrete_value(self.power)
        if p is not None and not (np.all(np.isfinite(p)) and np.all(p > 1)):
            raise ValueError(f"TrackingLoss.power must be finite and > 1, got {p.tolist()}")

    def parts(self, model: ClosedLoop, ts: Float[Array, " n"], ys: Float[Array, "n s"]):
        """The three terms: ``mse`` (m^2), ``max`` (m), ``effort`` ((N m)^2)."""
        out = model.evaluate_outputs(ts, ys)
        e = out["tracking_error"]
        r = out["radial_error"] if isinstance(model.reference, Circle) else e
        # r >= 0; the tiny floor keeps the 1/p power differentiable when every r is zero.
        smooth_max = (jnp.mean(r**self.power) + 1e-300) ** (1.0 / self.power)
        tau = jnp.stack([out["tau1"], out["tau2"], out["tau3"]])
        return {
            "mse": jnp.mean(e**2),
            "max": smooth_max,
            "effort": jnp.mean(jnp.sum(tau**2, axis=0)),
        }

    @compiled
    def __call__(self, model: ClosedLoop, ts, ys) -> tuple[Float[Array, ""], dict]:
        p = self.parts(model, ts, ys)
        total = (
            self.mse_weight * p["mse"]
            + self.max_weight * p["max"]
            + self.effort_weight * p["effort"]
        )
        return total, p


# --------------------------------------------------------------------------------------
# Scenarios
# --------------------------------------------------------------------------------------


def _std_normal_cdf(x: float) -> float:
    return 0.5 * math.erfc(-x / math.sqrt(2.0)) if math.isfinite(x) else float(x > 0)


def _std_normal_ppf(p: np.ndarray) -> np.ndarray:
    from jaxslip._precision import float64_mode

    with float64_mode():
        return np.asarray(_ndtri(jnp.asarray(p, dtype=jnp.float64)))


_ndtri = jax.jit(jax.scipy.special.ndtri)  # one program per shape, not one per operation


def scenario_points(distribution: str, n: int, **kw: float) -> np.ndarray:
    """``n`` equally weighted points representing a distribution of a scalar parameter.

    Stratified (midpoint-quantile) points ``F^-1((i + 1/2) / n)``, deterministic, so the
    robust loss is the same function at every iteration (sample-average approximation) and
    its gradient is exact for it.

    Arguments:
        distribution: ``"uniform"`` (``low``, ``high``), ``"normal"`` (``mean``, ``std``;
            truncated to ``(low, high)`` if given) or ``"lognormal"`` (``median``, ``sigma``
            of the log).
        n: number of points (>= 1).
    """
    if not (isinstance(n, int) and n >= 1):
        raise ValueError(f"n must be a positive integer, got {n!r}")
    q = (np.arange(n) + 0.5) / n

    def need(*names):
        missing = [k for k in names if k not in kw]
        if missing:
            raise ValueError(f"{distribution} distribution needs {', '.join(missing)}")
        extra = sorted(set(kw) - set(names) - {"low", "high"})
        if extra:
            raise ValueError(f"unknown {distribution} distribution fields: {', '.join(extra)}")
        return [float(kw[k]) for k in names]

    if distribution == "uniform":
        lo, hi = need("low", "high")
        if not lo < hi:
            raise ValueError(f"uniform distribution needs low < high, got {lo}, {hi}")
        return lo + q * (hi - lo)
    if distribution == "normal":
        m, s = need("mean", "std")
        if not s > 0:
            raise ValueError(f"normal distribution needs std > 0, got {s}")
        lo, hi = float(kw.get("low", -np.inf)), float(kw.get("high", np.inf))
        # Truncation: map the quantiles into [Phi(a), Phi(b)] before inverting Phi.
        pa, pb = (_std_normal_cdf((x - m) / s) for x in (lo, hi))
        return m + s * _std_normal_ppf(pa + q * (pb - pa))
    if distribution == "lognormal":
        med, s = need("median", "sigma")
        if not (med > 0 and s > 0):
            raise ValueError(f"lognormal distribution needs median > 0, sigma > 0, got {med}, {s}")
        return med * np.exp(s * _std_normal_ppf(q))
    raise ValueError(f"unknown distribution {distribution!r}; allowed: uniform, normal, lognormal")


# --------------------------------------------------------------------------------------
# Problem
# --------------------------------------------------------------------------------------


def risk_weights(losses, ok, risk: str, alpha):
    """Weights ``w`` (summing to 1 over successful members) with ``risk = sum w_i L_i``."""
    okf = ok.astype(losses.dtype)
    n_ok = jnp.sum(okf)
    if risk == "mean":
        return okf / jnp.maximum(n_ok, 1.0)
    # Failed members sort last; the k = alpha * n_ok worst successful ones carry the weight,
    # the boundary member its fractional part.
    k = 1.0 if risk == "max" else jnp.maximum(alpha * n_ok, 1.0)
    key = jnp.where(ok, losses, -jnp.inf)
    order = jnp.argsort(-key)
    rank = jnp.empty_like(order).at[order].set(jnp.arange(order.shape[0]))
    w = jnp.clip(k - rank, 0.0, 1.0) / k
    return jax.lax.stop_gradient(w * okf)


class TuningProblem(eqx.Module):
    """Everything one loss evaluation needs (built by :func:`make_problem`).

    The gains enter as ``z`` (log of gain / start gain, flattened over all elements);
    :meth:`gains` maps back. Scenario values are batched leaves (leading axis ``M``).
    """

    model: ClosedLoop
    names: tuple[str, ...] = eqx.field(static=True)
    shapes: tuple[tuple[int, ...], ...] = eqx.field(static=True)
    scenario_paths: tuple[str, ...] = eqx.field(static=True)
    scenario_values: tuple[Array, ...]
    y0s: Array
    g0: Array
    t0: Array
    t1: Array
    ts: Array
    loss: TrackingLoss
    config: SolverConfig = eqx.field(static=True)
    risk: str = eqx.field(static=True)
    cvar_alpha: Array

    @property
    def num_members(self) -> int:
        return int(self.y0s.shape[0])

    def gains(self, z: Float[Array, " p"]) -> list[Array]:
        g = self.g0 * jnp.exp(z)
        return _identify._unflatten(self.names, dict(zip(self.names, self.shapes, strict=True)), g)

    def member_model(self, z, scen):
        m = _identify._place(self.model, self.names, self.gains(z))
        if self.scenario_paths:
            m = _identify._place(m, self.scenario_paths, list(scen))
        return m

    def member(self, z, scen, y0):
        """Loss of one member and its parts, ``ok`` and step count."""
        model = self.member_model(z, scen)
        sol = _solve_one(model, y0, self.t0, self.t1, self.ts, None, self.config, False)
        ok = sol.result == diffrax.RESULTS.successful
        total, parts = self.loss(model, sol.ts, sol.ys)
        # A failed member's states are NaN; the loss is replaced, never propagated.
        total = jnp.where(ok, total, 0.0)
        parts = {k: jnp.where(ok, v, jnp.nan) for k, v in parts.items()}
        return total, (ok, parts, sol.result._value, sol.num_steps)

    def member_values_and_grads(self, z):
        """Per-member losses and gradients w.r.t. ``z`` (failed members: 0 and 0)."""

        def one(scen, y0):
            if self.config.adjoint == "forward":
                # A handful of gains: one tangent per gain through the forward solve.
                def f(z):
                    L, aux = self.member(z, scen, y0)
                    return L, (L, aux)

                g, (L, aux) = jax.jacfwd(f, has_aux=True)(z)
            else:
                (L, aux), g = jax.value_and_grad(self.member, has_aux=True)(z, scen, y0)
            ok = aux[0]
            g = jnp.where(ok & jnp.all(jnp.isfinite(g)), g, 0.0)
            return L, g, aux

        return jax.vmap(one)(self.scenario_values, self.y0s)

    def member_values(self, z):
        """Per-member losses without gradients (forward solves only)."""
        return jax.vmap(lambda s, y0: self.member(z, s, y0))(self.scenario_values, self.y0s)

    def combine(self, losses, ok):
        w = risk_weights(losses, ok, self.risk, self.cvar_alpha)
        return jnp.sum(w * losses), w

    def value(self, z) -> Float[Array, ""]:
        """The robust loss at ``z`` (differentiable; NaN if every member failed)."""
        L, (ok, *_rest) = self.member_values(z)
        total, _ = self.combine(L, ok)
        return jnp.where(jnp.any(ok), total, jnp.nan)


def _check_member_value(model, path, value, index):
    """Run the owning module's own checks on a scenario value (``eqx.tree_at`` skips them)."""
    parts = _identify._parts(path)
    parent = _identify._get(model, parts[:-1])
    if not (
        isinstance(parent, eqx.Module) and parts[-1] in {f.name for f in dataclasses.fields(parent)}
    ):
        return
    try:
        dataclasses.replace(parent, **{parts[-1]: value})
    except TypeError:
        return  # a module with a custom __init__ signature: nothing to re-run generically
    except ValueError as e:
        raise ValueError(f"scenarios[{path!r}] member {index} ({value!r}): {e}") from None


def _as_config(config):
    config = DEFAULT_CONFIG if config is None else config
    if not isinstance(config, SolverConfig):
        raise TypeError("config must be a jaxslip.SolverConfig")
    return config


@float64_entry
def make_problem(
    model: ClosedLoop,
    *,
    params: Sequence[str] = ("controller.kp", "controller.kv"),
    per_axis: bool | Sequence[str] = False,
    scenarios: Mapping[str, ArrayLike] | None = None,
    risk: str = "mean",
    cvar_alpha: float = 0.25,
    loss: TrackingLoss | None = None,
    t0: float = 0.0,
    t1: float = 10.0,
    n_save: int = 201,
    ts: ArrayLike | None = None,
    y0: ArrayLike | Callable[[ClosedLoop], ArrayLike] | None = None,
    config: SolverConfig | None = None,
) -> TuningProblem:
    """Validate the inputs of a tuning problem (see :func:`tune_gains`) and build it."""
    if not isinstance(model, ClosedLoop):
        raise TypeError(f"model must be a jaxslip.ClosedLoop, got {type(model).__name__}")
    if risk not in RISKS:
        raise ValueError(f"risk must be one of {RISKS}, got {risk!r}")
    if not (isinstance(cvar_alpha, (int, float)) and 0 < cvar_alpha <= 1):
        raise ValueError(f"cvar_alpha must be in (0, 1], got {cvar_alpha!r}")
    loss = TrackingLoss() if loss is None else loss
    if not isinstance(loss, TrackingLoss):
        raise TypeError("loss must be a jaxslip.TrackingLoss")
    config = _as_config(config)
    names, start = _identify._resolve_params(model, params)
    if per_axis:
        axis_names = names if per_axis is True else tuple(per_axis)
        unknown = [n for n in axis_names if n not in names]
        if unknown:
            raise ValueError(f"per_axis names gains that are not tuned: {', '.join(unknown)}")
        for n in axis_names:
            if start[n].shape == ():
                start[n] = np.full(3, float(start[n]))
            elif start[n].shape != (3,):
                raise ValueError(
                    f"per-axis gain {n!r} must be a scalar or (3,), got {start[n].shape}"
                )
        model = _identify._place(model, names, [start[n] for n in names])
    for n in names:
        if not np.all(start[n] > 0):
            raise ValueError(
                f"start gain {n} = {start[n].tolist()} must be > 0 (gains are tuned in log "
                "space and stay positive)"
            )
    g0 = np.concatenate([start[n].ravel() for n in names])

    # Scenario members.
    scenarios = dict(scenarios or {})
    spaths = tuple(scenarios)
    svals = []
    M = None
    for p in spaths:
        if p in names:
            raise ValueError(f"scenario path {p!r} is also a tuned gain")
        _identify._resolve_params(model, [p])
        v = np.asarray(scenarios[p], dtype=np.float64)
        if v.ndim == 0:
            v = v[None]
        if not np.all(np.isfinite(v)):
            raise ValueError(f"scenarios[{p!r}] contains a non-finite value: {v.tolist()}")
        if M is None:
            M = v.shape[0]
        elif v.shape[0] != M:
            raise ValueError(
                f"scenarios must all have the same number of members; {p!r} has {v.shape[0]}, "
                f"the first has {M}"
            )
        svals.append(v)
    M = 1 if M is None else M
    members = []
    for i in range(M):
        m = model
        for p, v in zip(spaths, svals, strict=True):
            _check_member_value(model, p, v[i], i)
            m = _identify._place(m, [p], [v[i]])
        members.append(m)
    # Initial states, per member (a start state may depend on the scenario's plant).
    if y0 is None:
        y0s = np.stack([np.asarray(m.default_initial_state()) for m in members])
    elif callable(y0):
        y0s = np.stack([np.asarray(y0(m), dtype=np.float64) for m in members])
    else:
        a = np.asarray(y0, dtype=np.float64)
        y0s = np.broadcast_to(a, (M, model.num_states)) if a.ndim == 1 else a
    if y0s.shape != (M, model.num_states):
        raise ValueError(
            f"y0 must have shape ({model.num_states},) or ({M}, {model.num_states}) for states "
            f"{model.state_names}, got {np.shape(y0s)}"
        )
    if not np.all(np.isfinite(y0s)):
        raise ValueError("y0 contains a non-finite value")
    _check_times(t0, t1, ts)
    save = _save_times(jnp.asarray(float(t0)), jnp.asarray(float(t1)), ts, n_save)
    return TuningProblem(
        model=model,
        names=names,
        shapes=tuple(start[n].shape for n in names),
        scenario_paths=spaths,
        scenario_values=tuple(jnp.asarray(v) for v in svals),
        y0s=jnp.asarray(y0s),
        g0=jnp.asarray(g0),
        t0=jnp.asarray(float(t0)),
        t1=jnp.asarray(float(t1)),
        ts=save,
        loss=loss,
        config=config,
        risk=risk,
        cvar_alpha=jnp.asarray(float(cvar_alpha)),
    )


# --------------------------------------------------------------------------------------
# Optimisation
# --------------------------------------------------------------------------------------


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
        scenario_paths, scenario_values: the members.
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

    @property
    def success(self) -> bool:
        return self.status in ("converged", "max_steps")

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
    tuned = _identify._place(
        problem.model, problem.names, [np.asarray(best_gains[n]) for n in problem.names]
    )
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
    )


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
