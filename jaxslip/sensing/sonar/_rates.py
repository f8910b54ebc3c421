"""Error rates of conventional firing and EERUF against the firing rate: the Monte-Carlo
sweep over periods (common random numbers for both schedules), its pooled rates with
standard errors, its dataset, table and key figures (see :mod:`jaxslip.sensing.sonar`)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import equinox as eqx
import jax
import numpy as np
from jaxtyping import ArrayLike, Float, PRNGKeyArray

from jaxslip._precision import float64_entry
from jaxslip.sensing.sonar._firing import NoiseModel, lookback_periods
from jaxslip.sensing.sonar._geometry import SonarRing
from jaxslip.sensing.sonar._montecarlo import RoomSpec, TrialStats, monte_carlo
from jaxslip.sensing.sonar._schedules import (
    ConventionalSchedule,
    EERUFSchedule,
    default_waits,
)

if TYPE_CHECKING:
    import xarray as xr

__all__ = [
    "SCHEDULES",
    "RATE_QUANTITIES",
    "RateSweep",
    "rate_sweep",
    "pooled_rate_sweep",
    "rate_table",
    "rate_metrics",
]

SCHEDULES = ("conventional", "eeruf")
"""The schedules a :class:`RateSweep` compares, in the order of its ``schedule`` axis."""

RATE_QUANTITIES = {
    "error_rate": ("errors", "firings", "erroneous readings passed on (T_err accepted) per firing"),
    "raw_error_rate": ("errors_raw", "firings", "erroneous readings produced per firing"),
    "missed_rate": (
        "missed",
        "obstacle_firings",
        "fraction of obstacle firings (own echo inside the window) without a correct accepted "
        "reading",
    ),
    "accepted_rate": ("accepted", "firings", "readings accepted per firing"),
    "crosstalk_rate": ("crosstalk", "firings", "erroneous readings by crosstalk per firing"),
    "poisson_rate": ("poisson", "firings", "erroneous readings by Poisson noise per firing"),
    "foreign_rate": ("foreign", "firings", "erroneous readings by the foreign robot per firing"),
}
"""Pooled ratio name -> (numerator, denominator, meaning) of :meth:`RateSweep.rate`; every
ratio is dimensionless."""

_monte_carlo_jit = eqx.filter_jit(monte_carlo)  # module level: one compile per shape


@dataclasses.dataclass(frozen=True)
class RateSweep:
    """Per-trial statistics of :func:`rate_sweep` (NumPy, shape ``(n_rates, n_trials)``
    per field of :class:`TrialStats`), by schedule name.

    Attributes:
        T_p: periods, s, shape ``(n_rates,)``.
        stats: ``{"conventional": TrialStats, "eeruf": TrialStats}``, NumPy leaves.
        seed: the PRNG seed of each trial, shape ``(n_trials,)`` (set by
            :func:`pooled_rate_sweep`; ``None``: one key, no seeds).
    """

    T_p: np.ndarray
    stats: dict[str, TrialStats]
    seed: np.ndarray | None = None

    def rate(self, schedule: str, num: str, den: str = "firings") -> tuple[np.ndarray, np.ndarray]:
        """Pooled ratio ``sum(num) / sum(den)`` per firing rate and its standard error
        (the trials are the independent units: readings of one scene are correlated, so
        the error is the ratio estimator's cluster SE, not a binomial over readings)."""
        s = self.stats[schedule]
        n, d = np.asarray(getattr(s, num)), np.asarray(getattr(s, den))
        D = d.sum(axis=1)
        p = n.sum(axis=1) / np.maximum(D, 1)
        k = n.shape[1]
        resid = n - p[:, None] * d
        se = np.sqrt(k / max(k - 1, 1) * np.sum(resid**2, axis=1)) / np.maximum(D, 1)
        return p, se

    def rates(self) -> dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]:
        """Every ratio of :data:`RATE_QUANTITIES` for every schedule: ``{schedule:
        {quantity: (rate, standard error)}}``, dimensionless, shape ``(n_rates,)`` each."""
        return {
            s: {q: self.rate(s, num, den) for q, (num, den, _) in RATE_QUANTITIES.items()}
            for s in self.stats
        }

    @property
    def ok(self) -> bool:
        """Whether the sweep fired (``firings > 0`` in total) and every count is finite:
        the Monte Carlo solves no ODE and has no other status."""
        names = [f.name for f in dataclasses.fields(TrialStats)]
        counts = np.concatenate(
            [np.asarray(getattr(st, f)).ravel() for st in self.stats.values() for f in names]
        )
        firings = sum(float(np.sum(np.asarray(st.firings))) for st in self.stats.values())
        return bool(np.all(np.isfinite(counts)) and firings > 0)

    @property
    def status(self) -> str:
        """``"successful"`` or ``"no_firings_or_non_finite_counts"`` (see :attr:`ok`)."""
        return "successful" if self.ok else "no_firings_or_non_finite_counts"

    def to_xarray(self) -> xr.Dataset:
        """The per-trial counts and the pooled rates with their standard errors.

        Returns:
            Each :class:`TrialStats` count (dims ``(schedule, rate, trial)``), each ratio of
            :data:`RATE_QUANTITIES` and its ``_se`` (``(schedule, rate)``), all
            dimensionless (units ``"1"``), and ``status`` (dim ``member`` of length 1: 0 if
            :attr:`ok`, else 1). Coordinates: ``T_p`` (s) and ``firing_rate`` (Hz) along
            ``rate``, ``seed`` along ``trial`` (if :attr:`seed` is set).
        """
        import xarray as xr

        schedules = tuple(self.stats)
        rates = self.rates()
        data: dict[str, Any] = {}
        for f in (f.name for f in dataclasses.fields(TrialStats)):
            data[f] = (
                ("schedule", "rate", "trial"),
                np.stack([np.asarray(getattr(self.stats[s], f)) for s in schedules]),
                {"units": "1", "long_name": f"count per trial: {f}"},
            )
        for q, (_, _, meaning) in RATE_QUANTITIES.items():
            data[q] = (
                ("schedule", "rate"),
                np.stack([rates[s][q][0] for s in schedules]),
                {"units": "1", "long_name": meaning},
            )
            data[f"{q}_se"] = (
                ("schedule", "rate"),
                np.stack([rates[s][q][1] for s in schedules]),
                {"units": "1", "long_name": f"standard error of {q} (trials as clusters)"},
            )
        data["status"] = (
            ("member",),
            np.asarray([0 if self.ok else 1], dtype=np.int16),
            {"long_name": "0: every trial fired and its counts are finite; 1: not"},
        )
        T_p = np.asarray(self.T_p)
        n_trials = np.asarray(self.stats[schedules[0]].firings).shape[1]
        coords: dict[str, Any] = {
            "member": ("member", np.arange(1)),
            "schedule": ("schedule", np.asarray(schedules)),
            "rate": ("rate", np.arange(T_p.size)),
            "trial": ("trial", np.arange(n_trials)),
            "T_p": ("rate", T_p, {"units": "s", "long_name": "period T_p"}),
            "firing_rate": ("rate", 1.0 / T_p, {"units": "Hz", "long_name": "1 / T_p"}),
        }
        if self.seed is not None:
            coords["seed"] = ("trial", np.asarray(self.seed))
        return xr.Dataset(data, coords=coords)


