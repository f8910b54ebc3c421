"""Designed runs: the criteria (discrimination of candidates, Fisher information of
parameters), their gradients through the solves, the multistart optimisation and the
nonlinear check of the separation found."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np
import optax
from jaxtyping import Array, ArrayLike, Float, PRNGKeyArray

from jaxslip._fields import path_text
from jaxslip._precision import float64_entry
from jaxslip.design.inputs import InputLimits, chirp_input, knot_input, project_knots
from jaxslip.identification.dynamics import _get, _parts, _place, fit_dynamics
from jaxslip.simulation.integrate import SolverConfig, _solve_one
from jaxslip.vehicles import effects as fx
from jaxslip.vehicles.base import AbstractVehicleModel
from jaxslip.vehicles.inputs import AbstractSignal

__all__ = [
    "INSEPARABLE_CHI2",
    "Candidate",
    "DEFAULT_CONFIG",
    "DesignResult",
    "check_design",
    "check_separation",
    "design_input",
    "fisher_from_fit",
    "fisher_from_record",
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
        input_path: the path of the torque signal in ``model`` (default: found, the one
            :class:`~jaxslip.vehicles.inputs.AbstractSignal` of the model).
        effect: the id of the effect that sets this candidate apart (``""``: none known).
            A candidate whose effect holds another's as a special case
            (:attr:`~jaxslip.vehicles.effects.AbstractEffect.special_cases`: Stribeck
            friction holds Coulomb friction) refits that one's runs exactly, so the pair
            is judged the other way only.
    """

    name: str = eqx.field(static=True)
    model: AbstractVehicleModel
    free: tuple[str, ...] = eqx.field(default=(), static=True, converter=tuple)
    input_path: str = eqx.field(default="", static=True)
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
        _input_path(self)  # raises if the model has no single torque input

    def with_input(self, signal: AbstractSignal) -> AbstractVehicleModel:
        """The model with ``signal`` as its torque input."""
        parts = _parts(_input_path(self))
        return eqx.tree_at(lambda m: _get(m, parts), self.model, signal)

    def free_values(self) -> Float[Array, " p"]:
        return jnp.stack([jnp.asarray(_get(self.model, _parts(p)), jnp.float64)
                          for p in self.free]) if self.free else jnp.zeros((0,))  # fmt: skip


def _input_path(c: Candidate) -> str:
    if c.input_path:
        return c.input_path
    flat = jtu.tree_flatten_with_path(c.model, is_leaf=lambda x: isinstance(x, AbstractSignal))[0]
    paths = [path_text(p) for p, leaf in flat if isinstance(leaf, AbstractSignal)]
    if len(paths) != 1:
        raise ValueError(
            f"Candidate {c.name!r}: a design replaces one torque input, and "
            f"{type(c.model).__name__} has {len(paths)} ({', '.join(paths) or 'none'}); "
            "give input_path (the omni robot's three torques are not designed yet)"
        )
    return paths[0]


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
    watched = _limited_channels(c, limits)
    pred = _channels(model, ts, sol.ys, [*channels, *(w for w in watched if w not in channels)])
    return _stack(pred, sigma, channels), {w: pred[w] for w in watched}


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


def _limit_penalty(watched: Sequence[Mapping[str, Array]], limits: InputLimits):
    """The mean squared relative excess of ``|v|`` over ``speed_max`` and of ``|slip|``
    over ``slip_max``, summed over the candidates (0 where the limits are met)."""
    pen = jnp.zeros(())
    for w in watched:
        for name, top in (("v", limits.speed_max), ("slip", limits.slip_max)):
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
    knots = project_knots(z * limits.torque_max, limits)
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
    knots: Float[ArrayLike, " k"],
    limits: InputLimits,
    channels: Sequence[str],
    *,
    config: SolverConfig | None = None,
) -> dict[str, np.ndarray]:
    """The candidate's channels (their units) at the run's samples under the torque
    through ``knots`` (N m): ``{"t": (n,) s, channel: (n,)}``."""
    config = DEFAULT_CONFIG if config is None else config
    model = candidate.with_input(knot_input(jnp.asarray(knots, jnp.float64), limits))
    ts, sol = _solve(model, limits, config)
    if not bool(np.all(np.asarray(sol.ok))):
        raise RuntimeError(f"the solve of candidate {candidate.name!r} failed: "
                           f"{sol.failures()[0]['message']}")  # fmt: skip
    pred = _channels(model, ts, sol.ys, list(channels))
    return {"t": np.asarray(ts), **{c: np.asarray(v) for c, v in pred.items()}}


