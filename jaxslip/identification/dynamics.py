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
transforms of :mod:`jaxslip.identification.curves` (softplus for one side, sigmoid for two);
anything else is scaled, ``theta = |theta_0| z``.

Several runs of one vehicle are fitted together by passing lists (one model per run, the
same vehicle under each run's inputs; one ``ts``, ``data`` per run): the parameters are
shared, the runs are solved in one vmapped solve (shorter runs padded and masked; give
``Sampled`` inputs one length with :meth:`jaxslip.Sampled.padded`), and their residuals
stacked. :func:`fit_nested` fits several *nested sub-models* of one model in one vmapped,
once-compiled Levenberg-Marquardt program: each frees a subset of the listed parameters
and holds the rest at given values (the candidate models of
:func:`jaxslip.identification.diagnosis.diagnose`).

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
whose block is marginalised out), via :func:`jaxslip.identification.curves._uncertainty`.
``sigma2`` is 1 when every channel's noise ``sigma`` is given, else the residual variance of unit
weight (channels without a ``sigma`` are normalised by the RMS of their data).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jax.flatten_util import ravel_pytree

from jaxslip._batching import vmap_skip_one
from jaxslip._fields import json_ready as _plain
from jaxslip._fields import path_text
from jaxslip._precision import float64_entry, float64_mode
from jaxslip.identification import curves as _fitting
from jaxslip.simulation.integrate import (
    SolverConfig,
    _solve_one,
    simulate,
    simulate_batch,
    stack_models,
)
from jaxslip.simulation.sweeps import ChunkFailed, InProcessExecutor
from jaxslip.vehicles.base import AbstractVehicleModel

