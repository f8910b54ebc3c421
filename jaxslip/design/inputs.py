"""The designed input: piecewise-linear torques through equally spaced knots, one per
actuator (one for the wheel, three for the omni robot), within the limits of the test
(amplitude and rate per actuator), and the hand-made inputs it is compared with.

Knot values have shape ``(n_knots,)`` for one actuator and ``(n_inputs, n_knots)`` for
several; every function here also takes them flattened (row by row)."""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxslip.vehicles.inputs import Sampled

__all__ = ["InputLimits", "chirp_input", "knot_input", "project_knots", "steps_input"]


def _static_value(v):
    # A list from a config becomes a tuple: static fields must be hashable.
    if isinstance(v, list | tuple):
        return tuple(float(x) if isinstance(x, int | float) else x for x in v)
    return v


class InputLimits(eqx.Module):
    """The limits of a designed run.

    Fields:
        duration: length of the run, s (> 0).
        sample_rate: rate at which the channels are measured, Hz (> 0); the predicted
            channels are compared at these samples.
        torque_max: largest ``|torque|``, N m (> 0): one number for every input, or one
            per input (a tuple of ``n_inputs``; for the wheel's ``load_change``, designed
            beside its torque, the largest change of the normal load, N).
        torque_rate_max: largest ``|d torque / dt|``, N m/s (> 0), the same way.
        n_knots: knots of each piecewise-linear torque, equally spaced over the run
            (>= 3); the first is zero (the run starts at rest, unloaded).
        n_inputs: inputs designed (1 for the wheel's torque, 2 with its normal load
            change, 3 for the omni robot's wheel torques).
        speed_max: largest speed any candidate may reach, m/s (the wheel's ``|v|``, the
            robot body's ``|(V1, V2)|``; ``None``: no limit), kept by a penalty in the
            criterion and checked on the result.
        slip_max: largest ``|slip|`` (the model's ``slip`` output, or the largest of the
            robot's ``slip1..3``, dimensionless, in ``(0, 1]``) any candidate may reach
            (``None``: no limit), e.g. to spare a test surface; kept and checked as the
            speed is.
        position_max: the pose's safety limit: the largest distance, m, the body may move
            from its start, ``|(X - X0, Y - Y0)|`` (robot models; ``None``: no limit); kept
            and checked as the speed is.
    """

    duration: float = eqx.field(static=True)
    sample_rate: float = eqx.field(static=True)
    torque_max: float | tuple[float, ...] = eqx.field(static=True, converter=_static_value)
    torque_rate_max: float | tuple[float, ...] = eqx.field(static=True, converter=_static_value)
    n_knots: int = eqx.field(default=21, static=True)
    speed_max: float | None = eqx.field(default=None, static=True)
    slip_max: float | None = eqx.field(default=None, static=True)
    n_inputs: int = eqx.field(default=1, static=True)
    position_max: float | None = eqx.field(default=None, static=True)

    def __check_init__(self):
        for name in ("duration", "sample_rate"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"InputLimits.{name} must be a finite number > 0, got {v!r}")
        if not (isinstance(self.n_inputs, int) and self.n_inputs >= 1):
            raise ValueError(f"InputLimits.n_inputs must be an integer >= 1, got {self.n_inputs!r}")
        for name in ("torque_max", "torque_rate_max"):
            v = getattr(self, name)
            vals = v if isinstance(v, tuple) else (v,)
            if isinstance(v, tuple) and len(v) != self.n_inputs:
                raise ValueError(f"InputLimits.{name} must be one number or one per input "
                                 f"({self.n_inputs}), got {len(v)}: {v!r}")  # fmt: skip
            for x in vals:
                if not (isinstance(x, int | float) and math.isfinite(x) and x > 0):
                    raise ValueError(f"InputLimits.{name} must be a finite number > 0, got {v!r}")
        if not (isinstance(self.n_knots, int) and self.n_knots >= 3):
            raise ValueError(f"InputLimits.n_knots must be an integer >= 3, got {self.n_knots!r}")
        if self.position_max is not None and not (
            isinstance(self.position_max, int | float)
            and math.isfinite(self.position_max)
            and self.position_max > 0
        ):
            raise ValueError(
                f"InputLimits.position_max must be > 0 m or None, got {self.position_max!r}"
            )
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

    @property
    def knot_shape(self) -> tuple[int, ...]:
        """``(n_knots,)`` for one input, ``(n_inputs, n_knots)`` for several."""
        return (self.n_knots,) if self.n_inputs == 1 else (self.n_inputs, self.n_knots)

    def torque_maxes(self) -> np.ndarray:
        """``torque_max`` of each input, N m, shape ``(n_inputs,)``."""
        return np.broadcast_to(np.asarray(self.torque_max, np.float64), (self.n_inputs,))

    def torque_rate_maxes(self) -> np.ndarray:
        """``torque_rate_max`` of each input, N m/s, shape ``(n_inputs,)``."""
        return np.broadcast_to(np.asarray(self.torque_rate_max, np.float64), (self.n_inputs,))

    def knot_scale(self) -> float | np.ndarray:
        """The amplitude limit of each knot value, flattened (a number for one input):
        designs search knots in these units."""
        if self.n_inputs == 1:
            return float(self.torque_maxes()[0])
        return np.repeat(self.torque_maxes(), self.n_knots)