@float64_entry
def discrimination(
    candidates: Sequence[Candidate],
    knots: Float[ArrayLike, " k"],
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
        knots: the torque's knot values, N m, shape ``(limits.n_knots,)`` (mapped into
            the limits first).
        limits: the run's duration, sample rate and limits.
        sigma: ``{channel: noise sd}`` (channel units) of the measured channels.
    """
    cands, channels, sigma, config = _checked(candidates, sigma, config, "discriminate")
    D, _ = _discrimination_jit(jnp.asarray(knots, jnp.float64), cands, limits, channels, sigma,
                               config)  # fmt: skip
    return np.asarray(D)


@float64_entry
def fisher_information(
    candidate: Candidate,
    knots: Float[ArrayLike, " k"],
    limits: InputLimits,
    sigma: Mapping[str, float],
    *,
    config: SolverConfig | None = None,
) -> np.ndarray:
    """The relative Fisher information of ``candidate.free`` under the run, shape
    ``(p, p)``: ``J^T J`` with ``J`` the sensitivities of ``y / sigma`` to each parameter
    times its value. Its inverse's diagonal is the squared relative standard error."""
    cands, channels, sigma, config = _checked([candidate], sigma, config, "d_optimal")
    F, _ = _fisher_jit(jnp.asarray(knots, jnp.float64), cands[0], limits, channels, sigma,
                       config)  # fmt: skip
    return np.asarray(F)