@float64_entry
def rate_sweep(
    key: PRNGKeyArray,
    ring: SonarRing,
    noise: NoiseModel,
    T_p: Float[ArrayLike, " R"],
    n_trials: int,
    n_periods: int,
    T_delta: float = 1e-3,
    stride: int = 7,
    room: RoomSpec = RoomSpec(),  # noqa: B008 (a frozen dataclass: immutable)
    waits: tuple[Any, Any] | None = None,
) -> RateSweep:
    """Monte-Carlo error statistics of conventional firing and EERUF against ``T_p``.

    Both schedules see the same scenes and noise draws (common random numbers) at every
    period. One compile: the schedules are traced arguments and the crosstalk look-back
    is sized for the shortest period. ``waits``: EERUF's ``(T_wait_a, T_wait_b)``, s, shape
    ``(N,)`` each (default :func:`default_waits`). Raises ``ValueError`` if a period is
    shorter than ``T_wind`` plus EERUF's largest alternation (a sensor would fire while
    listening).
    """
    T_p = np.asarray(T_p, dtype=float)
    wa, wb = default_waits(ring.n_sensors, T_delta) if waits is None else waits
    max_wait = float(np.max(np.abs(wb - wa)))
    need = float(ring.T_wind) + max_wait
    if np.any(T_p < need):
        raise ValueError(
            f"T_p must be >= T_wind + max |T_wait_b - T_wait_a| = {need:.4g} s so that no "
            f"sensor fires while it listens, got min {T_p.min():.4g} s"
        )
    K = lookback_periods(ring, float(T_p.min()), max_wait)

    def run(k, schedule):
        return _monte_carlo_jit(k, ring, schedule, noise, n_trials, n_periods, K, room)

    keys = jax.random.split(key, len(T_p))
    out: dict[str, list] = {"conventional": [], "eeruf": []}
    for k, tp in zip(keys, T_p, strict=True):
        conv = ConventionalSchedule(T_p=tp, stride=stride)
        eeruf = EERUFSchedule(T_p=tp, T_wait_a=wa, T_wait_b=wb, T_delta=T_delta, stride=stride)
        out["conventional"].append(run(k, conv))
        out["eeruf"].append(run(k, eeruf))
    stats = {
        name: jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *vals)
        for name, vals in out.items()
    }
    return RateSweep(T_p=T_p, stats=stats)


