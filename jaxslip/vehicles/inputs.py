"""Input signals: functions of time (e.g. wheel torques) as modules with array parameters.

Each :class:`AbstractSignal` maps a time ``t`` (s) to a value (in the units of the quantity
it drives, e.g. N m for a torque) and reports the times where it is not smooth
(:meth:`AbstractSignal.breakpoints`), which :func:`jaxslip.simulate` hands to the step-size
controller as ``jump_ts`` so that the adaptive solver steps onto them instead of
rejecting steps across them.
"""

from __future__ import annotations

import abc

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxslip._compiled import compiled
from jaxslip._fields import ScalarLike, check_positive, concrete_value, param
from jaxslip._registry import Registry

__all__ = ["AbstractSignal", "Constant", "Step", "Trapezoid", "Sampled", "SIGNALS"]

SIGNALS: Registry[type[AbstractSignal]] = Registry("signal")


class AbstractSignal(eqx.Module):
    """A scalar (or fixed-shape) function of time."""

    @abc.abstractmethod
    def __call__(self, t: ArrayLike) -> Float[Array, ...]:
        """Value at time ``t`` (s)."""

    def breakpoints(self) -> Float[Array, " k"]:
        """Times (s) at which the signal or its derivative jumps; empty if smooth."""
        return jnp.zeros((0,))


@SIGNALS.register("constant")
class Constant(AbstractSignal):
    """A constant value.

    Fields:
        value: the value, in the driven quantity's units.
    """

    value: ScalarLike = param(0.0)

    @compiled
    def __call__(self, t):
        return jnp.asarray(self.value) + 0.0 * jnp.asarray(t)


@SIGNALS.register("step")
class Step(AbstractSignal):
    """A step from ``before`` to ``after`` at ``t_step``.

    Fields:
        t_step: step time, s.
        before: value for ``t < t_step``.
        after: value for ``t >= t_step``.
    """

    t_step: ScalarLike = param(0.0)
    before: ScalarLike = param(0.0)
    after: ScalarLike = param(1.0)

    @compiled
    def __call__(self, t):
        return jnp.where(jnp.asarray(t) < self.t_step, self.before, self.after)

    def breakpoints(self):
        return jnp.reshape(jnp.asarray(self.t_step), (1,))


@SIGNALS.register("trapezoid")
class Trapezoid(AbstractSignal):
    """A trapezoidal pulse: ``base`` until ``t_start``, a linear rise over ``t_rise`` to
    ``peak``, held for ``t_hold``, a linear fall over ``t_fall`` back to ``base``.

    Fields:
        peak: plateau value (e.g. N m).
        t_start: start of the rise, s.
        t_rise: rise duration, s (> 0).
        t_hold: plateau duration, s (>= 0).
        t_fall: fall duration, s (> 0).
        base: value before and after the pulse.
    """

    peak: ScalarLike = param(1.0)
    t_start: ScalarLike = param(0.0)
    t_rise: ScalarLike = param(1.0)
    t_hold: ScalarLike = param(1.0)
    t_fall: ScalarLike = param(1.0)
    base: ScalarLike = param(0.0)

    def __check_init__(self):
        check_positive(type(self).__name__, t_rise=self.t_rise, t_fall=self.t_fall)
        hold = concrete_value(self.t_hold)
        if hold is not None and hold.dtype != object and not np.all(hold >= 0):
            raise ValueError(f"Trapezoid.t_hold must be >= 0, got {hold.tolist()}")

    @compiled
    def __call__(self, t):
        t = jnp.asarray(t)
        t1 = self.t_start + self.t_rise
        t2 = t1 + self.t_hold
        up = jnp.clip((t - self.t_start) / self.t_rise, 0.0, 1.0)
        down = jnp.clip((t - t2) / self.t_fall, 0.0, 1.0)
        return self.base + (self.peak - self.base) * (up - down)

    def breakpoints(self):
        t1 = self.t_start + self.t_rise
        t2 = t1 + self.t_hold
        return jnp.stack([jnp.asarray(self.t_start), t1, t2, t2 + self.t_fall])


