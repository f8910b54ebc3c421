"""Reference trajectories: pure functions of time with their derivatives.

A reference gives the desired Cartesian pose ``X_d(t) = (x, y, psi)`` (m, m, rad) and its
first two time derivatives, as needed by the controllers of eq. (14)-(16) of Balakrishna &
Ghosal. Subclasses implement :meth:`AbstractReference.pose`; the derivatives default to
forward-mode autodiff of it (exact, no finite differences), and closed forms override them
where they are simple.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxslip._fields import ScalarLike, check_positive, concrete_value, param
from jaxslip._registry import Registry

__all__ = [
    "AbstractReference",
    "StraightLine",
    "Circle",
    "FigureEight",
    "SplinePath",
    "REFERENCES",
]

REFERENCES: Registry[type[AbstractReference]] = Registry("reference trajectory")


class AbstractReference(eqx.Module):
    """A desired pose as a function of time."""

    @abc.abstractmethod
    def pose(self, t: ArrayLike) -> Float[Array, 3]:
        """Desired ``(x, y, psi)`` at time ``t`` (s), in (m, m, rad)."""

    def __call__(self, t: ArrayLike) -> tuple[Float[Array, 3], Float[Array, 3], Float[Array, 3]]:
        """``(X_d, Xdot_d, Xddot_d)`` at time ``t``: pose (m, m, rad), its rate (m/s, m/s,
        rad/s) and acceleration (m/s^2, m/s^2, rad/s^2)."""
        t = jnp.asarray(t, dtype=float)

        def vel(s):
            return jax.jvp(self.pose, (s,), (jnp.ones_like(s),))

        (x, v), (_, a) = jax.jvp(vel, (t,), (jnp.ones_like(t),))
        return x, v, a


@REFERENCES.register("line")
class StraightLine(AbstractReference):
    """Uniform motion along a straight line, heading held fixed.

    Fields:
        start: ``(x, y)`` at ``t = 0``, m.
        velocity: ``(vx, vy)``, m/s.
        heading: desired ``psi``, rad.
    """

    start: Float[ArrayLike, 2] = param((0.0, 0.0))
    velocity: Float[ArrayLike, 2] = param((0.2, 0.0))
    heading: ScalarLike = param(0.0)

    def pose(self, t):
        xy = jnp.asarray(self.start) + jnp.asarray(self.velocity) * t
        return jnp.concatenate([xy, jnp.reshape(self.heading + 0.0 * t, (1,))])

    def __call__(self, t):
        t = jnp.asarray(t, dtype=float)
        v = jnp.concatenate([jnp.asarray(self.velocity) + 0.0 * t, jnp.zeros(1)])
        return self.pose(t), v, jnp.zeros(3)


@REFERENCES.register("circle")
class Circle(AbstractReference):
    """Uniform motion on a circle.

    ``x = c_x + R cos(phi)``, ``y = c_y + R sin(phi)``, ``phi = phase + 2 pi t / period``.

    Fields:
        radius: ``R``, m (> 0). Table I: 2 m.
        center: ``(c_x, c_y)``, m. Table I: the origin.
        period: lap time, s (> 0; negative laps clockwise is not supported, use ``phase``).
            Not given in the paper.
        phase: polar angle at ``t = 0``, rad.
        heading: ``"fixed"`` (``psi_d = heading_offset``) or ``"tangent"`` (``psi_d`` follows
            the direction of travel plus ``heading_offset``). Static.
        heading_offset: rad.
    """

    radius: ScalarLike = param(2.0)
    center: Float[ArrayLike, 2] = param((0.0, 0.0))
    period: ScalarLike = param(20.0)
    phase: ScalarLike = param(0.0)
    heading_offset: ScalarLike = param(0.0)
    heading: str = eqx.field(default="fixed", static=True)

    def __check_init__(self):
        check_positive("Circle", radius=self.radius, period=self.period)
        if self.heading not in ("fixed", "tangent"):
            raise ValueError(f"Circle.heading must be 'fixed' or 'tangent', got {self.heading!r}")

    def _angle(self, t):
        w = 2.0 * jnp.pi / self.period
        return self.phase + w * t, w

    def pose(self, t):
        phi, _ = self._angle(t)
        c = jnp.asarray(self.center)
        psi = self.heading_offset + (phi + jnp.pi / 2 if self.heading == "tangent" else 0.0 * phi)
        return jnp.stack(
            [c[0] + self.radius * jnp.cos(phi), c[1] + self.radius * jnp.sin(phi), psi]
        )

    def __call__(self, t):
        t = jnp.asarray(t, dtype=float)
        phi, w = self._angle(t)
        R = self.radius
        c, s = jnp.cos(phi), jnp.sin(phi)
        wpsi = w if self.heading == "tangent" else 0.0 * w
        vel = jnp.stack([-R * w * s, R * w * c, wpsi])
        acc = jnp.stack([-R * w**2 * c, -R * w**2 * s, 0.0 * w])
        return self.pose(t), vel, acc


@REFERENCES.register("figure_eight")
class FigureEight(AbstractReference):
    """A Lissajous figure-eight (Gerono lemniscate), heading held fixed.

    ``x = c_x + a sin(w t)``, ``y = c_y + a sin(w t) cos(w t)``, ``w = 2 pi / period``.

    Fields:
        size: ``a``, m (> 0).
        center: ``(c_x, c_y)``, m.
        period: time for one figure, s (> 0).
        heading: desired ``psi``, rad.
    """

    size: ScalarLike = param(1.5)
    center: Float[ArrayLike, 2] = param((0.0, 0.0))
    period: ScalarLike = param(30.0)
    heading: ScalarLike = param(0.0)

    def __check_init__(self):
        check_positive("FigureEight", size=self.size, period=self.period)

    def pose(self, t):
        w = 2.0 * jnp.pi / self.period
        s = jnp.sin(w * t)
        c = jnp.asarray(self.center)
        return jnp.stack(
            [c[0] + self.size * s, c[1] + self.size * s * jnp.cos(w * t), self.heading + 0.0 * t]
        )


@REFERENCES.register("spline")
class SplinePath(AbstractReference):
    """A path through waypoints at given times, interpolated by a natural cubic spline (C2,
    so the desired acceleration is continuous). Held at the last waypoint after the end.

    Fields:
        times: waypoint times, s, shape ``(n,)``, strictly increasing, ``n >= 3``.
        points: waypoints, shape ``(n, 2)`` (``x, y`` in m, heading 0) or ``(n, 3)``
            (with ``psi`` in rad).
    """

    times: Float[ArrayLike, " n"] = param()
    points: Float[ArrayLike, "n d"] = param()

    def __check_init__(self):
        ts = concrete_value(self.times)
        ps = concrete_value(self.points)
        if ts is None or ps is None or ts.dtype == object or ps.dtype == object:
            return
        if ts.ndim != 1 or ts.size < 3:
            raise ValueError(f"SplinePath.times must be 1-D with >= 3 entries, got {ts.shape}")
        if ps.ndim != 2 or ps.shape[0] != ts.size or ps.shape[1] not in (2, 3):
            raise ValueError(
                f"SplinePath.points must have shape ({ts.size}, 2) or ({ts.size}, 3), "
                f"got {ps.shape}"
            )
        if ts.size > 1 and not (ts[1:] > ts[:-1]).all():
            raise ValueError("SplinePath.times must be strictly increasing")

    def _second_derivatives(self):
        # Natural cubic spline: solve the tridiagonal system for the knot curvatures.
        t = jnp.asarray(self.times)
        p = jnp.asarray(self.points)
        h = jnp.diff(t)
        n = t.shape[0]
        A = jnp.zeros((n, n))
        rhs = jnp.zeros((n, p.shape[1]))
        A = A.at[0, 0].set(1.0).at[n - 1, n - 1].set(1.0)
        i = jnp.arange(1, n - 1)
        A = A.at[i, i - 1].set(h[:-1]).at[i, i].set(2.0 * (h[:-1] + h[1:])).at[i, i + 1].set(h[1:])
        slopes = jnp.diff(p, axis=0) / h[:, None]
        rhs = rhs.at[1:-1].set(6.0 * (slopes[1:] - slopes[:-1]))
        return jnp.linalg.solve(A, rhs)

    def pose(self, t):
        t_k = jnp.asarray(self.times)
        p = jnp.asarray(self.points)
        m = self._second_derivatives()
        tc = jnp.clip(t, t_k[0], t_k[-1])
        k = jnp.clip(jnp.searchsorted(t_k, tc, side="right") - 1, 0, t_k.shape[0] - 2)
        h = t_k[k + 1] - t_k[k]
        a = (t_k[k + 1] - tc) / h
        b = (tc - t_k[k]) / h
        val = a * p[k] + b * p[k + 1] + ((a**3 - a) * m[k] + (b**3 - b) * m[k + 1]) * h**2 / 6.0
        if p.shape[1] == 2:
            val = jnp.concatenate([val, jnp.zeros(1)])
        return val