@float64_entry
def pooled_rate_sweep(
    seeds: Sequence[int],
    ring: SonarRing,
    noise: NoiseModel,
    T_p: Float[ArrayLike, " R"],
    n_trials: int,
    n_periods: int,
    T_delta: float = 1e-3,
    stride: int = 7,
    room: RoomSpec = RoomSpec(),  # noqa: B008 (a frozen dataclass: immutable)
    waits: tuple[Any, Any] | None = None,
    progress: Callable[[Iterable[int]], Iterable[int]] | None = None,
) -> RateSweep:
    """:func:`rate_sweep` once per seed (``jax.random.key(seed)``), the trials of all seeds
    pooled: ``len(seeds) * n_trials`` trials per period, :attr:`RateSweep.seed` naming each
    trial's seed. The arguments as :func:`rate_sweep`'s; ``progress`` wraps the seeds as
    they are run (e.g. a progress bar; it must yield them in order)."""
    seeds = [int(s) for s in seeds]
    it = seeds if progress is None else progress(seeds)
    sweeps = [
        rate_sweep(
            jax.random.key(seed),
            ring,
            noise,
            T_p,
            n_trials,
            n_periods,
            T_delta=T_delta,
            stride=stride,
            room=room,
            waits=waits,
        )
        for seed in it
    ]
    return pool_rate_sweeps(sweeps, np.repeat(np.asarray(seeds), n_trials))


def pool_rate_sweeps(sweeps: Sequence[RateSweep], seed: np.ndarray | None = None) -> RateSweep:
    """The trials of several :func:`rate_sweep` results (the same periods) as one sweep;
    ``seed``: each pooled trial's seed, shape ``(trials,)``, if known."""
    stats = {
        name: jax.tree.map(lambda *xs: np.concatenate(xs, axis=1), *[s.stats[name] for s in sweeps])
        for name in sweeps[0].stats
    }
    return RateSweep(T_p=sweeps[0].T_p, stats=stats, seed=seed)


