"""Fitting model parameters through the dynamics (system identification).

:func:`fit_dynamics` fits chosen parameters of any vehicle model (traction-curve
parameters, loads, inertias, ...) to measured time series of a run by weighted
least squares through the ODE solve:

``0.5 * sum_c sum_i ((h_c(t_i; theta) - d_c,i) / sigma_c)**2  [+ continuity terms]``

where ``h_c`` is a channel of the simulated run: a state (``model.state_names``) or a
derived signal (a key of ``model.outputs``, evaluated along the solution with
``model.evaluate_outputs``), and ``d_c`` its measurement. Any subset of channels may be
given.

Parameters are named by dotted paths into the model pytree (``"curve.mu_peak"``,
``"inertia"``, ``"plant.curve.lambda_peak"``, ``"plant.wheel_loads"``; integer parts index
tuples, ``"torques.0.peak"``) and placed with ``eqx.tree_at``. Array-valued parameters
(e.g. the three wheel loads) are fitted element-wise.

Transforms: a parameter whose start is positive and that has no bounds is fitted in
``log`` (``theta = theta_0 exp(z)``), so it stays positive; bounds given by the user use the
transforms of :mod:`jaxslip.fitting` (softplus for one side, sigmoid for two); anything
else is scaled, ``theta = |theta_0| z``.

Methods:

* ``"single"`` shooting: one solve from ``y0`` over the whole run.
* ``"multiple"`` shooting: the run is cut into ``n_segments`` segments of (nearly) equal
  numbers of samples, each integrated from its own initial state. The initial states of
  segments ``1..S-1`` are extra unknowns (started from the start-parameter simulation,
  with the measured states overwritten by the data), and continuity residuals
  ``continuity_weight * (y_j(t_end) - s_{j+1}) / scale`` (``scale`` per state: the RMS of
  that state along the start simulation, at least 1e-6) tie the segments together. This
  keeps long or unstable runs from diverging at a poor start; at the optimum the defects
  are small (reported as :attr:`DynamicsFit.continuity_defect`).
  The segments are solved in one vmapped solve.

Solver: parameter gradients are only as accurate as the solve, so the default is
``SolverConfig(solver="Rodas4", rtol=1e-8, atol=1e-10, adjoint="forward")`` (jaxslip's
L-stable Rosenbrock solver, no Newton iterations). The config's adjoint picks how
optimistix's Levenberg-Marquardt builds the Jacobian:

* ``adjoint="forward"`` (default): forward mode (``options={"jac": "fwd"}``), one tangent
  per unknown, carried through the solve together with the states. Identification has few
  unknowns and many residuals, so this is the cheap mode. The residual function carries a
  dense JVP rule (the Jacobian is built once per step and the linearisation is a matrix
  product; see :func:`_dense_jvp`).
* any other adjoint (diffrax's ``RecursiveCheckpointAdjoint``, ``"recursive_checkpoint"``,
  is a ``custom_vjp`` without forward mode): reverse mode (``"jac": "bwd"``), one backward
  pass per *residual* per step, so it costs of order ``n_residuals / n_unknowns`` times
  more (the tests measure it on a 21-sample run; use it only when there are more unknowns
  than residuals).

Uncertainty: Gauss-Newton covariance ``sigma2 (J^T J)^-1`` of the normalised residuals,
with respect to the physical parameters (and, for multiple shooting, the segment states,
whose block is marginalised out), via :func:`jaxslip.fitting._uncertainty`. ``sigma2`` is 1
when every channel's noise ``sigma`` is given, else the residual variance of unit weight
(channels without a ``sigma`` are normalised by the RMS of their data).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from . import fitting as _fitting
from ._precision import float64_entry
from .models.base import AbstractVehicleModel
from .simulation import SolverConfig, _solve_one

__all__ = ["fit_dynamics", "DynamicsFit", "DEFAULT_CONFIG"]

DEFAULT_CONFIG = SolverConfig(
    solver="Rodas4", rtol=1e-8, atol=1e-10, max_steps=16384, adjoint="forward"
)
"""Default solve of :func:`fit_dynamics`: tight enough for accurate parameter gradients, with
the forward-mode adjoint (few unknowns, many residuals: see the module docstring)."""

_RESULT_NAMES = {int(item._value): name for name, item in optx.RESULTS._name_to_item.items()}
_LOG, _FREE, _LOWER, _UPPER, _BOTH = (
    _fitting._LOG, _fitting._FREE, _fitting._LOWER, _fitting._UPPER, _fitting._BOTH
)  # fmt: skip
# Residual substituted for a non-finite one (a failed solve), so the trust region rejects
# the step instead of propagating NaN.
_FAILED_RESIDUAL = 1e6


# --------------------------------------------------------------------------------------
# Result
# --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class DynamicsFit:
    """The result of :func:`fit_dynamics`.

    Attributes:
        model: the fitted model (start model with the fitted parameters replaced).
        param_names: the fitted paths; ``values`` / ``standard_errors`` by path (float for a
            scalar parameter, an array for an array parameter).
        element_names: one name per fitted scalar (``"plant.wheel_loads[1]"``), the order of
            :attr:`covariance`.
        result: optimistix result; see :attr:`success`, :attr:`status`.
        num_steps: Levenberg-Marquardt steps.
        method: ``"single"`` or ``"multiple"``; ``n_segments`` used.
        rmse: per channel, the unnormalised RMS of ``model - data``.
        cost, initial_cost: ``0.5 * sum(r**2)`` of all (normalised + continuity) residuals.
        continuity_defect: max over segment joints and states of ``|y_end - s_next| / scale``
            (0 for single shooting).
        segment_states: the fitted segment initial states, shape ``(S, num_states)``.
        num_samples, dof, sigma2: data residuals ``n``, ``n - p``, and the noise variance of
            unit weight.
        covariance, standard_errors, correlation, condition_number: Gauss-Newton (of the
            parameters, segment states marginalised).
        jacobian: d(normalised data residuals)/d(parameter elements) at the optimum
            (single shooting: total derivative through the solve).
        y0: the initial state used.
    """

    model: AbstractVehicleModel
    param_names: tuple[str, ...]
    element_names: tuple[str, ...]
    values: dict[str, Any]
    result: optx.RESULTS
    num_steps: int
    method: str
    n_segments: int
    rmse: dict[str, float]
    cost: float
    initial_cost: float
    continuity_defect: float
    segment_states: np.ndarray
    num_samples: int
    dof: int
    sigma2: float
    jacobian: np.ndarray
    covariance: np.ndarray
    standard_errors: dict[str, Any]
    correlation: np.ndarray
    condition_number: float
    y0: np.ndarray

    @property
    def result_code(self) -> int:
        return int(np.asarray(self.result._value))

    @property
    def success(self) -> bool:
        return self.result_code == 0

    @property
    def status(self) -> str:
        return _RESULT_NAMES[self.result_code]

    def summary(self) -> str:
        lines = [
            f"{type(self.model).__name__} {self.method}-shooting fit: {self.status} in "
            f"{self.num_steps} steps, cost {self.cost:.6g} (start {self.initial_cost:.6g}), "
            f"n={self.num_samples}, dof={self.dof}"
        ]
        for n in self.param_names:
            lines.append(f"  {n} = {self.values[n]} +- {self.standard_errors[n]}")
        for c, v in self.rmse.items():
            lines.append(f"  rmse[{c}] = {v:.4g}")
        if self.method == "multiple":
            lines.append(f"  max continuity defect {self.continuity_defect:.3g}")
        return "\n".join(lines)


# --------------------------------------------------------------------------------------
# Parameter paths
# --------------------------------------------------------------------------------------


def _parts(path: str) -> tuple[str, ...]:
    if not isinstance(path, str) or not path or any(p == "" for p in path.split(".")):
        raise ValueError(f"parameter path must be a non-empty dotted string, got {path!r}")
    return tuple(path.split("."))


def _get(model, parts):
    node = model
    for p in parts:
        node = node[int(p)] if p.isdigit() else getattr(node, p)
    return node


def _getter(parts):
    return lambda m: _get(m, parts)


def _place(model, paths, values):
    """``model`` with the leaves at ``paths`` replaced by ``values``."""
    getters = [_getter(_parts(p)) for p in paths]
    return eqx.tree_at(lambda m: [g(m) for g in getters], model, list(values))


def _resolve_params(model, params) -> tuple[tuple[str, ...], dict[str, np.ndarray]]:
    if isinstance(params, str):
        params = [params]
    if params is None or len(params) == 0:
        raise ValueError("params: give at least one parameter path, e.g. 'curve.mu_peak'")
    names = tuple(params)
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ValueError(f"parameters listed more than once: {', '.join(dupes)}")
    start = {}
    for n in names:
        parts = _parts(n)
        try:
            v = _get(model, parts)
        except (AttributeError, IndexError, TypeError, ValueError):
            raise ValueError(f"unknown parameter path {n!r} in {type(model).__name__}") from None
        if not (hasattr(v, "dtype") and hasattr(v, "shape")) or not np.issubdtype(
            np.asarray(v).dtype, np.floating
        ):
            raise ValueError(
                f"parameter path {n!r} does not name a float array field of "
                f"{type(model).__name__} (got {type(v).__name__})"
            )
        try:  # must be a leaf of the pytree (not a property or static field)
            _place(model, [n], [np.asarray(v, np.float64)])
        except Exception as e:  # noqa: BLE001 - eqx.tree_at raises several types
            raise ValueError(
                f"parameter path {n!r} is not a leaf of the {type(model).__name__} pytree ({e})"
            ) from None
        a = np.asarray(v, dtype=np.float64)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"start value of {n!r} is not finite: {a.tolist()}")
        start[n] = a
    return names, start


def _element_names(names, start):
    out = []
    for n in names:
        a = start[n]
        if a.ndim == 0:
            out.append(n)
        else:
            out += [f"{n}[{','.join(map(str, idx))}]" for idx in np.ndindex(a.shape)]
    return tuple(out)


def _transform_spec(names, start, bounds):
    """Per scalar element: kind, lo, hi, scale; start in z (see :mod:`jaxslip.fitting`):
    a parameter without bounds whose start is positive is fitted in log."""
    given = dict(bounds or {})
    resolved = _fitting._resolve_bounds(names, given, start)
    log = {n for n in names if given.get(n) is None}
    return _fitting._transform_spec(names, resolved, start, log=log)


_theta_of = _fitting._theta_of


def _unflatten(names, shapes, theta):
    vals, i = [], 0
    for n in names:
        k = int(np.prod(shapes[n], dtype=int))
        vals.append(jnp.reshape(theta[i : i + k], shapes[n]))
        i += k
    return vals


# --------------------------------------------------------------------------------------
# Data
# --------------------------------------------------------------------------------------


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


def _output_names(model, t0, y0) -> tuple[str, ...]:
    shapes = jax.eval_shape(model.outputs, jnp.asarray(t0), jnp.asarray(y0))
    return tuple(shapes)


def _resolve_data(model, ts, data, sigma, y0):
    if not isinstance(data, Mapping) or not data:
        raise ValueError("data must be a non-empty dict {channel: (n,) array}")
    states = tuple(model.state_names)
    outputs = _output_names(model, ts[0], y0)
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
    model: AbstractVehicleModel
    names: tuple[str, ...] = eqx.field(static=True)
    shapes: tuple[tuple[int, ...], ...] = eqx.field(static=True)
    kinds: tuple[str, ...] = eqx.field(static=True)
    chan_state: tuple[int, ...] = eqx.field(static=True)  # state index or -1
    chan_names: tuple[str, ...] = eqx.field(static=True)
    config: SolverConfig = eqx.field(static=True)
    n_free_seg: int = eqx.field(static=True)
    lo: Any
    hi: Any
    scale: Any
    y0: Any
    ts: Any
    seg_t0: Any
    seg_t1: Any
    seg_ts: Any  # (S, m+1)
    gidx: Any
    mask: Any
    data: Any  # (n, C)
    sigma: Any  # (n, C)
    s_ref: Any  # (S-1, ns) reference segment states
    s_scale: Any  # (ns,)
    cont_w: Any

    def theta(self, z):
        p = len(self.kinds)
        return _theta_of(z[:p], self.kinds, self.lo, self.hi, self.scale)

    def seg_states(self, z):
        p = len(self.kinds)
        ns = self.y0.shape[0]
        s = z[p:].reshape(self.n_free_seg, ns) * self.s_scale + self.s_ref
        return jnp.concatenate([self.y0[None], s], axis=0)

    def model_at(self, theta):
        shapes = dict(zip(self.names, self.shapes, strict=True))
        return _place(self.model, self.names, _unflatten(self.names, shapes, theta))

    def simulate(self, theta, s0):
        model = self.model_at(theta)

        def one(y0, t0, t1, ts):
            return _solve_one(model, y0, t0, t1, ts, None, self.config, False).ys

        ys = jax.vmap(one)(s0, self.seg_t0, self.seg_t1, self.seg_ts)  # (S, m+1, ns)
        return model, ys

    def predictions(self, model, ys):
        S, M, ns = ys.shape
        flat_t = self.seg_ts.reshape(-1)
        flat_y = ys.reshape(-1, ns)
        need_out = any(i < 0 for i in self.chan_state)
        outs = model.evaluate_outputs(flat_t, flat_y) if need_out else {}
        cols = [
            flat_y[:, i] if i >= 0 else outs[c]
            for i, c in zip(self.chan_state, self.chan_names, strict=True)
        ]
        return jnp.stack(cols, axis=1).reshape(S, M, -1)  # (S, m+1, C)

    def data_residuals(self, pred):
        d = self.data[self.gidx]  # (S, m+1, C)
        r = (pred - d) / self.sigma[self.gidx]
        return jnp.where(self.mask[..., None], r, 0.0)

    def forward_jac(self) -> bool:
        """Whether the Jacobian is built in forward mode (``adjoint="forward"``)."""
        return self.config.adjoint == "forward"

    def raw_residuals(self, z):
        """All residuals (data, then continuity) at the unconstrained variables ``z``."""
        theta = self.theta(z)
        s0 = self.seg_states(z)
        model, ys = self.simulate(theta, s0)
        r = self.data_residuals(self.predictions(model, ys)).reshape(-1)
        if self.n_free_seg:
            cont = self.cont_w * (ys[:-1, -1, :] - s0[1:]) / self.s_scale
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


@eqx.filter_jit
def _lm_solve(problem, z0, solver, max_steps, jac_mode):
    """Levenberg-Marquardt from ``z0``; returns the optimum, the optimistix result and step
    count, and, at the optimum, all residuals and their Jacobian w.r.t. ``z``, and the
    residuals at the start.

    The residuals and Jacobian at the optimum are the ones the last accepted step computed
    (optimistix keeps them in its state), so no further differentiated solve is compiled:
    compiling one costs as much as the whole Levenberg-Marquardt program (10-20 s for the
    robot). Only if the solver's state does not carry them (another optimistix version)
    are they recomputed."""
    sol = optx.least_squares(
        problem.residuals,
        solver,
        z0,
        options={"jac": jac_mode},
        max_steps=max_steps,
        throw=False,
    )
    f_info = getattr(sol.state, "f_info", None)
    if isinstance(f_info, optx.FunctionInfo.ResidualJac):
        r, jac = f_info.residual, f_info.jac.as_matrix()
    else:  # pragma: no cover - optimistix versions without the state field
        r, jac = _value_and_jac(problem.raw_residuals, sol.value, problem.forward_jac())
    r0 = problem.raw_residuals(z0)
    return sol.value, sol.result, sol.stats["num_steps"], r, jac, r0


# --------------------------------------------------------------------------------------
# Entry point
# --------------------------------------------------------------------------------------


@float64_entry
def fit_dynamics(
    model: AbstractVehicleModel,
    ts: Any,
    data: Mapping[str, Any],
    *,
    params: Sequence[str],
    bounds: Mapping[str, tuple[float | None, float | None]] | None = None,
    sigma: float | Mapping[str, float] | None = None,
    y0: Any = None,
    method: str = "single",
    n_segments: int = 8,
    continuity_weight: float = 100.0,
    config: SolverConfig | None = None,
    max_steps: int = 100,
    rtol: float = 1e-8,
    atol: float = 1e-8,
) -> DynamicsFit:
    """Fit model parameters to measured time series through the ODE solve.

    Arguments:
        model: the start model (its parameter values are the initial guess).
        ts: sample times, s, shape ``(n,)``, strictly increasing; the run starts at ``ts[0]``.
        data: ``{channel: (n,) array}``: channels are state names (``model.state_names``) or
            keys of ``model.outputs``. Any subset; all finite.
        params: dotted paths of the fitted leaves (``"curve.mu_peak"``,
            ``"plant.wheel_loads"``, ...).
        bounds: ``{path: (lo, hi)}`` (either may be ``None``); the start must lie strictly
            inside. Without bounds a positive parameter is fitted in log (stays positive).
        sigma: noise standard deviation: a scalar for every channel, or per channel
            ``{channel: sigma}`` with a scalar or an ``(n,)`` array (per sample). Residuals
            are divided by it. A channel without one is normalised by the RMS of its data
            and the noise variance is then estimated from the residuals (``sigma2``).
        y0: initial state at ``ts[0]`` (known, not fitted); default
            ``model.default_initial_state()``.
        method: ``"single"`` or ``"multiple"`` shooting (see the module docstring).
        n_segments: number of multiple-shooting segments (at most ``n - 1``).
        continuity_weight: weight of the scaled continuity residuals (multiple shooting).
        config: the solve (default :data:`DEFAULT_CONFIG`: Rodas4, rtol 1e-8, atol 1e-10,
            forward-mode adjoint); its ``adjoint`` picks forward- or reverse-mode Jacobians.
        max_steps, rtol, atol: Levenberg-Marquardt step budget and tolerances (on the
            unconstrained variables, of order one, and on the cost).

    Returns:
        A :class:`DynamicsFit`; it does not raise when the optimiser fails: check
        ``fit.success``.
    """
    if not isinstance(model, AbstractVehicleModel):
        raise TypeError(f"model must be a vehicle model, got {type(model).__name__}")
    if method not in ("single", "multiple"):
        raise ValueError(f"method must be 'single' or 'multiple', got {method!r}")
    config = DEFAULT_CONFIG if config is None else config
    if not isinstance(config, SolverConfig):
        raise TypeError("config must be a jaxslip.SolverConfig")
    if not (isinstance(max_steps, int) and max_steps > 0):
        raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
    t = _check_ts(ts)
    n = t.shape[0]
    names, start = _resolve_params(model, params)
    kinds, lo, hi, scale, z0_theta = _transform_spec(names, start, bounds)
    p = len(kinds)

    y0a = np.asarray(model.default_initial_state() if y0 is None else y0, dtype=np.float64)
    ns = model.num_states
    if y0a.shape != (ns,):
        raise ValueError(
            f"y0 must have shape ({ns},) for states {model.state_names}, got {y0a.shape}"
        )
    if not np.all(np.isfinite(y0a)):
        raise ValueError("y0 contains a non-finite value")
    chans, d, sig, sigma_given, states = _resolve_data(model, t, data, sigma, y0a)
    if n * len(chans) < p:
        raise ValueError(f"{n * len(chans)} data values cannot determine {p} parameters")

    if method == "single":
        S, m, starts, gidx, mask = _segments(n, 1)
    else:
        if not (isinstance(n_segments, int) and 2 <= n_segments <= n - 1):
            raise ValueError(
                f"n_segments must be an integer in [2, n - 1 = {n - 1}], got {n_segments!r}"
            )
        if not (np.isfinite(continuity_weight) and continuity_weight > 0):
            raise ValueError(f"continuity_weight must be finite and > 0, got {continuity_weight!r}")
        S, m, starts, gidx, mask = _segments(n, n_segments)
    seg_ts = t[gidx]
    chan_state = tuple(states.index(c) if c in states else -1 for c in chans)
    shapes = tuple(start[nm].shape for nm in names)

    # Reference segment states: the start-parameter simulation, measured states from data.
    from .simulation import simulate

    if S > 1:
        ref = simulate(model, y0a, t0=t[0], t1=t[-1], ts=t, config=config)
        if ref.failures():
            raise ValueError(f"the start model's simulation failed: {ref.failures()}")
        ref_y = np.array(ref.ys)
        for j, _c in enumerate(chans):
            if chan_state[j] >= 0:
                ref_y[:, chan_state[j]] = d[:, j]
        s_ref = ref_y[starts[1:]]
        s_scale = np.maximum(np.sqrt(np.mean(ref_y**2, axis=0)), 1e-6)
    else:
        s_ref = np.zeros((0, ns))
        s_scale = np.ones(ns)

    problem = _Problem(
        model=model,
        names=names,
        shapes=shapes,
        kinds=kinds,
        chan_state=chan_state,
        chan_names=chans,
        config=config,
        n_free_seg=S - 1,
        lo=jnp.asarray(lo),
        hi=jnp.asarray(hi),
        scale=jnp.asarray(scale),
        y0=jnp.asarray(y0a),
        ts=jnp.asarray(t),
        seg_t0=jnp.asarray(t[starts]),
        seg_t1=jnp.asarray(seg_ts[:, -1]),
        seg_ts=jnp.asarray(seg_ts),
        gidx=jnp.asarray(gidx),
        mask=jnp.asarray(mask),
        data=jnp.asarray(d),
        sigma=jnp.asarray(sig),
        s_ref=jnp.asarray(s_ref),
        s_scale=jnp.asarray(s_scale),
        cont_w=jnp.asarray(float(continuity_weight)),
    )
    z0 = jnp.asarray(np.concatenate([z0_theta, np.zeros((S - 1) * ns)]))

    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol)
    jac_mode = "fwd" if problem.forward_jac() else "bwd"
    z, result, steps, r_all, jac_z, r0 = _lm_solve(problem, z0, solver, max_steps, jac_mode)

    r0, r_all, jac_z = (np.asarray(x) for x in (r0, r_all, jac_z))
    if S == 1 and np.any(r0 == _FAILED_RESIDUAL):
        # A failed start gives constant residuals with a zero Jacobian: Levenberg-Marquardt
        # cannot move and would report success at the start. (Multiple shooting checks its
        # reference simulation above; a failing segment there can still recover.)
        raise ValueError(
            "the start model's simulation failed (non-finite states, or the solve's "
            "max_steps ran out); start closer or change the solve (config)"
        )
    cost0 = float(0.5 * np.sum(r0**2))
    theta = np.asarray(problem.theta(z))
    # Jacobian w.r.t. the physical parameters: the transforms act element by element, so
    # d r / d theta = (d r / d z) / (d theta / d z) column by column (one JVP, no solve).
    dtheta_dz = np.asarray(jax.jvp(problem.theta, (z[:p],), (jnp.ones(p),))[1])
    with np.errstate(divide="ignore", invalid="ignore"):  # a sigmoid saturated at a bound
        jac_all = np.concatenate([jac_z[:, :p] / dtheta_dz, jac_z[:, p:]], axis=1)
    n_data = int(mask.sum()) * len(chans)
    n_res_data = gidx.size * len(chans)
    dof = n_data - p
    if sigma_given:
        sigma2 = 1.0
    else:
        sigma2 = float(np.sum(r_all[:n_res_data] ** 2) / dof) if dof > 0 else np.nan

    # Gauss-Newton covariance over all unknowns (segment states in scaled units), then the
    # parameters' block (marginal covariance).
    x_all = np.concatenate([theta, np.ones((S - 1) * ns)])
    all_names = tuple(f"e{i}" for i in range(x_all.shape[0]))
    cov_all, _, _, cond, _, _ = _fitting._uncertainty(all_names, x_all, jac_all, sigma2)
    cov = cov_all[:p, :p]
    se = np.sqrt(np.diag(cov))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)

    shape_of = dict(zip(names, shapes, strict=True))
    vals = [np.asarray(v) for v in _unflatten(names, shape_of, jnp.asarray(theta))]
    ses = [np.asarray(v) for v in _unflatten(names, shape_of, jnp.asarray(se))]
    fitted = _place(model, names, [np.asarray(v, np.float64) for v in vals])

    # model - data and the continuity defects, from the residuals' definitions.
    raw = r_all[:n_res_data].reshape(gidx.shape + (len(chans),)) * sig[gidx] * mask[..., None]
    rmse = {c: float(np.sqrt(np.sum(raw[..., j] ** 2) / mask.sum())) for j, c in enumerate(chans)}
    s0 = np.asarray(problem.seg_states(z))
    cont = r_all[n_res_data:] / float(continuity_weight)
    defect = float(np.max(np.abs(cont))) if S > 1 else 0.0

    def scalar_or_array(a):
        return float(a) if a.ndim == 0 else a

    return DynamicsFit(
        model=fitted,
        param_names=names,
        element_names=_element_names(names, start),
        values={nm: scalar_or_array(v) for nm, v in zip(names, vals, strict=True)},
        result=result,
        num_steps=int(steps),
        method=method,
        n_segments=S,
        rmse=rmse,
        cost=float(0.5 * np.sum(r_all**2)),
        initial_cost=cost0,
        continuity_defect=defect,
        segment_states=s0,
        num_samples=n_data,
        dof=dof,
        sigma2=float(sigma2),
        jacobian=jac_all[:n_res_data, :p],
        covariance=cov,
        standard_errors={nm: scalar_or_array(v) for nm, v in zip(names, ses, strict=True)},
        correlation=corr,
        condition_number=float(cond),
        y0=y0a,
    )