__all__ = [
    "fit_dynamics",
    "fitted_runs",
    "fits_dataset",
    "input_variable",
    "param_problems",
    "fit_nested",
    "fit_multistart",
    "DynamicsFit",
    "MultiStartFit",
    "DEFAULT_CONFIG",
]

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
        y0: the initial state used (``(R, num_states)`` for ``R`` runs).
        models: the fitted model of each run (``model`` is run 0's).
        residuals: normalised ``(model - data) / sigma``, shape ``(R, n_max, C)`` (NaN
            past a shorter run's end), channels in the order of :attr:`channels`.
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
    models: tuple = ()
    residuals: np.ndarray | None = None
    channels: tuple[str, ...] = ()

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

    def to_dict(self, start: AbstractVehicleModel | None = None) -> dict[str, Any]:
        """The fit as plain JSON-ready values (floats, lists, ``None`` for NaN or inf):
        status, method, values, standard errors, relative standard errors, the
        correlation table of the fitted elements, the residual statistics and costs; with
        ``start``, its values of the fitted parameters."""
        out = {
            "status": self.status,
            "method": self.method,
            "n_segments": self.n_segments,
            "values": {p: _plain(v) for p, v in self.values.items()},
            "standard_errors": {p: _plain(v) for p, v in self.standard_errors.items()},
            "relative_standard_errors": {
                p: _fitting._relative(self.standard_errors[p], self.values[p])
                for p in self.param_names
                if np.ndim(self.values[p]) == 0
            },
        }
        if start is not None:
            out["start"] = {p: _plain(np.asarray(_get(start, _parts(p)))) for p in self.param_names}
        return out | {
            "correlation": _fitting._correlation_table(self.element_names, self.correlation),
            "condition_number": _plain(self.condition_number),
            "rmse": {c: _plain(v) for c, v in self.rmse.items()},
            "num_samples": self.num_samples,
            "dof": self.dof,
            "sigma2": _plain(self.sigma2),
            "cost": _plain(self.cost),
            "initial_cost": _plain(self.initial_cost),
            "continuity_defect": _plain(self.continuity_defect),
        }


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


def param_problems(
    model: AbstractVehicleModel,
    params: Sequence[str],
    bounds: Mapping[str, Sequence[float | None]] | None = None,
    *,
    inputs: Sequence[str] = (),
) -> list[tuple[tuple[str | int, ...], str, Any]]:
    """What is wrong with ``params`` and ``bounds`` of a fit of ``model``, before fitting.

    Arguments:
        model: the start model.
        params: dotted paths of the leaves to fit (as :func:`fit_dynamics` takes them).
        bounds: ``{path: (lo, hi)}``, ``None`` for no bound.
        inputs: paths of the model's input signals taken from data (``torque``,
            ``torques.0``): not parameters.

    Returns:
        ``[(key, message, value)]``, one per problem, ``key`` locating it
        (``("params", 2)``, ``("bounds", "curve.mu_peak")``); empty if none. A message
        names what is allowed: the model's float leaves, the fitted paths, a start value
        strictly inside its bounds.
    """
    import jax.tree_util as jtu

    name = type(model).__name__
    leaves = [
        path_text(path)
        for path, leaf in jtu.tree_flatten_with_path(model)[0]
        if hasattr(leaf, "dtype") and np.issubdtype(np.asarray(leaf).dtype, np.floating)
    ]
    fittable = [p for p in leaves if not any(p.startswith(f"{t}.") for t in inputs)]
    out: list[tuple[tuple[str | int, ...], str, Any]] = []
    for i, p in enumerate(params):
        if any(p == t or p.startswith(f"{t}.") for t in inputs):
            out.append((("params", i), f"{p!r} is an input from the data (data.inputs)", p))
        elif p not in fittable:
            allowed = ", ".join(fittable)
            out.append((("params", i), f"unknown parameter path {p!r} of {name}; allowed: "
                        f"{allowed}", p))  # fmt: skip
    for k, (lo, hi) in (bounds or {}).items():
        if k not in params:
            out.append((("bounds", k), f"{k!r} is not fitted; fitted: {', '.join(params)}", None))
        elif k in fittable:
            for x in np.asarray(_get(model, _parts(k)), dtype=np.float64).ravel():
                if (lo is not None and not x > lo) or (hi is not None and not x < hi):
                    out.append((("bounds", k), f"the start value {k} = {x:g} must lie strictly "
                                f"inside the bounds [{lo}, {hi}]", None))  # fmt: skip
    return out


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
    """Per scalar element: kind, lo, hi, scale; start in z (see
    :mod:`jaxslip.identification.curves`): a parameter without bounds whose start is positive is
    fitted in log."""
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


# --------------------------------------------------------------------------------------
# Entry point
# --------------------------------------------------------------------------------------


def _z_of(name, theta, kinds, lo, hi, scale):
    """The unconstrained value of physical elements ``theta`` (inverse of ``_theta_of``)."""
    out = np.empty(len(kinds))
    for i, k in enumerate(kinds):
        x = float(theta[i])
        if k == _LOG:  # 0 is held exactly (exp(-inf) = 0), e.g. an effect switched off
            ok, v = x >= 0, (np.log(x / scale[i]) if x > 0 else (-np.inf if x == 0 else np.nan))
        elif k == _FREE:
            ok, v = True, x / scale[i]
        elif k == _LOWER:
            ok = x > lo[i]
            v = float(_fitting._softplus_inv((x - lo[i]) / scale[i])) if ok else np.nan
        elif k == _UPPER:
            ok = x < hi[i]
            v = float(_fitting._softplus_inv((hi[i] - x) / scale[i])) if ok else np.nan
        else:
            ok = lo[i] < x < hi[i]
            q = (x - lo[i]) / (hi[i] - lo[i])
            v = float(np.log(q) - np.log1p(-q)) if ok else np.nan
        if not (ok and (np.isfinite(v) or v == -np.inf)):
            raise ValueError(
                f"value {x} of {name} is outside the domain of its transform (a parameter "
                "started positive without bounds is fitted in log and must stay > 0; a "
                "bounded one must lie strictly inside its bounds)"
            )
        out[i] = v
    return out


def _as_runs(model, ts, data, sigma, y0):
    """Lists of per-run ``(model, ts, data, sigma, y0)``; a single run is a list of one."""
    if not isinstance(model, (list, tuple)):
        return [model], [ts], [data], [sigma], [y0]
    R = len(model)
    if R == 0:
        raise ValueError("model: give at least one run's model")
    for name, x in (("ts", ts), ("data", data)):
        if not isinstance(x, (list, tuple)) or len(x) != R:
            raise ValueError(f"{name}: with {R} runs' models give a list of {R} (one per run)")

    def per_run(name, x, single):
        if isinstance(x, (list, tuple)) and not single(x):
            if len(x) != R:
                raise ValueError(f"{name}: {len(x)} entries for {R} runs")
            return list(x)
        return [x] * R

    sig = per_run("sigma", sigma, lambda x: False)
    y0s = per_run("y0", y0, lambda x: not all(np.ndim(e) == 1 for e in x))
    return list(model), list(ts), list(data), sig, y0s


@dataclasses.dataclass
class _Prepared:
    problem: _Problem
    names: tuple[str, ...]
    start: dict[str, np.ndarray]
    z0_theta: np.ndarray
    models: list
    y0s: list
    ns: list  # samples per run
    chans: tuple[str, ...]
    sig: np.ndarray  # (R, n_max, C)
    sigma_given: bool
    method: str
    n_seg: int
    continuity_weight: float


def _prepare(model, ts, data, *, params, bounds, sigma, y0, method, n_segments,
             continuity_weight, config, typical=None) -> _Prepared:  # fmt: skip
    models, tss, datas, sigmas, y0s = _as_runs(model, ts, data, sigma, y0)
    R = len(models)
    for r, m in enumerate(models):
        if not isinstance(m, AbstractVehicleModel):
            raise TypeError(f"model{f' of run {r}' if R > 1 else ''} must be a vehicle model, "
                            f"got {type(m).__name__}")  # fmt: skip
    if method not in ("single", "multiple"):
        raise ValueError(f"method must be 'single' or 'multiple', got {method!r}")
    if method == "multiple" and R > 1:
        raise ValueError("method='multiple' takes one run; fit several runs by single shooting")
    config = DEFAULT_CONFIG if config is None else config
    if not isinstance(config, SolverConfig):
        raise TypeError("config must be a jaxslip.SolverConfig")
    names, start = _resolve_params(models[0], params)
    kinds, lo, hi, scale, z0_theta = _transform_spec(names, start, bounds)
    if typical:
        # A free parameter started at 0 gets the scale it is expected to have (so its
        # unknown is of order one, which Levenberg-Marquardt's damping assumes).
        elems = _element_names(names, start)
        scale, z0_theta = scale.copy(), z0_theta.copy()
        seen: dict[str, int] = {}
        for j, e in enumerate(elems):
            base = e.split("[")[0]
            pos = seen[base] = seen.get(base, -1) + 1
            if kinds[j] == _FREE and base in typical:
                x = z0_theta[j] * scale[j]
                scale[j] = float(np.ravel(typical[base])[pos if np.size(typical[base]) > 1 else 0])
                z0_theta[j] = x / scale[j]
    p = len(kinds)

    runs = []
    ns_ = models[0].num_states
    where = lambda r: f" (run {r})" if R > 1 else ""  # noqa: E731
    for r in range(R):
        t = _check_ts(tss[r])
        y0a = np.asarray(
            models[r].default_initial_state() if y0s[r] is None else y0s[r], dtype=np.float64
        )
        if y0a.shape != (ns_,):
            raise ValueError(
                f"y0{where(r)} must have shape ({ns_},) for states {models[r].state_names}, "
                f"got {y0a.shape}"
            )
        if not np.all(np.isfinite(y0a)):
            raise ValueError(f"y0{where(r)} contains a non-finite value")
        try:
            chans, d, sig, given, states = _resolve_data(models[r], t, datas[r], sigmas[r], y0a)
        except (ValueError, TypeError) as e:
            raise type(e)(f"{e}{where(r)}") from None
        if r and chans != runs[0][1]:
            raise ValueError(f"run {r} has channels {chans}; run 0 has {runs[0][1]}")
        if r and given != runs[0][3]:
            raise ValueError("give sigma for every channel of every run, or for none")
        runs.append((t, chans, d, given, sig, y0a, states))
    chans, sigma_given, states = runs[0][1], runs[0][3], runs[0][6]
    n_tot = sum(x[0].shape[0] for x in runs)
    if n_tot * len(chans) < p:
        raise ValueError(f"{n_tot * len(chans)} data values cannot determine {p} parameters")

    if method == "single":
        n_max = max(x[0].shape[0] for x in runs)
        S = 1
        seg_ts = np.stack([np.pad(x[0], (0, n_max - x[0].shape[0]), mode="edge") for x in runs])
        gidx = np.minimum(np.arange(n_max)[None], np.asarray([[x[0].shape[0] - 1] for x in runs]))
        mask = np.arange(n_max)[None] < np.asarray([[x[0].shape[0]] for x in runs])
        seg_ts, gidx, mask = seg_ts[:, None], gidx[:, None], mask[:, None]
        starts = np.zeros((1,), int)
    else:
        n = runs[0][0].shape[0]
        if not (isinstance(n_segments, int) and 2 <= n_segments <= n - 1):
            raise ValueError(
                f"n_segments must be an integer in [2, n - 1 = {n - 1}], got {n_segments!r}"
            )
        if not (np.isfinite(continuity_weight) and continuity_weight > 0):
            raise ValueError(f"continuity_weight must be finite and > 0, got {continuity_weight!r}")
        S, _, starts, g, mk = _segments(n, n_segments)
        seg_ts, gidx, mask = runs[0][0][g][None], g[None], mk[None]
        n_max = n
    pad = lambda a: np.pad(a, ((0, n_max - a.shape[0]), (0, 0)), mode="edge")  # noqa: E731
    d_all = np.stack([pad(x[2]) for x in runs])
    sig_all = np.stack([pad(x[4]) for x in runs])
    chan_state = tuple(states.index(c) if c in states else -1 for c in chans)
    shapes = tuple(start[nm].shape for nm in names)
    try:
        stacked = stack_models(models)
    except ValueError as e:
        raise ValueError(
            f"the runs' models must share one structure (inputs of the same kind and number of "
            f"samples; pad shorter input tables): {e}"
        ) from None

    # Reference segment states: the start-parameter simulation, measured states from data.
    if S > 1:
        t = runs[0][0]
        ref = simulate(models[0], runs[0][5], t0=t[0], t1=t[-1], ts=t, config=config)
        if ref.failures():
            raise ValueError(f"the start model's simulation failed: {ref.failures()}")
        ref_y = np.array(ref.ys)
        for j in range(len(chans)):
            if chan_state[j] >= 0:
                ref_y[:, chan_state[j]] = d_all[0, :, j]
        s_ref = ref_y[starts[1:]][None]
        s_scale = np.maximum(np.sqrt(np.mean(ref_y**2, axis=0)), 1e-6)
    else:
        s_ref = np.zeros((R, 0, ns_))
        s_scale = np.ones(ns_)

    problem = _Problem(
        model=stacked,
        names=names,
        shapes=shapes,
        kinds=kinds,
        chan_state=chan_state,
        chan_names=chans,
        config=config,
        n_free_seg=S - 1,
        free_idx=jnp.arange(p),
        z_fixed=jnp.asarray(z0_theta),
        lo=jnp.asarray(lo),
        hi=jnp.asarray(hi),
        scale=jnp.asarray(scale),
        y0=jnp.asarray(np.stack([x[5] for x in runs])),
        seg_t0=jnp.asarray(seg_ts[:, :, 0]),
        seg_t1=jnp.asarray(seg_ts[:, :, -1]),
        seg_ts=jnp.asarray(seg_ts),
        gidx=jnp.asarray(gidx),
        mask=jnp.asarray(mask),
        data=jnp.asarray(d_all),
        sigma=jnp.asarray(sig_all),
        s_ref=jnp.asarray(s_ref),
        s_scale=jnp.asarray(s_scale),
        cont_w=jnp.asarray(float(continuity_weight)),
    )
    return _Prepared(problem, names, start, np.asarray(z0_theta), models,
                     [x[5] for x in runs], [x[0].shape[0] for x in runs], chans, sig_all,
                     sigma_given, method, S, float(continuity_weight))  # fmt: skip


def _finish(prep: _Prepared, problem: _Problem, z, result, steps, r_all, jac_z, r0) -> DynamicsFit:
    """The :class:`DynamicsFit` of the elements ``problem`` frees."""
    z, r0, r_all, jac_z = (np.asarray(x) for x in (z, r0, r_all, jac_z))
    free_idx = np.asarray(problem.free_idx)
    P = np.asarray(problem.z_fixed).shape[0]
    real = free_idx < P
    F = free_idx.shape[0]
    if prep.n_seg == 1 and np.any(r0 == _FAILED_RESIDUAL):
        # A failed start gives constant residuals with a zero Jacobian: Levenberg-Marquardt
        # cannot move and would report success at the start. (Multiple shooting checks its
        # reference simulation; a failing segment there can still recover.)
        raise ValueError(
            "the start model's simulation failed (non-finite states, or the solve's "
            "max_steps ran out); start closer or change the solve (config)"
        )
    cost0 = float(0.5 * np.sum(r0**2))
    theta_full = np.asarray(problem.theta(jnp.asarray(z)))
    # Jacobian w.r.t. the physical parameters: the transforms act element by element, so
    # d r / d theta = (d r / d z) / (d theta / d z) column by column (one JVP, no solve).
    zf = problem.z_full(jnp.asarray(z))
    lo, hi, sc = problem.lo, problem.hi, problem.scale
    dtheta = np.asarray(
        jax.jvp(lambda u: _theta_of(u, problem.kinds, lo, hi, sc), (zf,), (jnp.ones(P),))[1]
    )
    cols = free_idx[real]
    with np.errstate(divide="ignore", invalid="ignore"):  # a sigmoid saturated at a bound
        jac_all = np.concatenate([jac_z[:, :F][:, real] / dtheta[cols], jac_z[:, F:]], axis=1)
    p = int(real.sum())
    gidx, mask = np.asarray(problem.gidx), np.asarray(problem.mask)
    C = len(prep.chans)
    n_data = int(mask.sum()) * C
    n_res_data = gidx.size * C
    dof = n_data - p
    if prep.sigma_given:
        sigma2 = 1.0
    else:
        sigma2 = float(np.sum(r_all[:n_res_data] ** 2) / dof) if dof > 0 else np.nan

    # Gauss-Newton covariance over all unknowns (segment states in scaled units), then the
    # parameters' block (marginal covariance).
    S, ns = prep.n_seg, problem.y0.shape[1]
    x_all = np.concatenate([theta_full[cols], np.ones((S - 1) * ns)])
    all_names = tuple(f"e{i}" for i in range(x_all.shape[0]))
    cov_all, _, _, cond, _, _ = _fitting._uncertainty(all_names, x_all, jac_all, sigma2)
    cov = cov_all[:p, :p]
    se_el = np.sqrt(np.diag(cov))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se_el, se_el)
    se_full = np.full(P, np.nan)
    se_full[cols] = se_el

    shape_of = dict(zip(prep.names, problem.shapes, strict=True))
    vals = [np.asarray(v) for v in _unflatten(prep.names, shape_of, jnp.asarray(theta_full))]
    ses = [np.asarray(v) for v in _unflatten(prep.names, shape_of, jnp.asarray(se_full))]
    fitted = [_place(m, prep.names, [np.asarray(v, np.float64) for v in vals]) for m in prep.models]

    # Normalised and raw model - data per run and sample, from the residuals' definitions.
    R, n_max = prep.sig.shape[:2]
    rn = r_all[:n_res_data].reshape(gidx.shape + (C,))
    res = np.full((R, n_max, C), np.nan)
    for r in range(R):
        g, mk = gidx[r][mask[r]], mask[r]
        res[r, g] = rn[r][mk]
    raw = res * prep.sig
    rmse = {c: float(np.sqrt(np.nanmean(raw[..., j] ** 2))) for j, c in enumerate(prep.chans)}
    s0 = np.asarray(problem.seg_states(jnp.asarray(z)))
    cont = r_all[n_res_data:] / prep.continuity_weight
    defect = float(np.max(np.abs(cont))) if S > 1 else 0.0
    all_elems = _element_names(prep.names, prep.start)
    free_elems = tuple(all_elems[i] for i in cols)
    sub = [k for k, nm in enumerate(prep.names) if any(e.split("[")[0] == nm for e in free_elems)]

    def scalar_or_array(a):
        return float(a) if a.ndim == 0 else a

    return DynamicsFit(
        model=fitted[0],
        param_names=tuple(prep.names[k] for k in sub),
        element_names=free_elems,
        values={prep.names[k]: scalar_or_array(vals[k]) for k in sub},
        result=result,
        num_steps=int(steps),
        method=prep.method,
        n_segments=S,
        rmse=rmse,
        cost=float(0.5 * np.sum(r_all**2)),
        initial_cost=cost0,
        continuity_defect=defect,
        segment_states=s0[0] if R == 1 else s0,
        num_samples=n_data,
        dof=dof,
        sigma2=float(sigma2),
        jacobian=jac_all[:n_res_data, :p],
        covariance=cov,
        standard_errors={prep.names[k]: scalar_or_array(ses[k]) for k in sub},
        correlation=corr,
        condition_number=float(cond),
        y0=prep.y0s[0] if R == 1 else np.stack(prep.y0s),
        models=tuple(fitted),
        residuals=res,
        channels=prep.chans,
    )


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
        method: ``"single"`` or ``"multiple"`` shooting (see the module docstring; multiple
            shooting takes one run).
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
        :class:`jaxslip.simulation.sweeps.AbstractExecutor`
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
    ``executor``, as tasks of a :class:`jaxslip.simulation.sweeps.AbstractExecutor` in groups of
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


def fitted_runs(
    start: AbstractVehicleModel,
    fit: DynamicsFit | None,
    ts: Any,
    y0: Any,
    *,
    config: SolverConfig | None = None,
) -> dict[str, Any]:
    """The start model's and the fitted model's trajectories on the data's times, states
    and outputs, for a figure or a table of a fit against its data.

    Arguments:
        start: the model the fit started from (its start values).
        fit: of :func:`fit_dynamics` on one run (``None``: a fit that raised; only the
            start is solved).
        ts: the run's sample times, s, shape ``(n,)``.
        y0: the initial state, shape ``(num_states,)``.
        config: the solve (default :data:`DEFAULT_CONFIG`).

    Returns:
        ``{"start": {name: (n,) array}, "fit": {name: (n,) array} or None, "ok": bool}``:
        every state and output by name in the model's units; ``ok`` is whether every solve
        succeeded.
    """
    ts = np.asarray(ts, dtype=np.float64)
    models = [start] + ([fit.model] if fit is not None else [])
    stacked = stack_models(models)
    sol = simulate_batch(stacked, np.stack([np.asarray(y0)] * len(models)), t0=float(ts[0]),
                         t1=float(ts[-1]), ts=ts, config=config or DEFAULT_CONFIG)  # fmt: skip
    with float64_mode():
        tg = jnp.asarray(ts)
        outs = eqx.filter_vmap(lambda m, y: m.evaluate_outputs(tg, y))(stacked, sol.ys)
    ys = np.asarray(sol.ys)
    out: dict[str, Any] = {"start": None, "fit": None,
                           "ok": bool(np.all(np.asarray(sol.result_codes()) == 0))}  # fmt: skip
    for i, which in enumerate(("start", "fit")[: len(models)]):
        run = {name: ys[i, :, j] for j, name in enumerate(start.state_names)}
        run.update({k: np.asarray(v)[i] for k, v in outs.items()})
        out[which] = run
    return out


def input_variable(target: str) -> str:
    """The dataset variable of an input signal in :func:`fits_dataset`: ``torques.0`` ->
    ``input_torques_0``."""
    return "input_" + target.replace(".", "_")


def fits_dataset(
    starts: Sequence[AbstractVehicleModel],
    fits: Sequence[DynamicsFit | None],
    ts: Any,
    data: Mapping[str, Any],
    y0s: Sequence[Any],
    *,
    inputs: Mapping[str, Any] | None = None,
    runs: Sequence[Mapping[str, Any]] | None = None,
    config: SolverConfig | None = None,
):
    """Fits of one run (one per start, e.g. a sweep over start values) as an xarray
    Dataset, with units as attributes.

    Arguments:
        starts: each fit's start model (one structure: the same vehicle and states).
        fits: of :func:`fit_dynamics`, one per start (``None``: a fit that raised).
        ts: the run's sample times, s, shape ``(n,)``.
        data: ``{channel: (n,) array}``, the measured channels.
        y0s: each fit's initial state, shape ``(num_states,)``.
        inputs: ``{target: (n,) array}``: the input signals' samples (``torques.0``, N m).
        runs: :func:`fitted_runs` of each fit, if computed already (else solved here).
        config: the solve of the trajectories (default :data:`DEFAULT_CONFIG`).

    Returns:
        Dims ``(member, time)``: ``data_CHANNEL`` (time only), ``start_NAME`` and ``NAME``
        (the start model's and the fitted model's trajectories, every state and output),
        ``input_TARGET``, a ``status`` per member (0: the fit succeeded), and per fitted
        scalar parameter ``value_PATH`` and ``standard_error_PATH`` (member; the path's
        dots as underscores, the path in the ``path`` attribute).
    """
    import xarray as xr

    ts = np.asarray(ts, dtype=np.float64)
    n, nt = len(starts), ts.shape[0]
    if runs is None:
        runs = [
            fitted_runs(s, f, ts, y, config=config)
            for s, f, y in zip(starts, fits, y0s, strict=True)
        ]
    units = starts[0].trajectory_units()
    data_vars: dict[str, Any] = {}
    for c, v in data.items():
        data_vars[f"data_{c}"] = (("time",), np.asarray(v), {"units": units.get(c, "")})
    for target, values in (inputs or {}).items():
        attrs = {"long_name": f"input {target}"}
        data_vars[input_variable(target)] = (("time",), np.asarray(values), attrs)
    for which in ("start", "fit"):
        for name in units:
            arr = np.full((n, nt), np.nan)
            for k, r in enumerate(runs):
                if r[which] is not None:
                    arr[k] = r[which][name]
            key = name if which == "fit" else f"start_{name}"
            data_vars[key] = (("member", "time"), arr, {"units": units[name]})
    data_vars["status"] = (
        ("member",),
        np.asarray([0 if f is not None and f.success else 1 for f in fits], np.int16),
        {"long_name": "0 = the fit succeeded"},
    )
    for f in fits:
        for p in [] if f is None else f.param_names:
            key = p.replace(".", "_")
            if np.ndim(f.values[p]) or f"value_{key}" in data_vars:
                continue
            vals = [np.nan if g is None else float(g.values[p]) for g in fits]
            ses = [np.nan if g is None else float(g.standard_errors[p]) for g in fits]
            attrs = {"long_name": f"fitted {p}", "path": p}
            data_vars[f"value_{key}"] = (("member",), np.asarray(vals), attrs)
            attrs = {"long_name": f"standard error of {p} (Gauss-Newton)", "path": p}
            data_vars[f"standard_error_{key}"] = (("member",), np.asarray(ses), attrs)
    coords = {"member": ("member", np.arange(n)), "time": ("time", ts, {"units": "s"})}
    return xr.Dataset(data_vars, coords=coords)
