"""The loader optimisation's objective: vibration, lift-off and speed of rides over road
realisations as a function of the chosen parameters (see
:mod:`jaxslip.identification.loader_opt`)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxslip._numerics import safe_div, safe_sqrt
from jaxslip._precision import float64_entry
from jaxslip.identification.loader_opt._rides import ride_models, ride_too_short
from jaxslip.simulation.integrate import SolverConfig, simulate_batch
from jaxslip.vehicles.loader import BackhoeLoader, gear_ratio_for_speed

__all__ = ["OPT_PARAMETERS", "WEIGHTS", "LoaderObjective", "loader_objective"]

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
