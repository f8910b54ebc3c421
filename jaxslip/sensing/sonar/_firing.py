"""Firing a schedule in a static scene: external noise, the readings of every period
with their ground truth (see :mod:`jaxslip.sensing.sonar`)."""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, PRNGKeyArray

from jaxslip._compiled import compiled
from jaxslip._fields import ScalarLike, check_positive, concrete_value, param
from jaxslip.sensing.sonar._geometry import _BIG, SonarRing
from jaxslip.sensing.sonar._schedules import AbstractSchedule

__all__ = ["NoiseModel", "SonarTrace", "lookback_periods", "simulate_firings"]


class NoiseModel(eqx.Module):
    """External noise and timing jitter (rates not given in the paper: documented choices).

    Fields:
        noise_rate: Poisson rate of noise pulses at each sensor, 1/s (0.5).
        foreign_period: firing period of a foreign robot's sensors, s (0.1).
        foreign_exposure: probability that a given sensor of ours hears the foreign robot
            in a trial (0.1; 0 switches it off).
        jitter: standard deviation of every arrival time, s (2e-5: air turbulence).
        error_tolerance: a reading more than this from the true one is ``T_err``, s (5e-4).
    """

    noise_rate: ScalarLike = param(0.5)
    foreign_period: ScalarLike = param(0.1)
    foreign_exposure: ScalarLike = param(0.1)
    jitter: ScalarLike = param(2e-5)
    error_tolerance: ScalarLike = param(5e-4)

    def __check_init__(self):
        check_positive(
            "NoiseModel", foreign_period=self.foreign_period, error_tolerance=self.error_tolerance
        )
        for name in ("noise_rate", "jitter"):
            a = concrete_value(getattr(self, name))
            if a is not None and a.dtype != object and np.any(a < 0):
                raise ValueError(f"NoiseModel.{name} must be >= 0, got {a.tolist()}")
        e = concrete_value(self.foreign_exposure)
        if e is not None and e.dtype != object and not np.all((e >= 0) & (e <= 1)):
            raise ValueError(f"NoiseModel.foreign_exposure must lie in [0, 1], got {e.tolist()}")


class SonarTrace(eqx.Module):
    """Readings of ``M`` periods of an ``N``-sensor ring (all ``(M, N)``).

    Fields:
        T_echo: reported time from firing to the first echo, s (``T_wind``: no echo).
        T_true: the own echo's time, s (``T_wind`` if beyond the window).
        erroneous: ground truth, the reading is ``T_err`` (off the true one by more than
            ``error_tolerance``).
        cause: 0 own echo / none, 1 crosstalk (incl. own late echoes), 2 Poisson noise,
            3 foreign robot.
        accepted: readings the schedule passes on (all for conventional firing).
        fire_times: absolute firing times, s.
    """

    T_echo: Float[Array, "M N"]
    T_true: Float[Array, "M N"]
    erroneous: Bool[Array, "M N"]
    cause: Float[Array, "M N"]
    accepted: Bool[Array, "M N"]
    fire_times: Float[Array, "M N"]


def lookback_periods(ring: SonarRing, T_p_min: float, max_wait: float = 0.0) -> int:
    """How many periods before and after ``n`` can put a burst into a window of period
    ``n``: ``ceil((max_path / c + T_wind + max_wait) / T_p_min) + 1`` (static)."""
    # NumPy on the concrete fields, so that this also works inside a jit trace.
    thr, c = np.asarray(ring.echo_threshold), np.asarray(ring.speed_of_sound)
    reach = float((2.0 * np.sqrt(1.0 / thr) + 2.0 * np.asarray(ring.max_range)) / c) + max_wait
    return int(math.ceil(reach / T_p_min)) + 1


