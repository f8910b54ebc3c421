"""The design criteria and their gradients through the solves: a candidate model, its
predicted channels, the discrimination of candidates (each refitted, to first order, to the
others' predictions) and the Fisher information of a candidate's free parameters. Every
function here is traceable (knots and model values are array leaves)."""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxslip._fields import path_text
from jaxslip._numerics import safe_norm
from jaxslip._precision import float64_entry
from jaxslip.control.closed_loop import ClosedLoop
from jaxslip.design.inputs import InputLimits, knot_input, project_knots
from jaxslip.identification.dynamics import _get, _parts, _place
from jaxslip.simulation.integrate import SolverConfig, _solve_one
from jaxslip.vehicles.base import AbstractVehicleModel
from jaxslip.vehicles.inputs import AbstractSignal

__all__ = [
    "INSEPARABLE_CHI2",
    "Candidate",
    "DEFAULT_CONFIG",
    "check_design",
    "discrimination",
    "fisher_information",
    "predict",
]

DEFAULT_CONFIG = SolverConfig(solver="Rodas4", rtol=1e-6, atol=1e-8, max_steps=8192,
                              adjoint="forward")  # fmt: skip
"""The solves of a design: forward mode (the criterion's sensitivities and its gradient
are both forward-mode derivatives of the solve), a Rosenbrock solver (no Newton iteration
counts to differentiate)."""

TRACE_COUNTS = {"design_step": 0}
INSEPARABLE_CHI2 = 1e-2
"""A pair of candidates whose refit chi-square stays below this on every probe run (a
hundredth of one noise variance over the whole run) counts as inseparable by this rig."""
_RIDGE = 1e-12  # relative ridge of the refit's normal equations (scaled columns)
_LIMIT_PENALTY = 100.0


class Candidate(eqx.Module):
    """A model the new run should tell apart from the others, or whose parameters it
    should pin.

    Fields:
        name: its label (``"coulomb_drivetrain_friction"``).
        model: the model with its fitted values (a :class:`~jaxslip.SingleWheel` or an
            :class:`~jaxslip.AugmentedWheel`); its torque input is replaced by the design.
        free: dotted paths of the parameters refitted when this candidate is confronted
            with another's predictions (its effect's size, the calibrated traction
            parameters: ``("effects.0.T_c", "base.curve.mu_peak")``), or pinned by a
            Fisher-information design.
        input_paths: the paths of the input signals in ``model`` the design replaces, in
            the order of the knots' rows (default: its torques, the wheel's ``torque``, the
            robot's ``torques.0..2``; add the wheel's ``load_change`` to design the normal
            load's schedule as well).
        effect: the id of the effect that sets this candidate apart (``""``: none known).
            A candidate whose effect holds another's as a special case
            (:attr:`~jaxslip.vehicles.effects.AbstractEffect.special_cases`: Stribeck
            friction holds Coulomb friction) refits that one's runs exactly, so the pair
            is judged the other way only.
    """

    name: str = eqx.field(static=True)
    model: AbstractVehicleModel
    free: tuple[str, ...] = eqx.field(default=(), static=True, converter=tuple)
    input_paths: tuple[str, ...] = eqx.field(default=(), static=True, converter=tuple)
    effect: str = eqx.field(default="", static=True)

    def __check_init__(self):
        for p in self.free:
            try:
                v = _get(self.model, _parts(p))
            except (AttributeError, IndexError, TypeError, ValueError):
                raise ValueError(f"Candidate {self.name!r}: unknown parameter path {p!r} "
                                 f"of {type(self.model).__name__}") from None  # fmt: skip
            if np.ndim(v) != 0:
                raise ValueError(f"Candidate {self.name!r}: {p!r} must be a scalar parameter")
        _input_paths(self)  # raises if the model has no torque input

    @property
    def num_inputs(self) -> int:
        """How many torque signals the design replaces."""
        return len(_input_paths(self))

    def with_input(self, signal: AbstractSignal | Sequence[AbstractSignal]) -> AbstractVehicleModel:
        """The model with ``signal`` as its torque input (one signal per input path)."""
        signals = (signal,) if isinstance(signal, AbstractSignal) else tuple(signal)
        paths = _input_paths(self)
        if len(signals) != len(paths):
            raise ValueError(f"Candidate {self.name!r}: {len(paths)} designed input(s) "
                             f"({', '.join(paths)}), got {len(signals)} signal(s)")  # fmt: skip
        model = self.model
        for path, sig in zip(paths, signals, strict=True):
            parts = _parts(path)
            model = eqx.tree_at(lambda m, parts=parts: _get(m, parts), model, sig)
        return model

    def free_values(self) -> Float[Array, " p"]:
        return jnp.stack([jnp.asarray(_get(self.model, _parts(p)), jnp.float64)
                          for p in self.free]) if self.free else jnp.zeros((0,))  # fmt: skip


