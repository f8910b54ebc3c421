"""Rides of the backhoe loader: a batch of rides over ISO 8608 roads, its solves reduced to
the loader paper's figures, per ride and per speed and load, with a status (see
:mod:`jaxslip.identification.loader_opt`)."""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping, Sequence
from typing import Any

import equinox as eqx
import jax
import numpy as np

from jaxslip._precision import float64_entry
from jaxslip.simulation.integrate import stack_models
from jaxslip.vehicles.loader import BackhoeLoader, gear_ratio_for_speed
from jaxslip.vehicles.roads import iso8608_road, smooth_road

__all__ = [
    "RideBatch",
    "ride_models",
    "ride_metrics",
    "ride_too_short",
    "RIDE_METRICS",
    "SPEED_TABLE",
    "ride_status",
    "speed_table",
    "speed_table_metrics",
]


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


@float64_entry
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


RIDE_METRICS = {
    "liftoff_rear": "time fraction (rough part of the ride) with a rear wheel below 1 % of "
    "its static load, on the save grid",
    "liftoff_front": "the same for the front wheels",
    "mean_speed_kmh": "mean forward speed, km/h",
    "speed_ratio": "mean speed / the smooth-road twin's mean speed",
    "rms_seat_acc": "RMS vertical acceleration at the seat, m/s^2",
    "rms_pitch_acc": "RMS body pitch acceleration, rad/s^2",
    "min_p_rear": "minimum normalised rear-wheel pressure N / N_static",
    "min_p_front": "minimum normalised front-wheel pressure",
}
"""The figures of a row of :func:`ride_metrics` -> what each is, with units."""

SPEED_TABLE = {
    "liftoff_rear": "time fraction with a rear wheel below 1 % of its static load",
    "liftoff_front": "time fraction with a front wheel below 1 % of its static load",
    "speed_loss_pct": "100 (1 - mean speed / smooth-road mean speed), %",
}
"""The figures of a row of :func:`speed_table` -> what each is, with units."""


def ride_status(sol: Any) -> dict[str, Any]:
    """One status for a whole batch of rides (one :func:`jaxslip.simulate_batch`): ``ok``
    (every ride's solve succeeded), ``result`` (``"successful"`` or the first failed ride's diffrax
    result name), ``message`` (each failed ride, its result and diffrax's message) and
    ``stats`` (``num_steps_max``, the most solver steps of a ride, and ``num_rides``).

    Arguments:
        sol: the batch's :class:`~jaxslip.Solution` (of :func:`jaxslip.simulate_batch`).
    """
    names = np.asarray(sol.status_names())
    fails = sol.failures()
    steps = np.asarray(sol.num_steps)
    ok = not fails
    message = "; ".join(f"ride {f['member']}: {f['result']} ({f['message']})" for f in fails)
    return {
        "ok": ok,
        "result": "successful" if ok else str(names[fails[0]["member"]]),
        "message": message,
        "stats": {"num_steps_max": int(steps.max()), "num_rides": int(steps.size)},
    }


def speed_table(batch: RideBatch, rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per target speed and bucket load (sorted), the rough-road rides' figures averaged
    over the road realisations whose solve succeeded: ``speed_kmh`` (km/h), ``payload_kg``
    (kg), ``liftoff_rear``, ``liftoff_front`` (time fractions), ``speed_loss_pct`` (%, of
    the mean speed ratio to the smooth-road twin) and ``realisations`` (how many rides
    were averaged). A speed and load without a successful rough-road ride has no row.

    Arguments:
        batch: the rides (:func:`ride_models`); rows: their :func:`ride_metrics` rows.
    """
    table = []
    keys = sorted({(r["speed_kmh"], r["payload_kg"]) for r in batch.index})
    for v, p in keys:
        idx = [
            i
            for i in batch.members(speed_kmh=v, payload_kg=p)
            if batch.index[i]["realisation"] >= 0 and rows[i]["ok"]
        ]
        if not idx:
            continue
        table.append(
            {
                "speed_kmh": v,
                "payload_kg": p,
                "liftoff_rear": float(np.mean([rows[i]["liftoff_rear"] for i in idx])),
                "liftoff_front": float(np.mean([rows[i]["liftoff_front"] for i in idx])),
                "speed_loss_pct": float(
                    100.0 * (1.0 - np.mean([rows[i]["speed_ratio"] for i in idx]))
                ),
                "realisations": len(idx),
            }
        )
    return table


def speed_table_metrics(
    table: Sequence[Mapping[str, Any]],
) -> tuple[dict[str, float], dict[str, str]]:
    """The rows of a :func:`speed_table` as flat key figures ``{figure}_{speed}kmh_{load}kg``
    (of :data:`SPEED_TABLE`), and what each means."""
    values, defs = {}, {}
    for r in table:
        tag = f"{r['speed_kmh']:g}kmh_{r['payload_kg']:g}kg"
        for k in SPEED_TABLE:
            values[f"{k}_{tag}"] = r[k]
            defs[f"{k}_{tag}"] = f"{SPEED_TABLE[k]}; at {tag}, mean over the road realisations"
    return values, defs
