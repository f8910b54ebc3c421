"""The residuals of a dynamics fit through the ODE solve: the data's checks, the
multiple-shooting segments, :class:`_Problem` and its dense forward-mode Jacobian."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxslip._batching import vmap_skip_one
from jaxslip.identification._least_squares import _theta_of
from jaxslip.identification.dynamics._paths import _place, _unflatten
from jaxslip.simulation.integrate import SolverConfig, _solve_one
from jaxslip.vehicles.base import AbstractVehicleModel

DEFAULT_CONFIG = SolverConfig(
    solver="Rodas4", rtol=1e-8, atol=1e-10, max_steps=16384, adjoint="forward"
)
"""Default solve of :func:`fit_dynamics`: tight enough for accurate parameter gradients, with
the forward-mode adjoint (few unknowns, many residuals: see
:mod:`jaxslip.identification.dynamics`)."""

# Residual substituted for a non-finite one (a failed solve), so the trust region rejects
# the step instead of propagating NaN.
_FAILED_RESIDUAL = 1e6


def _check_ts(ts) -> np.ndarray:
    try:
        t = np.asarray(ts, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError("ts must be a real numeric array") from None
    if t.ndim != 1 or t.shape[0] < 2:
        raise ValueError(f"ts must be 1-D with at least 2 times, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("ts contains a non-finite value")
    if not np.all(np.diff(t) > 0):
        i = int(np.argmax(~(np.diff(t) > 0)))
        raise ValueError(
            f"ts must be strictly increasing; ts[{i + 1}] = {t[i + 1]} <= ts[{i}] = {t[i]}"
        )
    return t


def _resolve_data(model, ts, data, sigma, y0):
    if not isinstance(data, Mapping) or not data:
        raise ValueError("data must be a non-empty dict {channel: (n,) array}")
    states = tuple(model.state_names)
    outputs = model.output_names()
    chans, arrays = [], []
    for c, x in data.items():
        if c not in states and c not in outputs:
            raise ValueError(
                f"unknown channel {c!r}; channels are the states {states} and the outputs {outputs}"
            )
        try:
            a = np.asarray(x, dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError(f"data[{c!r}] must be a real numeric array") from None
        if a.shape != ts.shape:
            raise ValueError(f"data[{c!r}] must have the shape of ts {ts.shape}, got {a.shape}")
        bad = ~np.isfinite(a)
        if bad.any():
            raise ValueError(
                f"data[{c!r}] contains a non-finite value ({a[bad][0]}) at index "
                f"{int(np.argmax(bad))}"
            )
        chans.append(c)
        arrays.append(a)
    d = np.stack(arrays, axis=1)  # (n, C)
    # Per-channel noise scale.
    if sigma is None:
        sig_given = {}
    elif isinstance(sigma, Mapping):
        for c in sigma:
            if c not in chans:
                raise ValueError(f"sigma given for {c!r}, which is not a data channel")
        sig_given = dict(sigma)
    else:
        sig_given = {c: sigma for c in chans}
    sig = np.empty(d.shape)
    for i, c in enumerate(chans):
        if c in sig_given:
            s = (
                np.broadcast_to(np.asarray(sig_given[c], dtype=np.float64), ts.shape)
                if np.ndim(sig_given[c]) in (0, 1) and np.size(sig_given[c]) in (1, ts.shape[0])
                else None
            )
            if s is None:
                raise ValueError(f"sigma[{c!r}] must be a scalar or of the shape of ts {ts.shape}")
            if not np.all(np.isfinite(s) & (s > 0)):
                raise ValueError(f"sigma[{c!r}] must be finite and > 0")
        else:
            s = max(float(np.sqrt(np.mean(d[:, i] ** 2))), 1e-12)
        sig[:, i] = s
    all_given = all(c in sig_given for c in chans)
    return tuple(chans), d, np.asarray(sig), all_given, states


def _segments(n: int, n_seg: int):
    """Equal-length segments: ``m`` intervals each (the last may be shorter)."""
    m = -(-(n - 1) // n_seg)
    S = -(-(n - 1) // m)
    starts = np.arange(S) * m
    local = np.arange(m + 1)
    gidx = np.minimum(starts[:, None] + local[None, :], n - 1)  # (S, m+1)
    ends = np.minimum(starts + m, n - 1)
    # Each sample counted once: in its segment, the end point only for the last segment.
    mask = (starts[:, None] + local[None, :]) < ends[:, None]
    mask[-1, ends[-1] - starts[-1]] = True
    return S, m, starts, gidx, mask


# --------------------------------------------------------------------------------------
# Residuals and solve
# --------------------------------------------------------------------------------------


class _Problem(eqx.Module):
    """The residuals of a fit: ``R`` runs (a model stacked along a leading run axis, one
    per run), each cut into ``S`` segments of ``m + 1`` saved samples (``S = 1``: single
    shooting; runs shorter than the longest are padded and masked).

    The unconstrained unknowns are ``z = (z_free, segment states)``: ``z_free`` (``F``)
    overwrites the entries ``free_idx`` of the full vector ``z_fixed`` (``P``) of every
    listed parameter element (an index ``P`` is a padding slot and dropped). A plain fit
    frees every element; :func:`fit_nested` vmaps over ``free_idx`` and ``z_fixed`` to fit
    several nested sub-models of one model in one program."""

    model: AbstractVehicleModel  # every array leaf has a leading run axis R
    names: tuple[str, ...] = eqx.field(static=True)
    shapes: tuple[tuple[int, ...], ...] = eqx.field(static=True)
    kinds: tuple[str, ...] = eqx.field(static=True)
    chan_state: tuple[int, ...] = eqx.field(static=True)  # state index or -1
    chan_names: tuple[str, ...] = eqx.field(static=True)
    config: SolverConfig = eqx.field(static=True)
    n_free_seg: int = eqx.field(static=True)
    free_idx: Any  # (F,) int
    z_fixed: Any  # (P,)
    lo: Any
    hi: Any
    scale: Any
    y0: Any  # (R, ns)
    seg_t0: Any  # (R, S)
    seg_t1: Any  # (R, S)
    seg_ts: Any  # (R, S, m+1)
    gidx: Any  # (R, S, m+1) sample index into the run's data
    mask: Any  # (R, S, m+1) counted samples
    data: Any  # (R, n, C)
    sigma: Any  # (R, n, C)
    s_ref: Any  # (R, S-1, ns) reference segment states
    s_scale: Any  # (ns,)
    cont_w: Any

    @property
    def num_free(self) -> int:
        return self.free_idx.shape[0]

    def z_full(self, z):
        return self.z_fixed.at[self.free_idx].set(z[: self.num_free], mode="drop")

    def theta(self, z):
        return _theta_of(self.z_full(z), self.kinds, self.lo, self.hi, self.scale)

    def seg_states(self, z):
        R, ns = self.y0.shape
        s = z[self.num_free :].reshape(R, self.n_free_seg, ns) * self.s_scale + self.s_ref
        return jnp.concatenate([self.y0[:, None], s], axis=1)  # (R, S, ns)

    def model_at(self, model, theta):
        shapes = dict(zip(self.names, self.shapes, strict=True))
        return _place(model, self.names, _unflatten(self.names, shapes, theta))

    def simulate(self, theta, s0):
        """Predicted channels ``(R, S, m+1, C)`` and states ``(R, S, m+1, ns)``."""

        def run(model, s0, t0, t1, ts):
            model = self.model_at(model, theta)

            def one(y0, t0, t1, ts):
                return _solve_one(model, y0, t0, t1, ts, None, self.config, False).ys

            ys = vmap_skip_one(one, (0, 0, 0, 0))(s0, t0, t1, ts)  # (S, m+1, ns)
            return self.predictions(model, ts, ys), ys

        # Runs one after another, not vmapped: a vmapped solve is a batched while loop,
        # which JAX rewrites to step every run in lockstep under selects, and that program
        # costs more to trace and compile (measured on a 3-run wheel fit: XLA compile
        # 10.3-10.6 s vmapped, 7.6-8.2 s mapped) and runs no faster per step on a CPU.
        dyn, static = eqx.partition(self.model, eqx.is_array)

        def body(xs):
            d, *rest = xs
            return run(eqx.combine(d, static), *rest)

        return jax.lax.map(body, (dyn, s0, self.seg_t0, self.seg_t1, self.seg_ts))

    def predictions(self, model, seg_ts, ys):
        S, M, ns = ys.shape
        flat_t = seg_ts.reshape(-1)
        flat_y = ys.reshape(-1, ns)
        need_out = any(i < 0 for i in self.chan_state)
        outs = model.evaluate_outputs(flat_t, flat_y) if need_out else {}
        cols = [
            flat_y[:, i] if i >= 0 else outs[c]
            for i, c in zip(self.chan_state, self.chan_names, strict=True)
        ]
        return jnp.stack(cols, axis=1).reshape(S, M, -1)  # (S, m+1, C)

    def data_residuals(self, pred):
        take = jax.vmap(lambda x, g: x[g])
        r = (pred - take(self.data, self.gidx)) / take(self.sigma, self.gidx)
        return jnp.where(self.mask[..., None], r, 0.0)

    def forward_jac(self) -> bool:
        """Whether the Jacobian is built in forward mode (``adjoint="forward"``)."""
        return self.config.adjoint == "forward"

    def raw_residuals(self, z):
        """All residuals (data, then continuity) at the unconstrained variables ``z``."""
        s0 = self.seg_states(z)
        pred, ys = self.simulate(self.theta(z), s0)
        r = self.data_residuals(pred).reshape(-1)
        if self.n_free_seg:
            cont = self.cont_w * (ys[:, :-1, -1, :] - s0[:, 1:]) / self.s_scale
            r = jnp.concatenate([r, cont.reshape(-1)])
        return jnp.where(jnp.isfinite(r), r, _FAILED_RESIDUAL)

    def residuals(self, z, args=None):
        """The residual function handed to Levenberg-Marquardt.

        In forward mode it carries a dense JVP rule (see :func:`_dense_jvp`); in reverse
        mode optimistix builds the Jacobian with ``jax.jacrev`` itself, which already
        materialises it once per step."""
        if self.forward_jac():
            return _dense_jvp(self.raw_residuals)(z)
        return self.raw_residuals(z)


def _value_and_jac(f, x, forward: bool):
    """``(f(x), df/dx)`` from one differentiated solve (the value rides along as aux)."""
    both = lambda x: (lambda r: (r, r))(f(x))  # noqa: E731
    jac, value = (jax.jacfwd if forward else jax.jacrev)(both, has_aux=True)(x)
    return value, jac


def _dense_jvp(f):
    """``f`` with a JVP rule ``J t`` where ``J = jacfwd(f)`` is built once.

    ``optx.least_squares(..., options={"jac": "fwd"})`` calls ``jax.linearize``. Through a
    diffrax ``ForwardMode`` solve (a ``lax.while_loop``) JAX cannot split the known primal
    from the linear tangent part, so the linearised function re-runs the *whole* solve at
    every application: once per Jacobian column when the QR step materialises it, and again
    for the trust region's predicted reduction: each step compiles the solve three times
    and runs it about ``p + 2`` times. With this rule the linear part is a matrix product,
    so each step compiles and runs one solve with ``p`` tangents (measured on the robot
    with two parameters: compile 29 s -> 18 s, 0.28 s -> 0.13 s per step).
    """

    @jax.custom_jvp
    def g(x):
        return f(x)

    @g.defjvp
    def g_jvp(primals, tangents):
        (x,), (t,) = primals, tangents
        value, jac = _value_and_jac(f, x, forward=True)
        return value, jac @ t

    return g