def _input_paths(c: Candidate) -> tuple[str, ...]:
    if isinstance(c.model, ClosedLoop):
        raise ValueError(
            f"Candidate {c.name!r}: a ClosedLoop has no torque input signal to design (its "
            "torques come from its controller): design the open-loop plant"
        )
    flat = jtu.tree_flatten_with_path(c.model, is_leaf=lambda x: isinstance(x, AbstractSignal))[0]
    paths = tuple(path_text(p) for p, leaf in flat if isinstance(leaf, AbstractSignal))
    if c.input_paths:
        bad = [p for p in c.input_paths if p not in paths]
        if bad:
            raise ValueError(f"Candidate {c.name!r}: input_paths {bad} are no input signals of "
                             f"{type(c.model).__name__}; it has {list(paths)}")  # fmt: skip
        return c.input_paths
    torques = tuple(p for p in paths if re.search(r"(^|\.)torques?(\.\d+)?$", p))
    if not torques:
        raise ValueError(
            f"Candidate {c.name!r}: {type(c.model).__name__} has no torque input signal to "
            f"design (its input signals: {list(paths) or 'none'}; name others in input_paths)"
        )
    return torques


def _check_inputs(cands: Sequence[Candidate], limits: InputLimits) -> None:
    for c in cands:
        if c.num_inputs != limits.n_inputs:
            raise ValueError(f"candidate {c.name!r} has {c.num_inputs} designed input(s) "
                             f"({', '.join(_input_paths(c))}) and the limits design "
                             f"{limits.n_inputs} (InputLimits.n_inputs)")  # fmt: skip
        missing = [n for n, top in (("v", limits.speed_max), ("slip", limits.slip_max),
                                    ("position", limits.position_max))
                   if top is not None and n not in _watchable(c.model)]  # fmt: skip
        if missing:
            what = {"v": "speed_max (a state v, or V1 and V2)",
                    "slip": "slip_max (an output slip, or slip1..3)",
                    "position": "position_max (states X and Y)"}  # fmt: skip
            raise ValueError(f"candidate {c.name!r}: {type(c.model).__name__} has nothing "
                             f"for the limit {', '.join(what[m] for m in missing)}")  # fmt: skip


# --------------------------------------------------------------------------------------
# Predictions and criteria (traceable: knots and model values are array leaves)


def _channels(model, ts, ys, channels):
    states = list(model.state_names)
    out = {}
    outs = None
    for c in channels:
        if c in states:
            out[c] = ys[:, states.index(c)]
        else:
            if outs is None:
                outs = model.evaluate_outputs(ts, ys)
            if c not in outs:
                raise ValueError(f"channel {c!r} is neither a state nor an output of "
                                 f"{type(model).__name__}: states {states}, outputs "
                                 f"{sorted(outs)}")  # fmt: skip
            out[c] = outs[c]
    return out


def _solve(model, limits: InputLimits, config: SolverConfig):
    ts = jnp.asarray(limits.sample_times())
    y0 = jnp.asarray(model.default_initial_state(), jnp.float64)
    sol = _solve_one(model, y0, ts[0], ts[-1], ts, None, config, False)
    return ts, sol


def _stack(pred: Mapping[str, Array], sigma: Mapping[str, float], channels) -> Array:
    return jnp.concatenate([pred[c] / sigma[c] for c in channels])


def _predicted(c: Candidate, knots, limits, channels, sigma, config, theta=None):
    """Normalised channels ``y / sigma`` stacked, shape ``(C n,)``, and the limited signals
    (``{"v": ..., "slip": ...}``, those with a limit), of candidate ``c`` under the knots
    (free values ``theta``)."""
    model = c.with_input(knot_input(knots, limits))
    if theta is not None and c.free:
        model = _place(model, list(c.free), [theta[i] for i in range(len(c.free))])
    ts, sol = _solve(model, limits, config)
    pred = _channels(model, ts, sol.ys, list(channels))
    return _stack(pred, sigma, channels), _watched(model, ts, sol.ys, limits)