def project_knots(values: Float[ArrayLike, "*m k"], limits: InputLimits) -> Float[Array, "*m k"]:
    """Knot values (N m) mapped into the limits: the first knot 0, then each clipped to
    within ``torque_rate_max * knot_spacing`` of the one before, then to
    ``[-torque_max, torque_max]``. The second clip keeps the first's bound (the previous
    knot lies inside the amplitude limit), so the result meets both; knots already inside
    are unchanged. Each input's row against its own limits; returned in the shape given."""
    values = jnp.asarray(values)
    rows = values.reshape(limits.n_inputs, limits.n_knots)
    steps = jnp.asarray(limits.torque_rate_maxes() * limits.knot_spacing, values.dtype)
    amps = jnp.asarray(limits.torque_maxes(), values.dtype)

    def row(u, step, a):
        def body(prev, v):
            v = jnp.clip(jnp.clip(v, prev - step, prev + step), -a, a)
            return v, v

        _, rest = jax.lax.scan(body, jnp.zeros((), values.dtype), u[1:])
        return jnp.concatenate([jnp.zeros((1,), values.dtype), rest])

    return jax.vmap(row)(rows, steps, amps).reshape(values.shape)


def knot_input(
    values: Float[ArrayLike, "*m k"], limits: InputLimits
) -> Sampled | tuple[Sampled, ...]:
    """The torque signal through the knot values (N m), linear between knots: one signal
    for one input, a tuple of ``n_inputs`` for several."""
    times = jnp.asarray(limits.knot_times())
    values = jnp.asarray(values)
    if limits.n_inputs == 1:
        return Sampled(times=times, values=values.reshape(limits.n_knots))
    rows = values.reshape(limits.n_inputs, limits.n_knots)
    return tuple(Sampled(times=times, values=rows[i]) for i in range(limits.n_inputs))


def chirp_input(
    limits: InputLimits, f0: float = 0.05, f1: float | None = None, amplitude: float = 0.9
) -> np.ndarray:
    """Knot values (N m) of a hand-made reference run: a linear chirp from ``f0`` to ``f1``
    Hz (default: the highest frequency the knots and the rate limit resolve), of amplitude
    ``amplitude * torque_max``, mapped into the limits; with several inputs, input ``i``'s
    chirp is shifted in phase by ``2 pi i / n_inputs`` (equal torques on the robot's three
    wheels would only turn it on the spot). Shape :attr:`InputLimits.knot_shape`."""
    t = limits.knot_times()
    nyq = 0.25 / limits.knot_spacing  # four knots per period at least
    rows = []
    for i, (a, r) in enumerate(zip(limits.torque_maxes(), limits.torque_rate_maxes(),
                                   strict=True)):  # fmt: skip
        rate_f = r / (2 * math.pi * amplitude * a)
        f = min(nyq, max(rate_f, f0)) if f1 is None else f1
        phase = 2 * math.pi * (f0 * t + 0.5 * (f - f0) * t**2 / limits.duration)
        rows.append(amplitude * a * np.sin(phase + 2 * math.pi * i / limits.n_inputs))
    u = np.stack(rows).reshape(limits.knot_shape)
    return np.asarray(project_knots(u, limits))


def steps_input(limits: InputLimits, levels: ArrayLike = (0.5, -0.5)) -> np.ndarray:
    """Knot values (N m) of a step train: the run split into ``len(levels)`` equal parts,
    each at ``level * torque_max``, the steps as steep as the rate limit allows; input ``i``
    runs the levels shifted by ``i`` parts. Shape :attr:`InputLimits.knot_shape`."""
    levels = np.asarray(levels, dtype=np.float64)
    t = limits.knot_times()
    part = np.minimum((t / limits.duration * len(levels)).astype(int), len(levels) - 1)
    u = np.stack([np.roll(levels, -i)[part] * a for i, a in enumerate(limits.torque_maxes())])
    return np.asarray(project_knots(u.reshape(limits.knot_shape), limits))