@SIGNALS.register("sampled")
class Sampled(AbstractSignal):
    """A sampled time series, interpolated.

    Fields:
        times: sample times, s, shape ``(n,)``, strictly increasing.
        values: samples, shape ``(n,)``.
        method: ``"linear"`` (breakpoints at the samples where the slope changes) or
            ``"cubic"`` (C1 Hermite interpolation through the samples, diffrax's
            backward-Hermite coefficients).
            Held constant outside ``[times[0], times[-1]]``, so even the cubic's derivative
            jumps at the two end samples, which :meth:`breakpoints` reports.
    """

    times: Float[ArrayLike, " n"] = param()
    values: Float[ArrayLike, " n"] = param()
    method: str = eqx.field(default="linear", static=True)

    def __check_init__(self):
        if self.method not in ("linear", "cubic"):
            raise ValueError(f"Sampled.method must be 'linear' or 'cubic', got {self.method!r}")
        ts = concrete_value(self.times)
        vs = concrete_value(self.values)
        if ts is None or vs is None or ts.dtype == object or vs.dtype == object:
            return
        if ts.ndim != 1 or ts.shape != vs.shape or ts.size < 2:
            raise ValueError(
                "Sampled.times and Sampled.values must be 1-D of equal length >= 2, got "
                f"shapes {ts.shape} and {vs.shape}"
            )
        bad = np.nonzero(np.diff(ts) <= 0)[0]
        if bad.size:
            raise ValueError(f"Sampled.times must be strictly increasing (row {int(bad[0]) + 1})")
        if not (np.all(np.isfinite(ts)) and np.all(np.isfinite(vs))):
            raise ValueError("Sampled.times and Sampled.values must be finite")

    @compiled
    def __call__(self, t):
        t = jnp.clip(jnp.asarray(t), self.times[0], self.times[-1])
        if self.method == "linear":
            return jnp.interp(t, self.times, self.values)
        ts = jnp.asarray(self.times)
        coeffs = diffrax.backward_hermite_coefficients(ts, jnp.asarray(self.values)[:, None])
        interp = diffrax.CubicInterpolation(ts, coeffs)
        return jnp.vectorize(lambda s: interp.evaluate(s)[0])(t)

    def padded(self, n: int) -> Sampled:
        """The same signal with ``n`` samples: the last value repeated at later times (the
        last interval's spacing), so runs of different lengths share one shape (one
        compiled solve for all of them). Unchanged on ``[times[0], times[-1]]``."""
        ts, vs = np.asarray(self.times, np.float64), np.asarray(self.values, np.float64)
        k = n - ts.shape[0]
        if k < 0:
            raise ValueError(f"cannot pad {ts.shape[0]} samples to {n}")
        if k == 0:
            return self
        dt = ts[-1] - ts[-2]
        ts = np.concatenate([ts, ts[-1] + dt * np.arange(1, k + 1)])
        vs = np.concatenate([vs, np.full(k, vs[-1])])
        return Sampled(times=ts, values=vs, method=self.method)

    def breakpoints(self):
        if self.method == "linear":
            # Only the samples where the slope changes are kinks: a piecewise-linear input
            # logged at a fine rate (a trapezoid) then costs steps at its corners only. The
            # array keeps its static shape: a sample that is no kink repeats the kink before
            # it (the step-size controller clips to the next time past the current one).
            ts, vs = jnp.asarray(self.times), jnp.asarray(self.values)
            slope = jnp.diff(vs) / jnp.diff(ts)
            bend = jnp.abs(jnp.diff(slope))
            tol = 1e-9 * (jnp.max(jnp.abs(slope)) + 1e-300)
            kink = jnp.concatenate([jnp.ones(1, bool), bend > tol, jnp.ones(1, bool)])
            return jax.lax.cummax(jnp.where(kink, ts, ts[0]))
        # C1 inside; the slope drops to zero where the signal is held beyond the ends.
        ts = jnp.asarray(self.times)
        return jnp.stack([ts[0], ts[-1]])