def _with_sensitivities(c: Candidate, knots, limits, channels, sigma, config):
    """Candidate ``c``'s normalised channels ``y`` ``(C n,)``, their sensitivities ``J``
    to ``c.free`` ``(C n, p)`` and ``|v|``, from one solve with ``p`` tangents."""
    th0 = c.free_values()

    def y(th):
        yn, watched = _predicted(c, knots, limits, channels, sigma, config, th)
        return yn, (yn, watched)

    if not c.free:
        yn, watched = y(th0)[1]
        return yn, jnp.zeros((yn.shape[0], 0)), watched
    J, (yn, watched) = jax.jacfwd(y, has_aux=True)(th0)
    return yn, J, watched


def _refit_chi2(r: Array, J: Array) -> Array:
    """Chi-square left on the difference ``r`` (normalised) after a Gauss-Newton refit
    along the sensitivities ``J``: ``|r - J c|^2`` with ``(J^T J) c = J^T r``, columns
    scaled to unit norm and a tiny ridge (a parameter the run does not see adds
    nothing)."""
    if J.shape[1] == 0:
        return r @ r
    norm = jnp.sqrt(jnp.sum(J**2, axis=0)) + 1e-300
    Js = J / norm
    A = Js.T @ Js + _RIDGE * jnp.eye(Js.shape[1])
    coef = jnp.linalg.solve(A, Js.T @ r)
    res = r - Js @ coef
    return res @ res


def _discrimination(cands, knots, limits, channels, sigma, config):
    """Chi-square matrix ``D[a, b]``: what ``b``, refitted, leaves on ``a``'s prediction
    (diagonal 0), and the speed and slip limits' penalty. One solve per candidate, its
    sensitivities carried along: the refit of ``b`` to every other candidate's run uses
    them."""
    sol = [_with_sensitivities(c, knots, limits, channels, sigma, config) for c in cands]
    n = len(cands)
    D = jnp.stack([jnp.stack([jnp.zeros(()) if a == b else _refit_chi2(sol[a][0] - sol[b][0],
                                                                        sol[b][1])
                              for b in range(n)]) for a in range(n)])  # fmt: skip
    return D, _limit_penalty([p[2] for p in sol], limits)


def _watchable(model) -> set[str]:
    """The limited signals ``model`` has: ``v`` (speed), ``slip``, ``position``."""
    states, outs = set(model.state_names), set(model.output_names())
    out = set()
    if "v" in states or {"V1", "V2"} <= states:
        out.add("v")
    if "slip" in outs or {"slip1", "slip2", "slip3"} <= outs:
        out.add("slip")
    if {"X", "Y"} <= states:
        out.add("position")
    return out


def _watched(model, ts, ys, limits: InputLimits) -> dict[str, Array]:
    """The signals a limit applies to, each ``(n,)``: ``v`` under ``speed_max`` (the
    wheel's ``v``, m/s, or the robot body's speed ``|(V1, V2)|``), ``slip`` under
    ``slip_max`` (the wheel's, or the largest ``|slip_i|`` of the robot's wheels),
    ``position`` under ``position_max`` (``|(X - X0, Y - Y0)|``, m)."""
    states = list(model.state_names)
    col = lambda n: ys[:, states.index(n)]  # noqa: E731
    out = {}
    if limits.speed_max is not None:
        out["v"] = col("v") if "v" in states else safe_norm(jnp.stack([col("V1"), col("V2")], -1))
    if limits.slip_max is not None:
        outs = model.evaluate_outputs(ts, ys)
        out["slip"] = outs["slip"] if "slip" in outs else jnp.max(
            jnp.abs(jnp.stack([outs[f"slip{i}"] for i in (1, 2, 3)])), axis=0)  # fmt: skip
    if limits.position_max is not None:
        d = jnp.stack([col("X") - col("X")[0], col("Y") - col("Y")[0]], -1)
        out["position"] = safe_norm(d)
    return out


def _limit_penalty(watched: Sequence[Mapping[str, Array]], limits: InputLimits):
    """The mean squared relative excess of ``|v|`` over ``speed_max``, of ``|slip|`` over
    ``slip_max`` and of the distance from the start over ``position_max``, summed over the
    candidates (0 where the limits are met)."""
    pen = jnp.zeros(())
    for w in watched:
        for name, top in (("v", limits.speed_max), ("slip", limits.slip_max),
                          ("position", limits.position_max)):  # fmt: skip
            if top is not None and name in w:
                pen = pen + jnp.mean(jax.nn.relu(jnp.abs(w[name]) / top - 1.0) ** 2)
    return pen


