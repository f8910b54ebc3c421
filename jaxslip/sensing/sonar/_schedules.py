"""Firing schedules: conventional firing and EERUF's alternating delays with its
``T_delta`` filter, and the crosstalk-free conventional period (see
:mod:`jaxslip.sensing.sonar`)."""

from __future__ import annotations

import abc
import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float

from jaxslip._fields import ScalarLike, check_positive, concrete_value, param
from jaxslip.sensing.sonar._geometry import SonarRing

__all__ = [
    "default_waits",
    "AbstractSchedule",
    "ConventionalSchedule",
    "EERUFSchedule",
    "eeruf_accept",
    "conventional_period",
    "crosstalk_free_period",
]


def default_waits(
    n_sensors: int, T_delta: float, step_factor: float = 1.5, n_levels: int = 12
) -> tuple[np.ndarray, np.ndarray]:
    """Default EERUF delays ``(T_wait_a, T_wait_b)``, s, shape ``(N,)`` each.

    Not given in the fragment. ``T_wait_a = 0`` and ``T_wait_b = step k_i`` with
    ``step = step_factor T_delta`` and ``k_i = 5 i mod n_levels``, so any two sensors less
    than ``n_levels`` apart alternate by different amounts (``>= step > T_delta``) and
    neighbours by 5 steps: crosstalk between them moves by more than ``T_delta`` from one
    period to the next.
    """
    k = (5 * np.arange(n_sensors)) % n_levels
    step = step_factor * T_delta
    return np.zeros(n_sensors), step * k


class AbstractSchedule(eqx.Module):
    """A firing schedule: firing times of every sensor in every period, and a filter."""

    T_p: eqx.AbstractVar[ScalarLike]
    # ``stride`` (static int) is a field of every final schedule; not an AbstractVar so that
    # its default may follow the schedules' required fields.

    def sequence_position(self, n_sensors: int) -> np.ndarray:
        """Position of each sensor in the firing sequence (static), shape ``(N,)``.

        Sensors fire in the order ``0, s, 2 s, ...`` (mod ``N``) for ``stride = s``, so that
        consecutive firings point far apart (default 7: 105 degrees on a 24-ring).
        """
        if math.gcd(self.stride, n_sensors) != 1:
            raise ValueError(
                f"{type(self).__name__}.stride must be coprime with n_sensors = {n_sensors}, "
                f"got {self.stride}"
            )
        order = (self.stride * np.arange(n_sensors)) % n_sensors
        pos = np.empty(n_sensors, dtype=int)
        pos[order] = np.arange(n_sensors)
        return pos

    def T_lag(self, n_sensors: int) -> Float[Array, " N"]:
        """Scheduled time of each sensor after the beginning of a period, s:
        ``T_lag = position T_i_nom`` with ``T_i_nom = T_p / N``."""
        return jnp.asarray(self.sequence_position(n_sensors)) * (self.T_p / n_sensors)

    @abc.abstractmethod
    def T_wait(self, n_sensors: int, period: Float[Array, " M"]) -> Float[Array, "M N"]:
        """Delay after the scheduled time in period ``period`` (integer-valued), s."""

    def firing_times(self, n_sensors: int, period: Float[ArrayLike, " M"]) -> Float[Array, "M N"]:
        """Absolute firing times ``n T_p + T_fire`` (``T_fire = T_lag + T_wait``), s."""
        period = jnp.asarray(period, dtype=float)
        return (
            period[:, None] * self.T_p
            + self.T_lag(n_sensors)[None, :]
            + self.T_wait(n_sensors, period)
        )

    @abc.abstractmethod
    def accept(self, T_echo: Float[Array, "M N"]) -> Bool[Array, "M N"]:
        """Which readings the schedule passes on to the robot."""


class ConventionalSchedule(AbstractSchedule):
    """Each sensor fires once per ``T_p`` at its scheduled time, every reading accepted.

    Fields:
        T_p: period, s. Crosstalk-free at ``T_p >= N (T_wind + T_idle)`` with ``T_idle`` the
            time for the longest detectable path to die out (:func:`conventional_period`).
        stride: firing order (static, see :meth:`sequence_position`).
    """

    T_p: ScalarLike = param()
    stride: int = eqx.field(static=True, default=7)

    def __check_init__(self):
        check_positive("ConventionalSchedule", T_p=self.T_p)

    def T_wait(self, n_sensors, period):
        return jnp.zeros((jnp.shape(period)[0], n_sensors))

    def accept(self, T_echo):
        return jnp.ones(T_echo.shape, dtype=bool)


