"""Rides of the backhoe loader and its parametric optimisation.

* :func:`ride_models` builds a batch of :class:`~jaxslip.vehicles.loader.BackhoeLoader` rides
  (speeds x bucket loads x road realisations, each beside its smooth-road twin), stacked for
  one vmapped :func:`jaxslip.simulate_batch`;
* :func:`ride_metrics` reduces the solves to the paper's figures: the fraction of time with
  a wheel off the ground per axle, the mean speed and its loss against the smooth road, and
  the vibration intensity at the seat;
* :func:`optimise_loader` chooses design and operating parameters by gradient (optax) to
  reduce vibration and lift-off averaged over road realisations, and returns a
  :class:`LoaderOptResult` with a status.

**Speed.** A ride "at 20 km/h" sets the total gear ratio with
:func:`~jaxslip.vehicles.loader.gear_ratio_for_speed` and starts at that speed; the speed the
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
from jaxtyping import Array, Float

from jaxslip._numerics import safe_div, safe_sqrt
from jaxslip._precision import float64_entry
from jaxslip.identification.tuning import make_optimizer
from jaxslip.simulation.integrate import SolverConfig, simulate_batch, stack_models
from jaxslip.vehicles.loader import BackhoeLoader, gear_ratio_for_speed
from jaxslip.vehicles.roads import iso8608_road, smooth_road

__all__ = [
    "OPT_PARAMETERS",
    "RideBatch",
    "LoaderOptResult",
    "ride_models",
    "ride_metrics",
    "optimise_loader",
    "loader_objective",
    "LoaderObjective",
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

    def to_xarray(self, sol, outputs: dict[str, Any] | None = None):
        """The rides' states and ``outputs`` (e.g. the second value of
        :func:`ride_metrics`), dims ``(ride, time)``, units as attributes, a ``status`` per
        ride (diffrax's result code, 0: successful) and the rides' ``speed_kmh``,
        ``payload_kg`` and ``realisation`` (-1: the smooth road) as coordinates."""
        import xarray as xr

        model = type(self.models)  # the classes' units; outputs' units from one member
        one = jax.tree.map(lambda x: x[0] if eqx.is_array(x) else x, self.models)
        units = dict(zip(model.state_names, model.state_units, strict=True))
        units |= one.output_units()
        ys = np.asarray(sol.ys)
        data = {n: (("ride", "time"), ys[..., i], {"units": units[n]})
                for i, n in enumerate(model.state_names)}  # fmt: skip
        for k, v in (outputs or {}).items():
            data[k] = (("ride", "time"), np.asarray(v), {"units": units.get(k, "")})
        data["status"] = (
            ("ride",),
            np.asarray(sol.result_codes()).astype(np.int16),
            {"long_name": "diffrax result code (0: successful)"},
        )
        coords = {
            "ride": np.arange(len(self.index)),
            "time": ("time", np.asarray(sol.ts[0]), {"units": "s"}),
            "speed_kmh": ("ride", np.asarray([r["speed_kmh"] for r in self.index]),
                          {"units": "km/h"}),
            "payload_kg": ("ride", np.asarray([r["payload_kg"] for r in self.index]),
                           {"units": "kg"}),
            "realisation": ("ride", np.asarray([r["realisation"] for r in self.index])),
        }  # fmt: skip
        return xr.Dataset(data, coords=coords)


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
    ride with a wheel of that axle below ``liftoff_fraction`` of its static load; a ride
    with no saved sample on the rough road is reduced over all its samples, and its row
    says ``rough_samples: 0``: see :func:`ride_too_short`),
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
                "rough_samples": int(rough[i].sum()),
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


def _apply(base: BackhoeLoader, names, values):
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
    """Why a ride of ``t1`` s at ``speed_kmh`` is too short for its figures and the
    optimisation's objective (both reduced over the rough part: rear axle, at ``x = -L2`` m
    at the start, past ``start + fade_in`` m), or ``None``. At least the last 10 % of the
    ride must be rough."""
    t_rough = (start + fade_in + L2) / (speed_kmh / 3.6)
    if t_rough <= 0.9 * t1:
        return None
    return (
        f"t1 = {t1:g} s is too short: at {speed_kmh:g} km/h the rear axle reaches the fully "
        f"rough road (x = start + fade_in = {start + fade_in:g} m) only after about "
        f"{t_rough:.3g} s; lift-off, vibration and the objective are reduced over the rough "
        f"part, so t1 must be at "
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


class LoaderObjective(eqx.Module):
    """The optimisation's objective as a function of the chosen parameters (a pytree, so
    a second objective of the same shape reuses the compiled program).

    ``objective(p)`` with ``p`` the values of ``names`` (units of :data:`OPT_PARAMETERS`),
    shape ``(len(names),)``, returns ``(loss, aux)``: ``loss`` is ``w_acc RMS(a_z,seat) /
    (1 m/s^2) + w_pitch RMS(pitch acc) / (1 rad/s^2) + w_lift liftoff + w_speed /
    speed_ratio``, averaged over the rides (one per road realisation) and ``nan`` where a
    solve failed; ``aux = (parts, p, ok, n_rough)``: the four terms (see
    :class:`LoaderOptResult`), the parameters, per ride whether its solve succeeded and
    how many saved samples lie on the rough road. Build with :func:`loader_objective`.
    """

    models: BackhoeLoader  # stacked: one per road realisation
    ts: Float[Array, " n"]  # save times, s
    fade_end: Float[Array, ""]  # m: x where the road is fully rough
    target_speed: Float[Array, ""]  # m/s
    weights: Float[Array, " 4"]  # acc, pitch, liftoff, speed
    names: tuple[str, ...] = eqx.field(static=True)
    config: SolverConfig = eqx.field(static=True)

    def __call__(self, p: Float[Array, " k"]):
        models = eqx.filter_vmap(lambda m: _apply(m, self.names, p))(self.models)
        y0 = eqx.filter_vmap(lambda m: m.default_initial_state())(models)
        sol = simulate_batch(models, y0, t1=self.ts[-1], ts=self.ts, config=self.config)
        out = eqx.filter_vmap(lambda m, y: m.evaluate_outputs(self.ts, y))(models, sol.ys)
        # Lift-off and vibration count on the rough part only: the level run-up would
        # dilute them by an amount that depends on the ride's length.
        rough = (sol.ys[:, :, 0] - models.L2[:, None]) > self.fade_end
        n_rough = jnp.sum(rough, axis=1)
        wt = jnp.where(rough, 1.0, 0.0) / jnp.maximum(n_rough, 1)[:, None]

        def tmean(a):
            return jnp.sum(a * wt, axis=1)

        acc = safe_sqrt(tmean(out["seat_acc_z"] ** 2))
        pitch = safe_sqrt(tmean(out["pitch_acc"] ** 2))
        lift = sum(tmean(jax.nn.sigmoid((0.05 - out[f"p{i}"]) / 0.02)) for i in range(1, 5))
        ratio = tmean(out["forward_speed"]) / self.target_speed
        parts = {
            "rms_seat_acc": jnp.mean(acc),
            "rms_pitch_acc": jnp.mean(pitch),
            "liftoff": jnp.mean(lift),
            "speed_ratio": jnp.mean(ratio),
        }
        w = self.weights
        loss = (
            w[0] * parts["rms_seat_acc"] + w[1] * parts["rms_pitch_acc"] + w[2] * parts["liftoff"]
        )
        # safe_div: a zero weight gives exactly 0 (not 0 * inf) should the ratio be 0.
        loss = loss + w[3] * safe_div(1.0, parts["speed_ratio"], 1.0)
        loss = jnp.where(jnp.all(sol.ok), loss, jnp.nan)
        return loss, (parts, p, sol.ok, n_rough)

    def current(self) -> dict[str, float]:
        """The values of ``names`` in the machine as built (the first ride's)."""
        m = self.models
        values = {}
        for n in self.names:
            if n == "ballast_x":
                values[n] = float(np.asarray(m.ballast_position)[0, 0])
            elif n == "speed_kmh":
                values[n] = float(np.asarray(m.initial_speed)[0]) * 3.6
            else:
                values[n] = float(np.asarray(getattr(m, n))[0])
        return values


WEIGHTS = ("acc", "pitch", "liftoff", "speed")


@float64_entry
def loader_objective(
    names: tuple[str, ...] | list[str],
    *,
    speed_kmh: float = 20.0,
    payload_kg: float = 0.0,
    road_class: str = "D",
    seeds: list[int] = (0, 1),
    t1: float = 6.0,
    n_save: int = 301,
    weights: dict[str, float] | None = None,
    config: SolverConfig | None = None,
    params: dict[str, float] | None = None,
    fade_in: float = 2.0,
    start: float = 2.0,
    num_waves: int = 96,
    slowest_kmh: float | None = None,
) -> LoaderObjective:
    """The :class:`LoaderObjective` of :func:`optimise_loader` (same arguments; default
    weights ``{acc: 1, pitch: 1, liftoff: 10, speed: 0}``). ``slowest_kmh``: the lowest
    speed the search will try (default ``speed_kmh``), for the ride-length check."""
    names = tuple(names)
    unknown = sorted(set(names) - set(OPT_PARAMETERS))
    if unknown or not names:
        raise ValueError(
            f"parameters: name at least one of {sorted(OPT_PARAMETERS)}; unknown: {unknown}"
        )
    w = {"acc": 1.0, "pitch": 1.0, "liftoff": 10.0, "speed": 0.0, **(weights or {})}
    bad = sorted(set(w) - set(WEIGHTS))
    if bad:
        raise ValueError(f"weights: unknown {bad}; allowed: {', '.join(WEIGHTS)}")
    neg = [k for k, v in w.items() if not (np.isfinite(v) and v >= 0)]
    if neg:
        raise ValueError(f"weights {neg} must be finite and >= 0, got {[w[k] for k in neg]}")
    config = config or SolverConfig(solver="Rodas5", rtol=1e-5, atol=1e-7, max_steps=50000)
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
    # average nothing (a 0/0), so refuse it here, with the length it needs.
    slowest = speed_kmh if slowest_kmh is None else min(speed_kmh, slowest_kmh)
    problem = ride_too_short(t1, slowest, start, fade_in, float(np.asarray(batch.models.L2)[0]))
    if problem:
        raise ValueError(problem)
    return LoaderObjective(
        models=_as_jax(batch.models),
        ts=jnp.linspace(0.0, t1, n_save),
        fade_end=jnp.asarray(batch.fade_end),
        target_speed=jnp.asarray(speed_kmh / 3.6),
        weights=jnp.asarray([w[k] for k in WEIGHTS], dtype=jnp.float64),
        names=names,
        config=config,
    )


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
    callback=None,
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
