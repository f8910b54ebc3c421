"""A tuning problem: the closed loop, the tuned gains (in log space), the scenario members,
their start states, the save grid, the loss and the solve (see
:mod:`jaxslip.identification.tuning`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxslip._precision import float64_entry
from jaxslip.control.closed_loop import ClosedLoop
from jaxslip.identification.dynamics._paths import _get, _parts, _place, _resolve_params, _unflatten
from jaxslip.identification.tuning._loss import RISKS, TrackingLoss, risk_weights
from jaxslip.simulation.integrate import SolverConfig, _check_times, _save_times, _solve_one

__all__ = ["DEFAULT_CONFIG", "TuningProblem", "make_problem"]

DEFAULT_CONFIG = SolverConfig(
    solver="Rodas5", rtol=1e-8, atol=1e-10, max_steps=16384, adjoint="forward"
)
"""Default solve for tuning: tight enough that gradients are within 1% of the true ones;
forward mode (one tangent per gain element), the cheaper for a handful of gains."""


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
        return _unflatten(self.names, dict(zip(self.names, self.shapes, strict=True)), g)

    def member_model(self, z, scen):
        m = _place(self.model, self.names, self.gains(z))
        if self.scenario_paths:
            m = _place(m, self.scenario_paths, list(scen))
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
    parts = _parts(path)
    parent = _get(model, parts[:-1])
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
    names, start = _resolve_params(model, params)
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
        model = _place(model, names, [start[n] for n in names])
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
        _resolve_params(model, [p])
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
            m = _place(m, [p], [v[i]])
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