@compiled
def simulate_firings(
    key: PRNGKeyArray,
    ring: SonarRing,
    L: Float[ArrayLike, "N N"],
    schedule: AbstractSchedule,
    noise: NoiseModel,
    n_periods: int,
    lookback: int,
    first_period: int | Array = 0,
) -> SonarTrace:
    """Fire ``n_periods`` periods of ``schedule`` in a static scene and return the readings.

    Arguments:
        key: PRNG key (noise arrivals, foreign phases and exposure, jitter).
        ring: the sonar ring (``N``, ``T_wind``, ``c``).
        L: critical-path lengths of the scene, m, ``(N, N)`` (:func:`critical_paths`).
        schedule: firing schedule (its ``accept`` makes ``SonarTrace.accepted``).
        noise: external noise and tolerances.
        n_periods: ``M`` (static).
        lookback: periods before/after considered for crosstalk (static, see
            :func:`lookback_periods`; too small silently drops far-travelling bursts).
        first_period: index of the first period (may be traced; it sets which of EERUF's
            alternating delays applies), for a closed loop that fires period by period.
    """
    N = ring.n_sensors
    c = ring.speed_of_sound
    T_wind = ring.T_wind
    L = jnp.asarray(L)
    T_L = L / c  # (x, y)
    k_poi, k_fph, k_fexp, k_jit, k_jx = jax.random.split(key, 5)
    periods = first_period + jnp.arange(-lookback, n_periods + lookback)
    t_all = schedule.firing_times(N, periods)  # (M + 2K, N)
    t_y = t_all[lookback : lookback + n_periods]  # (M, N)
    # Arrival at y of the burst of x fired in period n + j, j in [-K, K].
    offs = jnp.arange(-lookback, lookback + 1)
    idx = jnp.arange(n_periods)[:, None] + lookback + offs[None, :]  # (M, 2K+1)
    t_x = t_all[idx]  # (M, 2K+1, N_x)
    rel = t_x[:, :, :, None] + T_L[None, None, :, :] - t_y[:, None, None, :]  # (M, J, x, y)
    rel = rel + noise.jitter * jax.random.normal(k_jx, rel.shape)
    own_now = (offs[:, None, None] == 0) & jnp.eye(N, dtype=bool)[None]  # (J, x, y)
    in_window = (rel > 0) & (rel < T_wind) & (L[None, None] < 0.5 * _BIG) & ~own_now[None]
    t_cross = jnp.min(jnp.where(in_window, rel, jnp.inf), axis=(1, 2))  # (M, y)

    T_own = jnp.diagonal(T_L) + noise.jitter * jax.random.normal(k_jit, (n_periods, N))
    T_true = jnp.where(T_own < T_wind, T_own, T_wind)
    # Poisson: the first pulse after the firing is exponential (memoryless).
    rate = jnp.maximum(noise.noise_rate, 1e-300)
    t_poi = jax.random.exponential(k_poi, (n_periods, N)) / rate
    # Foreign robot: periodic arrivals at a random phase per exposed sensor.
    phase = jax.random.uniform(k_fph, (N,)) * noise.foreign_period
    exposed = jax.random.uniform(k_fexp, (N,)) < noise.foreign_exposure
    t_for = jnp.mod(phase[None, :] - t_y, noise.foreign_period)
    t_for = jnp.where(exposed[None, :], t_for, jnp.inf)

    cand = jnp.stack([T_true, t_cross, t_poi, t_for], axis=0)
    cand = jnp.where(cand < T_wind, cand, jnp.inf)
    first = jnp.argmin(cand, axis=0)
    T_echo = jnp.min(cand, axis=0)
    T_echo = jnp.where(jnp.isfinite(T_echo), T_echo, T_wind)
    erroneous = jnp.abs(T_echo - T_true) > noise.error_tolerance
    cause = jnp.where(erroneous, first, 0)
    return SonarTrace(
        T_echo=T_echo,
        T_true=T_true,
        erroneous=erroneous,
        cause=cause,
        accepted=schedule.accept(T_echo),
        fire_times=t_y,
    )
