"""The designed input: a piecewise-linear torque through equally spaced knots, within the
limits of the test (amplitude, rate), and the hand-made inputs it is compared with."""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxslip.vehicles.inputs import Sampled

__all__ = ["InputLimits", "chirp_input", "knot_input", "project_knots", "steps_input"]


class InputLimits(eqx.Module):
    """The limits of a designed run.

    Fields:
        duration: length of the run, s (> 0).
        sample_rate: rate at which the channels are measured, Hz (> 0); the predicted
            channels are compared at these samples.
        torque_max: largest ``|torque|``, N m (> 0).
        torque_rate_max: largest ``|d torque / dt|``, N m/s (> 0).
        n_knots: knots of the piecewise-linear torque, equally spaced over the run
            (>= 3); the first is zero (the run starts at rest, unloaded).
        speed_max: largest ``|v|`` any candidate may reach, m/s (``None``: no limit), kept by
            a penalty in the criterion and checked on the result.
        slip_max: largest ``|slip|`` (the model's ``slip`` output, dimensionless, in
            ``(0, 1]``) any candidate may reach (``None``: no limit), e.g. to spare a test
            surface; kept and checked as the speed is.
    """

    duration: float = eqx.field(static=True)
    sample_rate: float = eqx.field(static=True)
    torque_max: float = eqx.field(static=True)
    torque_rate_max: float = eqx.field(static=True)
    n_knots: int = eqx.field(default=21, static=True)
    speed_max: float | None = eqx.field(default=None, static=True)
    slip_max: float | None = eqx.field(default=None, static=True)

    def __check_init__(self):
        for name in ("duration", "sample_rate", "torque_max", "torque_rate_max"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"InputLimits.{name} must be a finite number > 0, got {v!r}")
        if not (isinstance(self.n_knots, int) and self.n_knots >= 3):
            raise ValueError(f"InputLimits.n_knots must be an integer >= 3, got {self.n_knots!r}")
        if self.speed_max is not None and not (
            math.isfinite(self.speed_max) and self.speed_max > 0
        ):
            raise ValueError(
                f"InputLimits.speed_max must be > 0 m/s or None, got {self.speed_max!r}"
            )
        if self.slip_max is not None and not (
            isinstance(self.slip_max, int | float) and 0 < self.slip_max <= 1
        ):
            raise ValueError(
                f"InputLimits.slip_max must be in (0, 1] or None, got {self.slip_max!r}"
            )
        if self.num_samples < 3:
            raise ValueError(
                f"InputLimits: duration {self.duration} s at {self.sample_rate} Hz gives "
                f"{self.num_samples} samples; need >= 3"
            )

    @property
    def num_samples(self) -> int:
        return int(math.floor(self.duration * self.sample_rate + 1e-9)) + 1

    @property
    def knot_spacing(self) -> float:
        """Time between knots, s."""
        return self.duration / (self.n_knots - 1)

    def knot_times(self) -> np.ndarray:
        """Knot times, s, shape ``(n_knots,)``."""
        return np.linspace(0.0, self.duration, self.n_knots)

    def sample_times(self) -> np.ndarray:
        """Sample times of the channels, s, shape ``(num_samples,)``."""
        return np.arange(self.num_samples) / self.sample_rate


def project_knots(values: Float[ArrayLike, " k"], limits: InputLimits) -> Float[Array, " k"]:
    """Knot values (N m) mapped into the limits: the first knot 0, then each clipped to
    within ``torque_rate_max * knot_spacing`` of the one before, then to
    ``[-torque_max, torque_max]``. The second clip keeps the first's bound (the previous
    knot lies inside the amplitude limit), so the result meets both; knots already inside
    are unchanged."""
    values = jnp.asarray(values)
    step = limits.torque_rate_max * limits.knot_spacing
    a = limits.torque_max

    def body(prev, v):
        v = jnp.clip(jnp.clip(v, prev - step, prev + step), -a, a)
        return v, v

    _, rest = jax.lax.scan(body, jnp.zeros((), values.dtype), values[1:])
    return jnp.concatenate([jnp.zeros((1,), values.dtype), rest])


def knot_input(values: Float[ArrayLike, " k"], limits: InputLimits) -> Sampled:
    """The torque signal through the knot values (N m), linear between knots."""
    return Sampled(times=jnp.asarray(limits.knot_times()), values=jnp.asarray(values))


def chirp_input(
    limits: InputLimits, f0: float = 0.05, f1: float | None = None, amplitude: float = 0.9
) -> np.ndarray:
    """Knot values (N m) of a hand-made reference run: a linear chirp from ``f0`` to ``f1``
    Hz (default: the highest frequency the knots and the rate limit resolve), of amplitude
    ``amplitude * torque_max``, mapped into the limits."""
    t = limits.knot_times()
    nyq = 0.25 / limits.knot_spacing  # four knots per period at least
    rate_f = limits.torque_rate_max / (2 * math.pi * amplitude * limits.torque_max)
    f1 = min(nyq, max(rate_f, f0)) if f1 is None else f1
    phase = 2 * math.pi * (f0 * t + 0.5 * (f1 - f0) * t**2 / limits.duration)
    u = amplitude * limits.torque_max * np.sin(phase)
    return np.asarray(project_knots(u, limits))


def steps_input(limits: InputLimits, levels: ArrayLike = (0.5, -0.5)) -> np.ndarray:
    """Knot values (N m) of a step train: the run split into ``len(levels)`` equal parts,
    each at ``level * torque_max``, the steps as steep as the rate limit allows."""
    levels = np.asarray(levels, dtype=np.float64)
    t = limits.knot_times()
    part = np.minimum((t / limits.duration * len(levels)).astype(int), len(levels) - 1)
    u = levels[part] * limits.torque_max
    return np.asarray(project_knots(u, limits))
