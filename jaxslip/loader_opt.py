"""Rides of the backhoe loader and its parametric optimisation.

* :func:`ride_models` builds a batch of :class:`~jaxslip.models.loader.BackhoeLoader` rides
  (speeds x bucket loads x road realisations, each beside its smooth-road twin), stacked for
  one vmapped :func:`jaxslip.simulate_batch`;
* :func:`ride_metrics` reduces the solves to the paper's figures: the fraction of time with
  a wheel off the ground per axle, the mean speed and its loss against the smooth road, and
  the vibration intensity at the seat;
* :func:`optimise_loader` chooses design and operating parameters by gradient (optax) to
  reduce vibration and lift-off averaged over road realisations, and returns a
  :class:`LoaderOptResult` with a status.

**Speed.** A ride "at 20 km/h" sets the total gear ratio with
:func:`~jaxslip.models.loader.gear_ratio_for_speed` and starts at that speed; the speed the
machine then keeps is the drive train's, measured on the smooth road.

**Lift-off.** A wheel counts as off the ground where ``N_i < liftoff_fraction * N_i,static``
(default 1 %: the smoothed normal force is exactly zero only a little beyond contact). Times
before the road has faded in (``x`` of the rear axle below ``start + fade_in``) are left out.
The optimisation uses a smooth stand-in, the mean over time of
``sigmoid((0.05 - N_i / N_i,static) / 0.02)``.
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from ._numerics import safe_div, safe_sqrt
from ._precision import float64_entry
from .models.loader import BackhoeLoader, gear_ratio_for_speed
from .roads import iso8608_road, smooth_road
from .simulation import SolverConfig, simulate_batch, stack_models
from .tuning import make_optimizer

__all__ = [
    "OPT_PARAMETERS",
    "RideBatch",
    "LoaderOptResult",
    "ride_models",
    "ride_metrics",
    "optimise_loader",
    "ride_too_short",
]

OPT_PARAMETERS = {
    "c1": "front tire radial stiffness, N/m",
    "c2": "rear tire radial stiffness, N/m",
    "delta": "tire dissipation coefficient of eq. (14), dimensionless",
    "ballast_mass": "ballast mass, kg",
    "ballast_x": "ballast position along the body x axis, m",
    "speed_kmh": "target speed (sets the gear ratio and the start speed), km/h",
    "alpha": "fuel dose, dimensionless",
}
"""Parameters :func:`optimise_loader` can choose, with their units."""


@dataclasses.dataclass
class RideBatch:
    """A batch of rides: ``models`` stacked along one axis and one row per member in
    ``index`` (``speed_kmh``, ``payload_kg``, ``realisation`` with ``-1`` the smooth road)."""

    models: BackhoeLoader
    index: list[dict[str, Any]]
    fade_end: float  # m: x where the road is fully rough

    def members(self, **match) -> list[int]:
        return [i for i, r in enumerate(self.index) if all(r[k] == v for k, v in match.items())]


def _loader(speed_kmh, payload, road, alpha, params):
    v = speed_kmh / 3.6
    return BackhoeLoader(
        road=road,
        gear_ratio=np.float64(gear_ratio_for_speed(v, alpha, params.get("r2", 0.6701))),
        initial_speed=v,
        alpha=alpha,
        payload_mass=payload,
        **params,
    )


def ride_models(
    speeds_kmh: list[float],
    payloads_kg: list[float],
    road_class: str = "D",
    seeds: list[int] = (0,),
    *,
    alpha: float = 1.0,
    smooth: bool = True,
    num_waves: int = 96,
    fade_in: float = 5.0,
    start: float = 2.0,
    params: dict[str, float] | None = None,
) -> RideBatch:
    """Rides over ISO 8608 roads (one per seed) and, with ``smooth``, the smooth road, for
    every speed (km/h) and bucket load (kg). The road is level up to ``x = start`` (m) and
    fades in over ``fade_in`` (m); the machine starts with its centre at ``x = 0``.
    ``params``: further ``BackhoeLoader`` fields."""
    params = dict(params or {})
    roads = [
        (s, iso8608_road(road_class, s, num_waves=num_waves, fade_in=fade_in, start=start))
        for s in seeds
    ]
    if smooth:
        roads.append((-1, smooth_road(num_waves=num_waves, fade_in=fade_in, start=start)))
    models, index = [], []
    for v, p, (seed, road) in itertools.product(speeds_kmh, payloads_kg, roads):
        models.append(_loader(float(v), float(p), road, alpha, params))
        index.append({"speed_kmh": float(v), "payload_kg": float(p), "realisation": int(seed)})
    start = float(np.asarray(roads[0][1].start))
    return RideBatch(stack_models(models), index, start + fade_in)


@eqx.filter_jit
def _outputs(models, ts, ys):
    return eqx.filter_vmap(lambda m, y: m.evaluate_outputs(ts, y))(models, ys)


@float64_entry
def ride_metrics(
    batch: RideBatch, sol, liftoff_fraction: float = 0.01
) -> tuple[list[dict[str, float]], dict[str, np.ndarray]]:
    """Per member: ``liftoff_rear``, ``liftoff_front`` (fraction of the rough part of the
    ride with a wheel of that axle below ``liftoff_fraction`` of its static load),
    ``mean_speed_kmh``, ``speed_ratio`` (mean speed / the smooth-road twin's),
    ``rms_seat_acc`` (m/s^2), ``rms_pitch_acc`` (rad/s^2), ``min_p_rear``, ``min_p_front``
    (normalised pressures), ``ok``. Also returns the outputs, NumPy arrays ``(B, n)``."""
    out = {k: np.asarray(v) for k, v in _outputs(batch.models, sol.ts[0], sol.ys).items()}
    ys = np.asarray(sol.ys)
    ok = np.asarray(sol.ok)
    x_rear = ys[:, :, 0] - np.asarray(batch.models.L2)[:, None]
    rough = x_rear > batch.fade_end
    rows = []
    for i in range(len(batch.index)):
        w = rough[i] if rough[i].any() else np.ones_like(rough[i])
        rear_off = (out["p2"][i] < liftoff_fraction) | (out["p4"][i] < liftoff_fraction)
        front_off = (out["p1"][i] < liftoff_fraction) | (out["p3"][i] < liftoff_fraction)
        rows.append(
            {
                "ok": bool(ok[i]),
                "liftoff_rear": float(np.mean(rear_off[w])),
                "liftoff_front": float(np.mean(front_off[w])),
                "mean_speed_kmh": float(np.mean(out["forward_speed"][i][w]) * 3.6),
                "rms_seat_acc": float(np.sqrt(np.mean(out["seat_acc_z"][i][w] ** 2))),
                "rms_pitch_acc": float(np.sqrt(np.mean(out["pitch_acc"][i][w] ** 2))),
                "min_p_rear": float(min(out["p2"][i][w].min(), out["p4"][i][w].min())),
                "min_p_front": float(min(out["p1"][i][w].min(), out["p3"][i][w].min())),
            }
        )
    for i, r in enumerate(batch.index):
        twin = batch.members(speed_kmh=r["speed_kmh"], payload_kg=r["payload_kg"], realisation=-1)
        ref = rows[twin[0]]["mean_speed_kmh"] if twin else np.nan
        rows[i]["speed_ratio"] = rows[i]["mean_speed_kmh"] / ref
    return rows, out


# ------------------------------------------------------------------ optimisation


@dataclasses.dataclass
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


def _apply(base: BackhoeLoader, names, values, ref_alpha):
    m = base
    for name, v in zip(names, values, strict=True):
        if name == "ballast_x":
            m = eqx.tree_at(lambda a: a.ballast_position, m, m.ballast_position.at[0].set(v))
        elif name == "speed_kmh":
            speed = v / 3.6
            alpha = m.alpha
            ratio = gear_ratio_for_speed(speed, alpha, m.r2, m.engine)
            m = eqx.tree_at(lambda a: (a.gear_ratio, a.initial_speed), m, (ratio, speed))
        else:
            m = eqx.tree_at(lambda a, n=name: getattr(a, n), m, v)
    return m


def ride_too_short(
    t1: float, speed_kmh: float, start: float, fade_in: float, L2: float = 1.1491
) -> str | None:
    """Why a ride of ``t1`` s at ``speed_kmh`` is too short for the optimisation's
    averages (which run over the rough part: rear axle, at ``x = -L2`` m at the start, past
    ``start + fade_in`` m), or ``None``. At least the last 10 % of the ride must be rough."""
    t_rough = (start + fade_in + L2) / (speed_kmh / 3.6)
    if t_rough <= 0.9 * t1:
        return None
    return (
        f"t1 = {t1:g} s is too short: at {speed_kmh:g} km/h the rear axle reaches the fully "
        f"rough road (x = start + fade_in = {start + fade_in:g} m) only after about "
        f"{t_rough:.3g} s; the objective averages over the rough part, so t1 must be at "
        f"least {t_rough / 0.9:.3g} s (or shorten road.fade_in / road.start)"
    )


def _why_not_finite(seeds, ok, n_rough, loss) -> str:
    ok, n_rough = np.asarray(ok), np.asarray(n_rough)
    if not ok.all():
        bad = [int(seeds[i]) for i in np.flatnonzero(~ok)]
        return f"the solve of the ride on road realisation(s) {bad} failed"
    if (n_rough == 0).any():
        bad = [int(seeds[i]) for i in np.flatnonzero(n_rough == 0)]
        return f"the ride on road realisation(s) {bad} never reached the rough road"
    what = "loss" if not np.isfinite(loss) else "gradient"
    return f"the {what} is not finite although every solve succeeded"


def _as_jax(model):
    return jax.tree.map(lambda x: jnp.asarray(x) if isinstance(x, np.ndarray) else x, model)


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
    callback=None,
) -> LoaderOptResult:
    """Choose loader parameters by gradient to reduce vibration and wheel lift-off.

    The objective, averaged over one ride per road realisation (``seeds``), is
    ``w_acc RMS(a_z,seat) / 1 m/s^2 + w_pitch RMS(pitch acc) / 1 rad/s^2 + w_lift liftoff
    + w_speed / speed_ratio`` with ``liftoff`` the smooth time fraction of the module
    docstring (all four wheels) and ``speed_ratio`` the mean forward speed over the target
    (a productivity term, which matters when the speed itself is optimised). Default
    weights ``{acc: 1, pitch: 1, liftoff: 10, speed: 0}``.

    Each parameter is searched inside its bounds through ``p = lo + (hi - lo) sigmoid(u)``;
    ``optimizer`` (optax, by name, see :func:`jaxslip.tuning.make_optimizer`) steps ``u``.
    ``gradient``: ``"reverse"`` (adjoint through the solver) or ``"forward"`` (``jax.jacfwd``
    with forward-mode solves, cheap for a few parameters: one pass gives the value and
    the gradient). Returns the best evaluated point.

    The averages run over the rough part of the ride only (rear axle past
    ``start + fade_in``, m); a ride too short to get there is refused with a
    ``ValueError`` that says how long it must be.

    ``callback(k, loss, params)`` is called after each evaluation (``params`` by name).
    """
    unknown = sorted(set(bounds) - set(OPT_PARAMETERS))
    if unknown or not bounds:
        raise ValueError(
            f"bounds must name at least one of {sorted(OPT_PARAMETERS)}; unknown: {unknown}"
        )
    for name, (lo, hi) in bounds.items():
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise ValueError(f"bounds[{name!r}] must be finite with lower < upper, got {lo, hi}")
    if gradient not in ("reverse", "forward"):
        raise ValueError(f"gradient must be 'reverse' or 'forward', got {gradient!r}")
    w = {"acc": 1.0, "pitch": 1.0, "liftoff": 10.0, "speed": 0.0, **(weights or {})}
    bad = sorted(set(w) - {"acc", "pitch", "liftoff", "speed"})
    if bad:
        raise ValueError(f"weights: unknown {bad}; allowed: acc, pitch, liftoff, speed")
    config = config or SolverConfig(solver="Rodas5", rtol=1e-5, atol=1e-7, max_steps=50000)
    if gradient == "forward":
        config = dataclasses.replace(config, adjoint="forward")
    names = tuple(bounds)
    lo = jnp.asarray([bounds[n][0] for n in names], dtype=jnp.float64)
    hi = jnp.asarray([bounds[n][1] for n in names], dtype=jnp.float64)
    params = dict(params or {})
    alpha = float(params.pop("alpha", 1.0))
    batch = ride_models(
        [speed_kmh],
        [payload_kg],
        road_class,
        list(seeds),
        smooth=False,
        alpha=alpha,
        fade_in=fade_in,
        start=start,
        num_waves=num_waves,
        params=params,
    )
    # The averages are over the rough part of the ride; a ride that ends before it would
    # average nothing (a 0/0), so refuse it here, with the length it needs. The slowest
    # speed searched decides; 10 % of the saved samples at least.
    slowest = min(speed_kmh, bounds["speed_kmh"][0]) if "speed_kmh" in bounds else speed_kmh
    problem = ride_too_short(t1, slowest, start, fade_in, float(np.asarray(batch.models.L2)[0]))
    if problem:
        raise ValueError(problem)
    base = _as_jax(batch.models)
    target = speed_kmh / 3.6
    ts = jnp.linspace(0.0, t1, n_save)

    def current(m, n):
        if n == "ballast_x":
            return float(np.asarray(m.ballast_position)[0, 0])
        if n == "speed_kmh":
            return speed_kmh
        return float(np.asarray(getattr(m, n))[0])

    p0 = {n: float((initial or {}).get(n, current(batch.models, n))) for n in names}
    for n in names:
        if not (bounds[n][0] < p0[n] < bounds[n][1]):
            raise ValueError(f"initial {n} = {p0[n]} must lie strictly inside bounds {bounds[n]}")

    def evaluate(u):
        p = lo + (hi - lo) * jax.nn.sigmoid(u)
        models = eqx.filter_vmap(lambda m: _apply(m, names, p, None))(base)
        y0 = eqx.filter_vmap(lambda m: m.default_initial_state())(models)
        sol = simulate_batch(models, y0, t1=t1, ts=ts, config=config)
        out = eqx.filter_vmap(lambda m, y: m.evaluate_outputs(ts, y))(models, sol.ys)
        rough = (sol.ys[:, :, 0] - models.L2[:, None]) > batch.fade_end
        n_rough = jnp.sum(rough, axis=1)
        wt = jnp.where(rough, 1.0, 0.0) / jnp.maximum(n_rough, 1)[:, None]

        def tmean(a):
            return jnp.sum(a * wt, axis=1)

        acc = safe_sqrt(tmean(out["seat_acc_z"] ** 2))
        pitch = safe_sqrt(tmean(out["pitch_acc"] ** 2))
        lift = sum(tmean(jax.nn.sigmoid((0.05 - out[f"p{i}"]) / 0.02)) for i in range(1, 5))
        ratio = tmean(out["forward_speed"]) / target
        parts = {
            "rms_seat_acc": jnp.mean(acc),
            "rms_pitch_acc": jnp.mean(pitch),
            "liftoff": jnp.mean(lift),
            "speed_ratio": jnp.mean(ratio),
        }
        loss = (w["acc"] * parts["rms_seat_acc"] + w["pitch"] * parts["rms_pitch_acc"]
                + w["liftoff"] * parts["liftoff"])  # fmt: skip
        if w["speed"]:
            loss = loss + w["speed"] * safe_div(1.0, parts["speed_ratio"], jnp.inf)
        loss = jnp.where(jnp.all(sol.ok), loss, jnp.nan)
        return loss, (parts, p, sol.ok, n_rough)

    if gradient == "reverse":
        vg = eqx.filter_jit(jax.value_and_grad(evaluate, has_aux=True))
    else:
        # One forward-mode pass: the primal value rides along as auxiliary output rather
        # than being solved for a second time.
        def loss_and_aux(u):
            loss, aux = evaluate(u)
            return loss, (loss, aux)

        @eqx.filter_jit
        def vg(u):
            jac, (loss, aux) = jax.jacfwd(loss_and_aux, has_aux=True)(u)
            return (loss, aux), jac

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
