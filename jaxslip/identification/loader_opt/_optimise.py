"""The loader's parametric optimisation by gradient, and its rides before and after (see
:mod:`jaxslip.identification.loader_opt`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxslip._precision import float64_entry
from jaxslip.identification.loader_opt._objective import _why_not_finite, loader_objective
from jaxslip.identification.loader_opt._rides import (
    RIDE_METRICS,
    RideBatch,
    ride_metrics,
    ride_models,
    ride_status,
)
from jaxslip.identification.tuning import make_optimizer
from jaxslip.simulation.integrate import SolverConfig, simulate_batch

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["LoaderOptResult", "optimise_loader", "RideComparison", "compare_rides"]


@dataclasses.dataclass(frozen=True)
class LoaderOptResult:
    """The result of :func:`optimise_loader`.

    Attributes:
        params, initial_params: chosen and initial values by name (see :data:`OPT_PARAMETERS`).
        loss, initial_loss: objective at the best and at the start point.
        parts, initial_parts: its terms (``rms_seat_acc`` m/s^2, ``rms_pitch_acc`` rad/s^2,
            ``liftoff`` smooth time fraction, ``speed_ratio``) averaged over the realisations.
        history: per evaluation: ``loss`` (K,), ``params`` {name: (K,)}, ``grad_norm`` (K,).
        status: ``"converged"`` (projected gradient norm below ``gtol``), ``"max_steps"`` or
            ``"failed"`` (a solve failed or the loss was not finite; see ``message``).
        message: why it stopped.
        best_iteration: index into the history of the returned parameters.
    """

    params: dict[str, float]
    initial_params: dict[str, float]
    loss: float
    initial_loss: float
    parts: dict[str, float]
    initial_parts: dict[str, float]
    history: dict[str, Any]
    status: str
    message: str
    best_iteration: int

    @property
    def success(self) -> bool:
        return self.status in ("converged", "max_steps")

    def summary(self) -> dict[str, Any]:
        """The result as plain data (numbers, strings, lists, dicts), for a JSON file:
        ``status``, ``message``, ``params``, ``initial_params``, ``loss``,
        ``initial_loss``, ``parts``, ``initial_parts``, ``loss_history`` (one loss per
        evaluation) and ``best_iteration``."""
        return {
            "status": self.status,
            "message": self.message,
            "params": self.params,
            "initial_params": self.initial_params,
            "loss": self.loss,
            "initial_loss": self.initial_loss,
            "parts": self.parts,
            "initial_parts": self.initial_parts,
            "loss_history": self.history["loss"].tolist(),
            "best_iteration": self.best_iteration,
        }


def _in_box(lo, hi, u):
    return lo + (hi - lo) * jax.nn.sigmoid(u)


@eqx.filter_jit
def _value_and_grad_reverse(objective, lo, hi, u):
    return jax.value_and_grad(lambda uu: objective(_in_box(lo, hi, uu)), has_aux=True)(u)


@eqx.filter_jit
def _value_and_grad_forward(objective, lo, hi, u):
    # One forward-mode pass: the primal value rides along as auxiliary output rather than
    # being solved for a second time. (Solving it twice in one program, as before, put two
    # independent solver loops in one XLA program; runs of that stopped making progress.)
    def loss_and_aux(uu):
        loss, aux = objective(_in_box(lo, hi, uu))
        return loss, (loss, aux)

    jac, (loss, aux) = jax.jacfwd(loss_and_aux, has_aux=True)(u)
    return (loss, aux), jac


@float64_entry
def optimise_loader(
    bounds: dict[str, tuple[float, float]],
    *,
    initial: dict[str, float] | None = None,
    speed_kmh: float = 20.0,
    payload_kg: float = 0.0,
    road_class: str = "D",
    seeds: list[int] = (0, 1),
    t1: float = 6.0,
    n_save: int = 301,
    weights: dict[str, float] | None = None,
    optimizer: str = "adam",
    learning_rate: float = 0.1,
    steps: int = 10,
    gtol: float = 1e-6,
    config: SolverConfig | None = None,
    params: dict[str, float] | None = None,
    fade_in: float = 2.0,
    start: float = 2.0,
    num_waves: int = 96,
    gradient: str = "reverse",
    callback: Callable[[int, float, dict[str, float]], None] | None = None,
) -> LoaderOptResult:
    """Choose loader parameters by gradient to reduce vibration and wheel lift-off.

    The objective (:class:`LoaderObjective`), averaged over one ride per road realisation
    (``seeds``), is ``w_acc RMS(a_z,seat) / 1 m/s^2 + w_pitch RMS(pitch acc) / 1 rad/s^2 +
    w_lift liftoff + w_speed / speed_ratio`` with ``liftoff`` the smooth time fraction of
    the module docstring (all four wheels) and ``speed_ratio`` the mean forward speed over
    the target (a productivity term, which matters when the speed itself is optimised).
    Default weights ``{acc: 1, pitch: 1, liftoff: 10, speed: 0}``.

    Each parameter is searched inside its bounds through ``p = lo + (hi - lo) sigmoid(u)``;
    ``optimizer`` (optax, by name, see :func:`jaxslip.identification.tuning.make_optimizer`) steps
    ``u``. ``gradient``: ``"reverse"`` (reverse mode through the solver; a ``config`` whose
    adjoint is ``"forward"`` is switched to ``"recursive_checkpoint"``) or ``"forward"``
    (``jax.jacfwd`` with forward-mode solves, cheap for a few parameters: one pass gives
    the value and the gradient). Returns the best evaluated point.

    The averages run over the rough part of the ride only (rear axle past
    ``start + fade_in``, m); a ride too short to get there is refused with a
    ``ValueError`` that says how long it must be.

    ``callback(k, loss, params)`` is called after each evaluation (``params`` by name).
    """
    for name, (lo, hi) in bounds.items():
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise ValueError(f"bounds[{name!r}] must be finite with lower < upper, got {lo, hi}")
    if gradient not in ("reverse", "forward"):
        raise ValueError(f"gradient must be 'reverse' or 'forward', got {gradient!r}")
    # Lockstep (no group_size): its few rides of one speed step alike, and reverse mode
    # through grouped solves is slower (a gradient 41.6 s against 28.1 s, two class-D
    # rides, experiments/bench_loader_opt.py).
    config = config or SolverConfig(solver="Rodas5", rtol=1e-5, atol=1e-7, max_steps=50000)
    if gradient == "forward":
        config = dataclasses.replace(config, adjoint="forward")
    elif config.adjoint == "forward":
        config = dataclasses.replace(config, adjoint="recursive_checkpoint")
    names = tuple(bounds)
    objective = loader_objective(
        names,
        speed_kmh=speed_kmh,
        payload_kg=payload_kg,
        road_class=road_class,
        seeds=seeds,
        t1=t1,
        n_save=n_save,
        weights=weights,
        config=config,
        params=params,
        fade_in=fade_in,
        start=start,
        num_waves=num_waves,
        slowest_kmh=bounds["speed_kmh"][0] if "speed_kmh" in bounds else None,
    )
    lo = jnp.asarray([bounds[n][0] for n in names], dtype=jnp.float64)
    hi = jnp.asarray([bounds[n][1] for n in names], dtype=jnp.float64)
    here = objective.current()
    p0 = {n: float((initial or {}).get(n, here[n])) for n in names}
    for n in names:
        if not (bounds[n][0] < p0[n] < bounds[n][1]):
            raise ValueError(f"initial {n} = {p0[n]} must lie strictly inside bounds {bounds[n]}")
    step = _value_and_grad_reverse if gradient == "reverse" else _value_and_grad_forward

    def vg(u):
        return step(objective, lo, hi, u)

    pn = np.asarray([p0[n] for n in names])
    u = jnp.asarray(np.log((pn - np.asarray(lo)) / (np.asarray(hi) - pn)))
    opt = make_optimizer(optimizer)
    state = opt.init(u)
    state.hyperparams["learning_rate"] = jnp.asarray(learning_rate)
    hist = {"loss": [], "params": {n: [] for n in names}, "grad_norm": [], "parts": []}
    status, message = "max_steps", f"ran {steps} evaluations"
    for k in range(steps):
        (loss, (parts, p, ok, n_rough)), g = vg(u)
        loss = float(loss)
        gn = float(jnp.linalg.norm(g))
        hist["loss"].append(loss)
        hist["grad_norm"].append(gn)
        hist["parts"].append({kk: float(vv) for kk, vv in parts.items()})
        for i, n in enumerate(names):
            hist["params"][n].append(float(p[i]))
        if callback is not None:
            callback(k, loss, {n: float(p[i]) for i, n in enumerate(names)})
        if not np.isfinite(loss) or not np.all(np.isfinite(np.asarray(g))):
            status = "failed"
            message = f"evaluation {k + 1}: " + _why_not_finite(seeds, ok, n_rough, loss)
            break
        if gn < gtol:
            status, message = "converged", f"gradient norm {gn:.3g} < gtol at evaluation {k + 1}"
            break
        updates, state = opt.update(g, state, u)
        u = optax.apply_updates(u, updates)
    losses = np.asarray(hist["loss"], dtype=float)
    finite = np.isfinite(losses)
    best = int(np.nanargmin(np.where(finite, losses, np.inf))) if finite.any() else 0
    return LoaderOptResult(
        params={n: hist["params"][n][best] for n in names},
        initial_params=dict(p0),
        loss=float(losses[best]),
        initial_loss=float(losses[0]),
        parts=hist["parts"][best],
        initial_parts=hist["parts"][0],
        history={
            "loss": losses,
            "params": {n: np.asarray(v) for n, v in hist["params"].items()},
            "grad_norm": np.asarray(hist["grad_norm"]),
            "parts": hist["parts"],
        },
        status=status if finite[best] else "failed",
        message=message,
        best_iteration=best,
    )


# ------------------------------------------------------------------ before and after

_COMPARED = ("p1", "p2", "p3", "p4", "seat_acc_z", "pitch_acc", "forward_speed")


@dataclasses.dataclass(frozen=True)
class RideComparison:
    """The rides at an optimisation's initial and chosen parameters (:func:`compare_rides`).

    Attributes:
        result: the optimisation.
        batches: ``{"before": RideBatch, "after": RideBatch}``, one ride per road
            realisation each.
        rows: ``{"before": [...], "after": [...]}``, the rides' :func:`ride_metrics` rows.
        rides_status: :func:`ride_status` of the rides after.
        dataset: dims ``(ride, time)``: ``p1..p4`` (normalised pressures), ``seat_acc_z``
            (m/s^2), ``pitch_acc`` (rad/s^2) and ``forward_speed`` (m/s), each as
            ``{name}_before`` and ``{name}_after``, units as attributes, a ``status`` per
            ride after (diffrax's result code) and the ``realisation`` coordinate.
    """

    result: LoaderOptResult
    batches: dict[str, RideBatch]
    rows: dict[str, list[dict[str, Any]]]
    rides_status: dict[str, Any]
    dataset: xr.Dataset

    @property
    def status(self) -> dict[str, Any]:
        """``ok``, ``result``, ``message`` and ``stats`` (as :func:`ride_status`'s): ok if
        the optimisation succeeded and every ride after did; the optimisation's status and
        message unless a ride after failed, then the ride's."""
        rides = self.rides_status
        return {
            "ok": self.result.success and rides["ok"],
            "result": self.result.status if rides["ok"] else rides["result"],
            "message": self.result.message if rides["ok"] else rides["message"],
            "stats": rides["stats"],
        }

    def metrics(self) -> tuple[dict[str, float], dict[str, str]]:
        """The :data:`RIDE_METRICS` (but ``speed_ratio``: these rides have no smooth-road
        twin) before and after, ``{figure}_before`` and ``{figure}_after``, each the mean
        over the road realisations, and what each means."""
        keys = [k for k in RIDE_METRICS if k != "speed_ratio"]
        values = {
            f"{k}_{w}": float(np.mean([r[k] for r in self.rows[w]]))
            for w in ("before", "after")
            for k in keys
        }
        defs = {
            f"{k}_{w}": f"{RIDE_METRICS[k]} ({w} the optimisation, mean over the realisations)"
            for k in keys
            for w in ("before", "after")
        }
        return values, defs


@float64_entry
def compare_rides(
    result: LoaderOptResult,
    *,
    speed_kmh: float = 20.0,
    payload_kg: float = 0.0,
    road_class: str = "D",
    seeds: list[int] = (0, 1),
    t1: float = 6.0,
    n_save: int = 301,
    config: SolverConfig | None = None,
    params: dict[str, float] | None = None,
    fade_in: float = 2.0,
    start: float = 2.0,
    num_waves: int = 96,
) -> RideComparison:
    """Ride the machine at ``result``'s initial and chosen parameters (forward solves, one
    ride per road realisation, no smooth-road twin), for figures and a dataset.

    The arguments are those ``result`` was optimised with (:func:`optimise_loader`'s: the
    operating point, the roads, ``t1`` s, ``n_save`` saves, ``params`` the further
    :class:`~jaxslip.vehicles.loader.BackhoeLoader` fields and ``alpha``); a chosen
    ``speed_kmh`` replaces the operating point's, a chosen ``ballast_x`` (m) the ballast's
    body-frame x. ``config``: the solve (default Rodas5, rtol 1e-5, atol 1e-7).
    """
    import xarray as xr

    config = config or SolverConfig(
        solver="Rodas5", rtol=1e-5, atol=1e-7, max_steps=50000, group_size=1
    )
    batches, sols, rows, outs = {}, {}, {}, {}
    for label, chosen in (("before", result.initial_params), ("after", result.params)):
        fields = dict(params or {})
        for k, v in chosen.items():
            if k == "ballast_x":
                fields["ballast_position"] = (v, 0.0, 0.0)
            elif k != "speed_kmh":
                fields[k] = v
        alpha = fields.pop("alpha", 1.0)
        batch = ride_models(
            [chosen.get("speed_kmh", speed_kmh)], [payload_kg], road_class, seeds, alpha=alpha,
            smooth=False, num_waves=num_waves, fade_in=fade_in, start=start, params=fields,
        )  # fmt: skip
        sol = simulate_batch(batch.models, t1=t1, n_save=n_save, config=config)
        batches[label], sols[label] = batch, sol
        rows[label], outs[label] = ride_metrics(batch, sol)
    parts = []
    for label in ("before", "after"):
        d = batches[label].to_xarray(sols[label], {k: outs[label][k] for k in _COMPARED})
        # The speed may be a chosen parameter: the two rides' speed coordinates differ.
        d = d[list(_COMPARED)].drop_vars(["speed_kmh", "payload_kg"])
        parts.append(d.rename({k: f"{k}_{label}" for k in _COMPARED}))
    after = batches["after"].to_xarray(sols["after"])[["status"]]
    ds = xr.merge(
        [*parts, after.drop_vars(["speed_kmh", "payload_kg"])], compat="no_conflicts", join="exact"
    )
    return RideComparison(result, batches, rows, ride_status(sols["after"]), ds)