def _finite_or_none(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _error_ratio(rates: Mapping[str, Any]) -> np.ndarray:
    """Conventional over EERUF error rate per period (inf where EERUF passed on none)."""
    ec, ee = rates["conventional"]["error_rate"][0], rates["eeruf"]["error_rate"][0]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(ee > 0, ec / np.where(ee > 0, ee, 1.0), np.inf)


def rate_table(sweep: RateSweep) -> list[dict[str, float | None]]:
    """One row per period: ``T_p_s`` (s), ``firing_rate_hz`` (Hz), every ratio of
    :data:`RATE_QUANTITIES` per schedule as ``{schedule}_{quantity}`` and its ``_se``
    (dimensionless), and ``error_ratio_conventional_over_eeruf`` (``None``: EERUF passed on
    no erroneous reading)."""
    T_p = np.asarray(sweep.T_p)
    rates = sweep.rates()
    ratio = _error_ratio(rates)
    return [
        {
            "T_p_s": float(tp),
            "firing_rate_hz": float(1.0 / tp),
            **{
                f"{s}_{q}{suffix}": float(rates[s][q][j][i])
                for s in SCHEDULES
                for q in RATE_QUANTITIES
                for j, suffix in ((0, ""), (1, "_se"))
            },
            "error_ratio_conventional_over_eeruf": _finite_or_none(ratio[i]),
        }
        for i, tp in enumerate(T_p)
    ]


def rate_metrics(sweep: RateSweep) -> tuple[dict[str, float | None], dict[str, str]]:
    """The sweep's key figures and what each means.

    Returns:
        ``(values, definitions)``: per period (tag ``Tp_{T_p:g}s``) and schedule the
        ``error_rate``, ``missed_rate`` and ``raw_error_rate`` with their ``_se``
        (dimensionless), the conventional-over-EERUF error ratio (``None`` where EERUF
        passed on no erroneous reading), EERUF's speed-up at conventional firing's
        slowest-period error (``None``: none) and conventional firing's highest rate within
        1.5 x its slowest-period error (Hz).
    """
    T_p = np.asarray(sweep.T_p)
    rate_hz = 1.0 / T_p
    rates = sweep.rates()
    ec = rates["conventional"]["error_rate"][0]
    ee = rates["eeruf"]["error_rate"][0]
    ratio = _error_ratio(rates)
    slowest = int(np.argmax(T_p))
    under = ee <= ec[slowest]
    speedup = float(rate_hz[under].max() / rate_hz[slowest]) if under.any() else None
    conv_ok = ec <= 1.5 * ec[slowest]
    metrics: dict[str, float | None] = {}
    defs: dict[str, str] = {}
    for i, tp in enumerate(T_p):
        tag = f"Tp_{tp:g}s"
        for s in SCHEDULES:
            for q in ("error_rate", "missed_rate", "raw_error_rate"):
                p, se = rates[s][q]
                metrics[f"{s}_{q}_{tag}"] = float(p[i])
                metrics[f"{s}_{q}_se_{tag}"] = float(se[i])
                meaning = RATE_QUANTITIES[q][2]
                defs[f"{s}_{q}_{tag}"] = f"{s}: {meaning}, at T_p = {tp:g} s (dimensionless)"
                defs[f"{s}_{q}_se_{tag}"] = "its standard error (trials as clusters)"
        metrics[f"error_ratio_conventional_over_eeruf_{tag}"] = _finite_or_none(ratio[i])
        defs[f"error_ratio_conventional_over_eeruf_{tag}"] = (
            f"conventional error_rate / EERUF error_rate at T_p = {tp:g} s (null: EERUF "
            "passed on no erroneous reading)"
        )
    metrics["eeruf_speedup_at_conventional_slowest_error"] = speedup
    defs["eeruf_speedup_at_conventional_slowest_error"] = (
        "highest tested EERUF firing rate whose error_rate is <= conventional firing's at "
        "the slowest tested period, over that slowest rate (null: none; a lower bound if "
        "the fastest tested rate qualifies)"
    )
    metrics["conventional_max_rate_within_1.5x_of_slowest_error_hz"] = float(rate_hz[conv_ok].max())
    defs["conventional_max_rate_within_1.5x_of_slowest_error_hz"] = (
        "highest tested conventional firing rate whose error_rate is <= 1.5 x its rate at "
        "the slowest tested period, Hz"
    )
    return metrics, defs