class EERUFSchedule(AbstractSchedule):
    """Error Eliminating Rapid Ultrasonic Firing (Borenstein & Koren).

    Sensor ``i`` fires ``T_wait_a[i]`` after its scheduled time in even periods and
    ``T_wait_b[i]`` in odd ones; reading ``n`` is accepted only if it differs from the same
    sensor's reading ``n - 1`` by at most ``T_delta`` (the first is rejected).

    Fields:
        T_p: period, s.
        T_wait_a, T_wait_b: alternating delays, s, shape ``(N,)`` (see :func:`default_waits`).
        T_delta: largest allowed difference of consecutive readings, s (1 ms by default in
            :meth:`default`: 17 cm of range, while a robot at 1 m/s moves the echo by
            ``2 v T_p / c`` = 0.3 ms per 50-ms period).
        stride: firing order (static).
    """

    T_p: ScalarLike = param()
    T_wait_a: Float[Array, " N"] = param()
    T_wait_b: Float[Array, " N"] = param()
    T_delta: ScalarLike = param()
    stride: int = eqx.field(static=True, default=7)

    def __check_init__(self):
        check_positive("EERUFSchedule", T_p=self.T_p, T_delta=self.T_delta)
        for name in ("T_wait_a", "T_wait_b"):
            a = concrete_value(getattr(self, name))
            if a is not None and a.dtype != object and (a.ndim < 1 or np.any(a < 0)):
                raise ValueError(f"EERUFSchedule.{name} must be an array of delays >= 0 s")

    @classmethod
    def default(
        cls, T_p: ScalarLike, n_sensors: int = 24, T_delta: float = 1e-3, stride: int = 7
    ) -> EERUFSchedule:
        """EERUF with the delays of :func:`default_waits`."""
        a, b = default_waits(n_sensors, T_delta)
        return cls(T_p=T_p, T_wait_a=a, T_wait_b=b, T_delta=T_delta, stride=stride)

    def T_wait(self, n_sensors, period):
        odd = (jnp.asarray(period) % 2 == 1)[:, None]
        return jnp.where(odd, self.T_wait_b[None, :], self.T_wait_a[None, :])

    def accept(self, T_echo):
        return eeruf_accept(T_echo, self.T_delta)


def eeruf_accept(T_echo: Float[ArrayLike, "M N"], T_delta: ScalarLike) -> Bool[Array, "M N"]:
    """EERUF's comparison: reading ``n`` of a sensor (rows: consecutive readings) is kept
    if ``|T_echo[n] - T_echo[n - 1]| <= T_delta``; the first reading is rejected."""
    T_echo = jnp.asarray(T_echo)
    diff = jnp.abs(T_echo[1:] - T_echo[:-1])
    ok = diff <= T_delta
    return jnp.concatenate([jnp.zeros_like(ok[:1]), ok], axis=0)


def conventional_period(ring: SonarRing, T_idle: ScalarLike | None = None) -> Float[Array, ""]:
    """Crosstalk-free conventional period ``T_p = N (T_wind + T_idle)``, s.

    ``T_idle`` defaults to the time the longest detectable path (:meth:`SonarRing.max_path`)
    outlasts the window: after it no echo of the last burst can arrive.
    """
    if T_idle is None:
        T_idle = jnp.maximum(ring.max_path() / ring.speed_of_sound - ring.T_wind, 0.0)
    return ring.n_sensors * (ring.T_wind + T_idle)


def crosstalk_free_period(ring: SonarRing) -> float:
    """:func:`conventional_period` with its default ``T_idle``, s, in NumPy on the ring's
    concrete fields (as :func:`~jaxslip.sensing.sonar.lookback_periods`), so that config
    validation needs no JAX operation and no float64 mode."""
    c = float(ring.speed_of_sound)
    T_wind = float(ring.T_wind)
    max_path = 2.0 * math.sqrt(1.0 / float(ring.echo_threshold))
    return ring.n_sensors * (T_wind + max(max_path / c - T_wind, 0.0))