def _fisher(c: Candidate, knots, limits, channels, sigma, config):
    """Fisher information of ``c.free``, relative (each sensitivity times the parameter's
    value; an absent parameter, 0, uses 1), shape ``(p, p)``, and the limits' penalty."""
    th0 = c.free_values()
    scale = jnp.where(th0 == 0, 1.0, jnp.abs(th0))

    def y(th):
        return _predicted(c, knots, limits, channels, sigma, config, th)

    J, watched = jax.jacfwd(y, has_aux=True)(th0)
    J = J * scale
    return J.T @ J, _limit_penalty([watched], limits)


def _criterion(z, cands, limits, channels, sigma, config, kind, pairs=None, prior=None):
    """The design's objective (to maximise) at unconstrained knots ``z`` (units of
    ``torque_max``): the log of the smallest refit chi-square, or the log-determinant /
    log smallest eigenvalue of the relative Fisher information; minus the penalty of the
    speed and slip limits."""
    knots = project_knots(z * jnp.asarray(limits.knot_scale()), limits)
    if kind == "discriminate":
        D, pen = _discrimination(cands, knots, limits, channels, sigma, config)
        n = len(cands)
        pairs = [(a, b) for a in range(n) for b in range(n) if a != b] if pairs is None else pairs
        off = jnp.stack([D[a, b] for a, b in pairs])
        val = jnp.log(jnp.min(off) + 1e-300)
    else:
        F, pen = _fisher(cands[0], knots, limits, channels, sigma, config)
        if prior is not None:  # the runs the user already has
            F = F + prior
        F = F + 1e-12 * jnp.trace(F) * jnp.eye(F.shape[0])
        if kind == "d_optimal":
            val = jnp.linalg.slogdet(F)[1]
        else:
            val = jnp.log(jnp.linalg.eigvalsh(F)[0])
    return val - _LIMIT_PENALTY * pen


@eqx.filter_jit
def _value_and_grad(z, cands, limits, channels, sigma, config, kind, pairs=None, prior=None):
    """Criterion and its gradient w.r.t. ``z`` for a batch of starts ``z`` ``(S, k)``, in
    forward mode (one tangent per knot; the solves' own sensitivities nested inside)."""
    TRACE_COUNTS["design_step"] += 1

    def one(zi):
        f = lambda x: _criterion(x, cands, limits, channels, sigma, config, kind, pairs, prior)  # noqa: E731
        basis = jnp.eye(zi.shape[0], dtype=zi.dtype)
        vals, grads = jax.vmap(lambda e: jax.jvp(f, (zi,), (e,)))(basis)
        return vals[0], grads

    return jax.vmap(one)(z)


@eqx.filter_jit
def _discrimination_jit(knots, cands, limits, channels, sigma, config):
    return _discrimination(cands, project_knots(knots, limits), limits, channels, sigma, config)


@eqx.filter_jit
def _fisher_jit(knots, cand, limits, channels, sigma, config):
    return _fisher(cand, project_knots(knots, limits), limits, channels, sigma, config)


# --------------------------------------------------------------------------------------
# Public functions


@float64_entry
def predict(
    candidate: Candidate,
    knots: Float[ArrayLike, "*m k"],
    limits: InputLimits,
    channels: Sequence[str],
    *,
    config: SolverConfig | None = None,
    watched: bool = False,
) -> dict[str, np.ndarray]:
    """The candidate's channels (their units) at the run's samples under the torques
    through ``knots`` (N m, shape :attr:`InputLimits.knot_shape`): ``{"t": (n,) s,
    channel: (n,)}``; with ``watched``, also the signals the limits apply to (``v``,
    ``slip``, ``position``, where a limit is set and the channel of that name is not
    asked for)."""
    config = DEFAULT_CONFIG if config is None else config
    _check_inputs([candidate], limits)
    ts, sol, pred = _predict_jit(candidate, jnp.asarray(knots, jnp.float64), limits,
                                 tuple(channels), config, bool(watched))  # fmt: skip
    if not bool(np.all(np.asarray(sol.ok))):
        raise RuntimeError(f"the solve of candidate {candidate.name!r} failed: "
                           f"{sol.failures()[0]['message']}")  # fmt: skip
    return {"t": np.asarray(ts), **{c: np.asarray(v) for c, v in pred.items()}}