@dataclasses.dataclass(frozen=True)
class DesignResult:
    """The result of :func:`design_input`.

    Attributes:
        criterion: ``"discriminate"``, ``"d_optimal"`` or ``"e_optimal"``.
        knots: the designed torque's knot values, N m, shape ``(n_knots,)``; ``knot_times``
            their times, s.
        signal: the designed torque as a :class:`~jaxslip.Sampled` signal.
        value: the criterion at the design (log smallest refit chi-square, or log det /
            log smallest eigenvalue of the relative Fisher information).
        reference_value: the same for the hand-made reference run (:func:`chirp_input` of
            the same limits).
        separation, reference_separation: the discrimination matrices (linearised refits;
            ``None`` for a Fisher design) of the design and of the reference.
        fisher, reference_fisher: the relative Fisher information (``None`` for a
            discrimination design).
        predicted: ``{candidate: {"t", channel: (n,)}}`` under the design.
        history: the best criterion over the starts at each step, ``(steps,)``.
        start_values: the final criterion of each start.
        limits_ok: whether the design meets every limit (checked on the knots and the
            predicted speeds); ``limit_report`` says by how much.
        status: ``"successful"``, ``"failed"`` (no start gave a finite criterion; see
            ``message``) or ``"inseparable"`` (no probe run separates any pair: the knots
            are the reference run's).
        inseparable: the pairs of candidates that no probe run separated (left out of the
            criterion; named in ``message``).
        pairs: the ordered pairs ``(a, b)`` the criterion counts (``b`` refitted to ``a``'s
            run; the smallest of their separations is the criterion).
        relative_standard_errors: for a Fisher design, ``{"before", "after",
            "after_reference"}``: each parameter's predicted relative standard error from
            the prior runs alone (``None`` without ``prior_fisher``), with the designed run
            added, and with the reference run added instead.
        timings: wall seconds by stage.
    """

    criterion: str
    knot_times: np.ndarray
    knots: np.ndarray
    signal: Any
    value: float
    reference_value: float
    separation: np.ndarray | None
    reference_separation: np.ndarray | None
    fisher: np.ndarray | None
    reference_fisher: np.ndarray | None
    predicted: dict[str, dict[str, np.ndarray]]
    history: np.ndarray
    start_values: np.ndarray
    limits_ok: bool
    limit_report: dict[str, float]
    status: str
    message: str
    candidates: tuple[str, ...]
    timings: dict[str, float]
    inseparable: list[tuple[str, str]] = dataclasses.field(default_factory=list)
    pairs: list[tuple[str, str]] = dataclasses.field(default_factory=list)
    relative_standard_errors: dict[str, Any] | None = None

    @property
    def gain_over_reference(self) -> float:
        """How much better the design is than the reference run: the ratio of the
        smallest refit chi-squares (discrimination), or of the Fisher criteria
        (``exp`` of the difference of their logs)."""
        if not (math.isfinite(self.value) and math.isfinite(self.reference_value)):
            return float("nan")
        return float(math.exp(self.value - self.reference_value))

    def smallest_separation(self, reference: bool = False) -> float | None:
        """The smallest separation (chi-square) over the counted :attr:`pairs`, of the
        design or of the reference run; ``None`` for a Fisher design."""
        D = self.reference_separation if reference else self.separation
        if D is None or not self.pairs:
            return None
        idx = {n: i for i, n in enumerate(self.candidates)}
        return float(min(D[idx[a], idx[b]] for a, b in self.pairs))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready values (no trajectories)."""

        def mat(m):
            return None if m is None else np.asarray(m).tolist()

        return {
            "criterion": self.criterion, "status": self.status, "message": self.message,
            "candidates": list(self.candidates), "value": self.value,
            "reference_value": self.reference_value,
            "gain_over_reference": self.gain_over_reference,
            "smallest_separation": self.smallest_separation(),
            "reference_smallest_separation": self.smallest_separation(reference=True),
            "separation": mat(self.separation),
            "reference_separation": mat(self.reference_separation),
            "fisher": mat(self.fisher), "reference_fisher": mat(self.reference_fisher),
            "knot_times_s": self.knot_times.tolist(), "knots_N_m": self.knots.tolist(),
            "start_values": self.start_values.tolist(), "history": self.history.tolist(),
            "limits_ok": self.limits_ok, "limit_report": dict(self.limit_report),
            "inseparable": [list(p) for p in self.inseparable],
            "pairs": [list(p) for p in self.pairs],
            "relative_standard_errors": self.relative_standard_errors,
            "timings_s": dict(self.timings),
        }  # fmt: skip


def check_design(
    candidates: Sequence[Candidate], sigma: Mapping[str, float], criterion: str
) -> None:
    """Raise ``ValueError`` naming what is wrong with a design's candidates, noise levels
    or criterion (what :func:`design_input` checks before it solves anything)."""
    if criterion not in ("discriminate", "d_optimal", "e_optimal"):
        raise ValueError(f"criterion must be 'discriminate', 'd_optimal' or 'e_optimal', got "
                         f"{criterion!r}")  # fmt: skip
    _checked(candidates, sigma, None, criterion)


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


@float64_entry
def design_input(
    candidates: Sequence[Candidate],
    limits: InputLimits,
    sigma: Mapping[str, float],
    *,
    criterion: str = "discriminate",
    starts: int = 4,
    steps: int = 40,
    learning_rate: float = 0.05,
    key: PRNGKeyArray | None = None,
    config: SolverConfig | None = None,
    prior_fisher: ArrayLike | None = None,
) -> DesignResult:
    """Design the torque of a new run within ``limits``, by gradient through the solves.

    Arguments:
        candidates: for ``"discriminate"``, the models to tell apart (two or more, each
            with its fitted values and the parameters refitted when it is confronted with
            another's data); for ``"d_optimal"`` / ``"e_optimal"``, one model whose
            ``free`` parameters the run should pin.
        limits: duration, sample rate, torque and torque-rate limits, knots, speed limit.
        sigma: ``{channel: noise sd}`` of the channels the run will measure (states or
            outputs; channel units).
        criterion: ``"discriminate"``, ``"d_optimal"`` or ``"e_optimal"``.
        starts: starts optimised together (vmapped): the reference chirp, then random
            knots (uniform within the amplitude limit, mapped into the rate limit).
        steps: Adam steps; the best iterate of every start is kept.
        learning_rate: Adam's step, in units of ``torque_max``.
        key: PRNG key of the random starts (default ``PRNGKey(0)``).
        config: the solves (default :data:`DEFAULT_CONFIG`: forward mode is required).
        prior_fisher: for a Fisher design, the relative Fisher information of the runs the
            user already has, shape ``(p, p)`` in the order of ``candidate.free``
            (:func:`fisher_from_fit`): the design maximises the criterion of the sum, and
            the result gives the relative standard errors before and after.

    Returns:
        A :class:`DesignResult`; the separation it reports is the linearised one (check it
        with :func:`check_separation`).
    """
    check_design(candidates, sigma, criterion)
    if not (isinstance(starts, int) and starts >= 1):
        raise ValueError(f"starts must be an integer >= 1, got {starts!r}")
    if not (isinstance(steps, int) and steps >= 0):
        raise ValueError(f"steps must be an integer >= 0, got {steps!r}")
    cands, channels, sig, config = _checked(candidates, sigma, config, criterion)
    prior = None
    if prior_fisher is not None:
        p = len(cands[0].free)
        prior = np.asarray(prior_fisher, dtype=np.float64)
        if criterion == "discriminate" or prior.shape != (p, p) or not np.all(np.isfinite(prior)):
            raise ValueError(f"prior_fisher must be a finite ({p}, {p}) matrix (the order of "
                             f"candidate.free) for a Fisher design, got shape {prior.shape} "
                             f"with criterion {criterion!r}")  # fmt: skip
        prior = jnp.asarray(0.5 * (prior + prior.T))
    if config.adjoint != "forward":
        raise ValueError(f"config.adjoint must be 'forward' for a design (forward-mode "
                         f"sensitivities and gradient), got {config.adjoint!r}")  # fmt: skip
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    key = jax.random.PRNGKey(0) if key is None else key
    k = limits.n_knots
    ref = chirp_input(limits)
    rand = np.asarray(jax.random.uniform(key, (max(starts - 1, 0), k), minval=-1.0, maxval=1.0))
    z = np.concatenate([ref[None] / limits.torque_max, rand])[:starts]
    z = np.asarray(jax.vmap(lambda x: project_knots(x * limits.torque_max, limits))(z)) / (
        limits.torque_max)  # fmt: skip
    z = jnp.asarray(z)
    pairs, inseparable, one_way = None, [], []
    if criterion == "discriminate":
        # A pair that no probe run separates (the chirp and the random starts: a chi-square
        # below INSEPARABLE_CHI2) is left out of the criterion, or its min would be all the
        # design looks at: e.g. a friction torque and a rolling moment at one normal load
        # predict every torque profile alike (measured: 5e-4, against 8-10 for the pairs
        # with a Stribeck friction, on the benchmark's smooth-Coulomb case).
        probes = np.stack([discrimination(cands, np.asarray(zi) * limits.torque_max, limits,
                                          sig, config=config) for zi in z])  # fmt: skip
        n = len(cands)
        most = probes.max(axis=0)
        cut = INSEPARABLE_CHI2
        holds = {
            (a, b) for a in range(n) for b in range(n) if a != b and _holds(cands[b], cands[a])
        }
        pairs = tuple((a, b) for a in range(n) for b in range(n)
                      if a != b and (a, b) not in holds and most[a, b] > cut)  # fmt: skip
        inseparable = sorted({tuple(sorted((cands[a].name, cands[b].name)))
                              for a in range(n) for b in range(n)
                              if a != b and max(most[a, b], most[b, a]) <= cut})  # fmt: skip
        # One way only: b refitted reproduces a's runs (b holds a as a special case), so
        # the run is judged by how well a mimics b's.
        one_way = [(cands[b].name, cands[a].name) for a in range(n) for b in range(n)
                   if a != b and ((a, b) in holds or most[a, b] <= cut < most[b, a])
                   and (b, a) in pairs]  # fmt: skip
        if not pairs:
            return _inseparable_result(cands, limits, ref, probes[0], inseparable, criterion,
                                       channels, config, t0)  # fmt: skip
    opt = optax.adam(learning_rate)
    state = opt.init(z)
    best_z, best_v = np.asarray(z), np.full(starts, -np.inf)
    history = []
    for step in range(steps + 1):
        vals, grads = _value_and_grad(z, cands, limits, channels, sig, config, criterion, pairs,
                                      prior)  # fmt: skip
        vals, grads = np.asarray(vals), np.asarray(grads)
        if step == 0:
            ref_v = float(vals[0])  # start 0 is the reference chirp
        better = np.isfinite(vals) & (vals > best_v)
        best_v = np.where(better, vals, best_v)
        best_z = np.where(better[:, None], np.asarray(z), best_z)
        history.append(float(np.max(best_v)))
        if len(history) > steps:
            break
        grads = np.where(np.isfinite(grads), grads, 0.0)  # a failed start stops moving
        upd, state = opt.update(jnp.asarray(-grads), state, z)
        z = optax.apply_updates(z, upd)
        z = jax.vmap(lambda x: project_knots(x * limits.torque_max, limits))(z) / limits.torque_max
    timings["optimise"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    i = int(np.argmax(best_v))
    knots = np.asarray(project_knots(best_z[i] * limits.torque_max, limits))
    knots, factor = _into_state_limits(cands, knots, limits, config)
    status, message = "successful", ""
    if factor < 1.0:  # the value at the knots returned (the optimiser's compiled program)
        vals, _ = _value_and_grad(jnp.asarray(knots / limits.torque_max)[None], cands, limits,
                                  channels, sig, config, criterion, pairs, prior)  # fmt: skip
        best_v[i] = float(np.asarray(vals)[0])
        message = (
            f"the optimum's torque was scaled by {factor:.2f} to keep the speed and "
            "slip limits (the criterion's penalty keeps them only approximately)"
        )
    if inseparable:
        message = (message + "; " if message else "") + _inseparable_text(inseparable, cands)
    if one_way:
        message += (" " if message else "") + "; ".join(
            f"{g} refitted reproduces every run of {sp} (it holds {sp} as a special case): "
            f"the design separates them by how far {sp} is from {g}'s fitted runs"
            for g, sp in one_way)  # fmt: skip
    if not np.isfinite(best_v[i]):
        status, message = "failed", "no start gave a finite criterion (every solve failed?)"
    sep = ref_sep = fish = ref_fish = se = None
    if criterion == "discriminate":
        sep = discrimination(cands, knots, limits, sig, config=config)
        ref_sep = probes[0]  # the chirp was probe 0
    else:
        fish = fisher_information(cands[0], knots, limits, sig, config=config)
        ref_fish = fisher_information(cands[0], ref, limits, sig, config=config)
        F0 = 0.0 if prior is None else np.asarray(prior)
        se = {
            "before": None if prior is None else _relative_se(np.asarray(prior), cands[0]),
            "after": _relative_se(fish + F0, cands[0]),
            "after_reference": _relative_se(ref_fish + F0, cands[0]),
        }
    predicted = _predict_all(cands, knots, limits, channels, config)
    report = _limit_report(knots, limits, predicted)
    ok = all(v <= 1e-9 for v in report.values())
    timings["evaluate"] = time.perf_counter() - t1
    return DesignResult(
        criterion=criterion, knot_times=limits.knot_times(), knots=knots,
        signal=knot_input(knots, limits), value=float(best_v[i]), reference_value=ref_v,
        separation=sep, reference_separation=ref_sep, fisher=fish, reference_fisher=ref_fish,
        predicted=predicted, history=np.asarray(history), start_values=best_v, limits_ok=ok,
        limit_report=report, status=status, message=message,
        candidates=tuple(c.name for c in cands), timings=timings, inseparable=inseparable,
        pairs=[] if pairs is None else [(cands[a].name, cands[b].name) for a, b in pairs],
        relative_standard_errors=se,
    )  # fmt: skip


def _relative_se(F: np.ndarray, c: Candidate) -> dict[str, float | None]:
    """Relative standard errors ``sqrt(diag(F^-1))`` by parameter (``None`` where ``F`` is
    singular: the runs do not pin it)."""
    try:
        cov = np.linalg.inv(F)
    except np.linalg.LinAlgError:
        return dict.fromkeys(c.free)
    d = np.diag(cov)
    return {p: (float(np.sqrt(v)) if v > 0 and np.isfinite(v) else None)
            for p, v in zip(c.free, d, strict=True)}  # fmt: skip


def fisher_from_fit(fit: Any, candidate: Candidate) -> np.ndarray:
    """The relative Fisher information of ``candidate.free`` in the runs a fit used:
    ``J^T J`` of the fit's Jacobian of normalised residuals (:attr:`DynamicsFit.jacobian`)
    on those parameters, each column times the parameter's fitted value (1 where it is 0),
    for :func:`design_input`'s ``prior_fisher``. The fit's parameter paths must be the
    candidate's (``fit_dynamics(candidate.model, ..., params=candidate.free)``)."""
    names = list(fit.element_names)
    missing = [p for p in candidate.free if p not in names]
    if missing:
        raise ValueError(f"the fit did not free {missing} (it freed {names}): fit the "
                         "candidate's free parameters")  # fmt: skip
    J = np.nan_to_num(np.asarray(fit.jacobian))[:, [names.index(p) for p in candidate.free]]
    v = np.asarray([float(np.asarray(fit.values[p])) for p in candidate.free])
    J = J * np.where(v == 0, 1.0, np.abs(v))
    return J.T @ J


def fisher_from_record(record: Mapping[str, Any], candidate: Candidate) -> np.ndarray:
    """:func:`fisher_from_fit` from a fit's JSON record (:meth:`DynamicsFit.to_dict`, as in
    a ``fit_dynamics`` summary's ``members[k]["fit"]``): the inverse of the covariance
    ``diag(se) R diag(se)`` of ``candidate.free``, each row and column times the fitted
    value. A path ``base.X`` of an augmented candidate is the fit's ``X``."""
    vals, ses, corr = record["values"], record["standard_errors"], record["correlation"]
    paths = [p if p in vals or not p.startswith("base.") else p[len("base."):]
             for p in candidate.free]  # fmt: skip
    missing = [p for p in paths if p not in vals]
    if missing:
        raise ValueError(f"the fit record has no {missing} (it fitted {sorted(vals)}): fit the "
                         "candidate's free parameters")  # fmt: skip
    bad = [p for p in paths if ses.get(p) is None or not np.isfinite(ses[p]) or ses[p] <= 0]
    if bad:
        raise ValueError(f"the fit does not determine {bad} (no finite standard error): its "
                         "runs carry no information on them to add")  # fmt: skip
    se = np.asarray([float(ses[p]) for p in paths])
    R = np.asarray([[1.0 if a == b else float(corr[a][b] or 0.0) for b in paths] for a in paths])
    F = np.linalg.inv(se[:, None] * R * se[None, :])
    v = np.asarray([float(vals[p]) for p in paths])
    d = np.where(v == 0, 1.0, np.abs(v))
    return d[:, None] * F * d[None, :]


def _inseparable_text(pairs, cands) -> str:
    names = "; ".join(f"{a} and {b}" for a, b in pairs)
    return (f"no torque profile within the limits separates {names}: they predict every "
            "probe run alike (they differ in what this rig does not vary, e.g. the normal "
            "load)")  # fmt: skip


def _inseparable_result(cands, limits, ref, D, inseparable, criterion, channels, config, t0):
    predicted = _predict_all(cands, ref, limits, channels, config)
    return DesignResult(
        criterion=criterion, knot_times=limits.knot_times(), knots=np.asarray(ref),
        signal=knot_input(ref, limits), value=-math.inf, reference_value=-math.inf,
        separation=D, reference_separation=D, fisher=None, reference_fisher=None,
        predicted=predicted, history=np.zeros(0), start_values=np.zeros(0),
        limits_ok=True, limit_report=_limit_report(ref, limits, predicted),
        status="inseparable", message=_inseparable_text(inseparable, cands),
        candidates=tuple(c.name for c in cands),
        timings={"probe": time.perf_counter() - t0}, inseparable=inseparable,
    )  # fmt: skip


def _holds(general: Candidate, special: Candidate) -> bool:
    """Whether ``general``'s effect holds ``special``'s as a special case."""
    if not general.effect or not special.effect or general.effect not in fx.EFFECTS.names():
        return False
    return special.effect in fx.EFFECTS[general.effect].special_cases


def _into_state_limits(cands, knots, limits: InputLimits, config) -> tuple[np.ndarray, float]:
    """``knots`` scaled towards zero, by the largest factor of 1, 0.95, ..., 0.05 under which
    every candidate keeps the speed and slip limits, and the factor (1 when they hold, or
    when no factor does: the limit report then says by how much). Scaling keeps the torque
    and rate limits and the zero first knot: the result stays feasible for those too."""
    if limits.speed_max is None and limits.slip_max is None:
        return knots, 1.0
    for factor in np.linspace(1.0, 0.05, 20):
        trial = knots * factor
        report = _limit_report(trial, limits, _predict_all(cands, trial, limits, [], config))
        if report.get("speed_over_max_m_s", 0.0) <= 0 and report.get("slip_over_max", 0.0) <= 0:
            return trial, float(factor)
    return knots, 1.0


def _predict_all(cands, knots, limits, channels, config) -> dict[str, dict[str, np.ndarray]]:
    """Each candidate's channels and limited signals under ``knots`` (:func:`predict`)."""
    return {
        c.name: predict(c, knots, limits, [*channels, *_limited_channels(c, limits)], config=config)
        for c in cands
    }


def _limited_channels(c: Candidate, limits: InputLimits) -> tuple[str, ...]:
    """The signals a limit applies to that ``c``'s model has: ``v`` (a state) under
    ``speed_max``, ``slip`` (an output) under ``slip_max``."""
    out = ()
    if limits.speed_max is not None and "v" in c.model.state_names:
        out += ("v",)
    if limits.slip_max is not None and "slip" in c.model.output_names():
        out += ("slip",)
    return out


def _limit_report(knots, limits: InputLimits, predicted) -> dict[str, float]:
    """Excess over each limit (0 where it is met): amplitude N m, rate N m/s, speed m/s,
    slip (1)."""
    rate = np.abs(np.diff(knots)) / limits.knot_spacing
    out = {
        "torque_over_max_N_m": float(max(np.max(np.abs(knots)) - limits.torque_max, 0.0)),
        "rate_over_max_N_m_s": float(max(np.max(rate) - limits.torque_rate_max, 0.0)),
        "first_knot_N_m": float(abs(knots[0])),
    }
    if limits.speed_max is not None:
        v = max(float(np.max(np.abs(p["v"]))) for p in predicted.values() if "v" in p)
        out["speed_over_max_m_s"] = max(v - limits.speed_max, 0.0)
    if limits.slip_max is not None:
        s = max(float(np.max(np.abs(p["slip"]))) for p in predicted.values() if "slip" in p)
        out["slip_over_max"] = max(s - limits.slip_max, 0.0)
    return out


@float64_entry
def check_separation(
    candidates: Sequence[Candidate],
    knots: Float[ArrayLike, " k"],
    limits: InputLimits,
    sigma: Mapping[str, float],
    *,
    config: SolverConfig | None = None,
) -> np.ndarray:
    """The separation by nonlinear refits: ``D[a, b]`` is ``2 x`` the cost of
    :func:`jaxslip.fit_dynamics` of ``b.free`` to ``a``'s noise-free predicted channels
    under the run (the chi-square ``b`` leaves at its best), 0 on the diagonal. Lower than
    :func:`discrimination` where ``b`` mimics ``a`` beyond first order."""
    cands, channels, sig, _ = _checked(candidates, sigma, None, "discriminate")
    ts = limits.sample_times()
    signal = knot_input(np.asarray(knots, np.float64), limits)
    n = len(cands)
    D = np.zeros((n, n))
    for a in range(n):
        data = predict(cands[a], knots, limits, channels, config=config)
        for b in range(n):
            if a == b:
                continue
            model = cands[b].with_input(signal)
            if not cands[b].free:
                pred = predict(cands[b], knots, limits, channels, config=config)
                D[a, b] = sum(float(np.sum(((pred[c] - data[c]) / sig[c]) ** 2)) for c in channels)
                continue
            f = fit_dynamics(model, ts, {c: data[c] for c in channels}, params=list(cands[b].free),
                             sigma=sig, y0=np.asarray(model.default_initial_state()),
                             max_steps=60)  # fmt: skip
            D[a, b] = 2.0 * float(f.cost)
    return D