@eqx.filter_jit
def _predict_jit(candidate, knots, limits, channels, config, watched):
    model = candidate.with_input(knot_input(knots, limits))
    ts, sol = _solve(model, limits, config)
    pred = _channels(model, ts, sol.ys, list(channels))
    if watched:
        extra = _watched(model, ts, sol.ys, limits)
        pred |= {k: v for k, v in extra.items() if k not in pred}
    return ts, sol, pred


@float64_entry
def discrimination(
    candidates: Sequence[Candidate],
    knots: Float[ArrayLike, "*m k"],
    limits: InputLimits,
    sigma: Mapping[str, float],
    *,
    config: SolverConfig | None = None,
) -> np.ndarray:
    """The linearised separation of the candidates by a run: ``D[a, b]`` is the
    chi-square (sum over samples and channels of ``((y_a - y_b) / sigma)^2``) that
    candidate ``b`` leaves on ``a``'s noise-free prediction after a Gauss-Newton refit of
    ``b.free``; 0 on the diagonal. With noise, ``D[a, b]`` is the expected excess of
    ``b``'s chi-square over ``a``'s on data from ``a``.

    Arguments:
        candidates: two or more.
        knots: the torques' knot values, N m, shape :attr:`InputLimits.knot_shape`
            (mapped into the limits first).
        limits: the run's duration, sample rate and limits.
        sigma: ``{channel: noise sd}`` (channel units) of the measured channels.
    """
    cands, channels, sigma, config = _checked(candidates, sigma, config, "discriminate")
    _check_inputs(cands, limits)
    D, _ = _discrimination_jit(jnp.asarray(knots, jnp.float64), cands, limits, channels, sigma,
                               config)  # fmt: skip
    return np.asarray(D)


@float64_entry
def fisher_information(
    candidate: Candidate,
    knots: Float[ArrayLike, "*m k"],
    limits: InputLimits,
    sigma: Mapping[str, float],
    *,
    config: SolverConfig | None = None,
) -> np.ndarray:
    """The relative Fisher information of ``candidate.free`` under the run, shape
    ``(p, p)``: ``J^T J`` with ``J`` the sensitivities of ``y / sigma`` to each parameter
    times its value. Its inverse's diagonal is the squared relative standard error."""
    cands, channels, sigma, config = _checked([candidate], sigma, config, "d_optimal")
    _check_inputs(cands, limits)
    F, _ = _fisher_jit(jnp.asarray(knots, jnp.float64), cands[0], limits, channels, sigma,
                       config)  # fmt: skip
    return np.asarray(F)


def check_design(
    candidates: Sequence[Candidate],
    sigma: Mapping[str, float],
    criterion: str,
    limits: InputLimits | None = None,
) -> None:
    """Raise ``ValueError`` naming what is wrong with a design's candidates, noise levels,
    criterion or (if given) limits against the candidates' inputs and signals (what
    :func:`design_input` checks before it solves anything)."""
    if criterion not in ("discriminate", "d_optimal", "e_optimal"):
        raise ValueError(f"criterion must be 'discriminate', 'd_optimal' or 'e_optimal', got "
                         f"{criterion!r}")  # fmt: skip
    cands = _checked(candidates, sigma, None, criterion)[0]
    if limits is not None:
        _check_inputs(cands, limits)


def _checked(candidates, sigma, config, kind):
    cands = tuple(candidates)
    if kind == "discriminate" and len(cands) < 2:
        raise ValueError(f"criterion 'discriminate' needs two or more candidates, got {len(cands)}")
    if kind != "discriminate":
        if len(cands) != 1:
            raise ValueError(f"criterion {kind!r} pins the parameters of one candidate, got "
                             f"{len(cands)}")  # fmt: skip
        if not cands[0].free:
            raise ValueError(f"criterion {kind!r}: candidate {cands[0].name!r} has no free "
                             "parameters to pin (Candidate.free)")  # fmt: skip
    names = [c.name for c in cands]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"candidate names must differ: {', '.join(dup)} given twice")
    if not sigma:
        raise ValueError("sigma: give the noise sd of at least one measured channel, "
                         "{channel: sd}")  # fmt: skip
    for c, s in sigma.items():
        ok = np.ndim(s) == 0 and not isinstance(s, bool | str)
        if not (ok and math.isfinite(float(np.asarray(s))) and float(np.asarray(s)) > 0):
            raise ValueError(f"sigma[{c!r}] must be a finite number > 0, got {s!r}")
    channels = tuple(sigma)
    return cands, channels, {c: jnp.asarray(float(np.asarray(s))) for c, s in sigma.items()}, (
        DEFAULT_CONFIG if config is None else config)  # fmt: skip
