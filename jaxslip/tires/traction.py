"""Traction (adhesion) curves: the adhesion coefficient ``mu`` as a function of slip.

Every curve is an :class:`AbstractTractionCurve`: an ``eqx.Module`` whose parameters are
array leaves and whose ``__call__(slip)`` returns ``mu`` elementwise. Any vehicle model
takes any curve. Curves are registered by name in :data:`TRACTION_CURVES` for the
configuration layer.

Slip and ``mu`` are dimensionless; the traction force is ``F = mu(slip) N`` (eq. (4) of
Balakrishna & Ghosal, eq. (15) of the loader paper) with ``N`` the normal load in N.

All curves are odd in slip (up to the Magic Formula's optional shifts), so driving and
braking are mirror images.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxslip._compiled import compiled
from jaxslip._fields import (
    ScalarLike,
    check_in_closed_range,
    check_in_range,
    check_positive,
    concrete_value,
    param,
)
from jaxslip._numerics import ramp, safe_div, safe_norm, smooth_ramp
from jaxslip._registry import Registry

__all__ = [
    "AbstractTractionCurve",
    "PiecewiseLinear",
    "SmoothPiecewiseLinear",
    "BiParametric",
    "MagicFormula",
    "Burckhardt",
    "Dugoff",
    "TRACTION_CURVES",
    "BURCKHARDT_SURFACES",
]

TRACTION_CURVES: Registry[type[AbstractTractionCurve]] = Registry("traction curve")

_PEAK_GRID = 4001


class AbstractTractionCurve(eqx.Module):
    """Interface of a traction curve.

    Subclasses implement :meth:`__call__`. :meth:`combined` (combined longitudinal and
    lateral slip) and :meth:`peak` have generic defaults that curves may override with
    closed forms.
    """

    @abc.abstractmethod
    def __call__(self, slip: ArrayLike) -> Float[Array, ...]:
        """Adhesion coefficient ``mu`` (dimensionless) at longitudinal ``slip``, elementwise."""

    @compiled
    def combined(
        self, slip_long: ArrayLike, slip_lat: ArrayLike
    ) -> tuple[Float[Array, ...], Float[Array, ...]]:
        """Longitudinal and lateral adhesion coefficients under combined slip.

        Default: the isotropic similarity method. The curve is evaluated at the combined
        slip magnitude ``s = |(s_x, s_y)|`` and the resulting ``mu(s)`` is directed along the
        slip vector, so ``mu_x**2 + mu_y**2 <= max mu**2`` (a friction circle).
        """
        sx = jnp.asarray(slip_long)
        sy = jnp.asarray(slip_lat)
        s = safe_norm(jnp.stack(jnp.broadcast_arrays(sx, sy), axis=-1), axis=-1)
        # mu(s)/s, with its limit mu'(0) at s = 0 (double where keeps the gradient finite).
        slope0 = jax.jvp(self, (jnp.zeros(()),), (jnp.ones(()),))[1]
        pos = s > 0
        s_safe = jnp.where(pos, s, 1.0)
        g = jnp.where(pos, self(s_safe) / s_safe, slope0)
        return sx * g, sy * g

    def peak(self) -> tuple[Float[Array, ""], Float[Array, ""]]:
        """``(slip_at_peak, mu_at_peak)`` on ``0 <= slip <= 1``.

        Default: a dense grid with a parabolic refinement (relative accuracy ~1e-7 for a
        smooth peak). Curves with a closed form override it.
        """
        s = jnp.linspace(0.0, 1.0, _PEAK_GRID)
        mu = self(s)
        i = jnp.clip(jnp.argmax(mu), 1, _PEAK_GRID - 2)
        h = s[1] - s[0]
        m0, m1, m2 = mu[i - 1], mu[i], mu[i + 1]
        den = m0 - 2.0 * m1 + m2
        shift = jnp.clip(safe_div(0.5 * (m0 - m2), den), -1.0, 1.0)
        s_peak = jnp.clip(s[i] + shift * h, 0.0, 1.0)
        return s_peak, self(s_peak)


@TRACTION_CURVES.register("piecewise_linear")
class PiecewiseLinear(AbstractTractionCurve):
    """The piecewise-linear curve of Balakrishna & Ghosal, eq. (23).

    ``mu`` rises linearly from the origin to ``+-mu_peak`` at ``+-lambda_peak``, then falls
    linearly to ``+-full_slip_ratio * mu_peak`` at ``+-1`` (and stays there beyond, which
    only slips that are not bounded by one, such as eq. (16) of the loader paper, reach).

    Fields:
        mu_peak: peak adhesion coefficient, dimensionless (> 0).
        lambda_peak: slip at the peak, dimensionless, in (0, 1); the paper uses 0.15.
        full_slip_ratio: ``mu(1) / mu_peak``, dimensionless, in ``[0, 1]`` (so that the peak
            is at ``lambda_peak``); the paper uses 0.66.

    It has kinks at the peak, so gradients of solves through it converge slowly with
    tolerance; :class:`SmoothPiecewiseLinear` is its C1 variant.
    """

    mu_peak: ScalarLike = param()
    lambda_peak: ScalarLike = param(0.15)
    full_slip_ratio: ScalarLike = param(0.66)

    def __check_init__(self):
        name = type(self).__name__
        check_positive(name, mu_peak=self.mu_peak)
        check_in_range(name, "lambda_peak", self.lambda_peak, 0.0, 1.0)
        check_in_closed_range(name, "full_slip_ratio", self.full_slip_ratio, 0.0, 1.0)

    def _slopes(self):
        a = self.mu_peak / self.lambda_peak  # rising slope, eq. (23) first line
        b = (1.0 - self.full_slip_ratio) * self.mu_peak / (1.0 - self.lambda_peak)  # falling
        return a, b

    def _evaluate(self, slip, h):
        lam = jnp.asarray(slip)
        a, b = self._slopes()
        lp = self.lambda_peak
        # Sum of ramps: odd in lambda, equal to eq. (23) on each of its three pieces.
        return a * lam - (a + b) * (h(lam - lp) - h(-lam - lp)) + b * (h(lam - 1.0) - h(-lam - 1.0))

    @compiled
    def __call__(self, slip: ArrayLike) -> Float[Array, ...]:
        return self._evaluate(slip, ramp)  # eq. (23)

    def peak(self):
        return jnp.asarray(self.lambda_peak), jnp.asarray(self.mu_peak)


@TRACTION_CURVES.register("smooth_piecewise_linear")
class SmoothPiecewiseLinear(AbstractTractionCurve):
    """C1 variant of eq. (23): each kink is replaced by a quadratic blend of half-width ``width``.

    Identical to :class:`PiecewiseLinear` outside ``|slip -+ lambda_peak| < width`` and
    ``|slip -+ 1| < width``; inside, the kink becomes a parabola tangent to both lines. The
    largest difference from eq. (23) is at the peak, ``(a + b) width / 4`` with ``a`` and
    ``b`` the rising and falling slopes, so it converges to eq. (23) linearly in ``width``.

    Fields:
        mu_peak, lambda_peak, full_slip_ratio: as :class:`PiecewiseLinear`.
        width: smoothing half-width in slip, dimensionless, in
            ``(0, min(lambda_peak, (1 - lambda_peak) / 2)]``, so that the blends of
            neighbouring kinks (at ``-lambda_peak``, ``lambda_peak`` and ``1``) do not overlap,
            which the error bound above and :meth:`peak` rely on.
    """

    mu_peak: ScalarLike = param()
    lambda_peak: ScalarLike = param(0.15)
    full_slip_ratio: ScalarLike = param(0.66)
    width: ScalarLike = param(0.03)

    def __check_init__(self):
        name = type(self).__name__
        check_positive(name, mu_peak=self.mu_peak, width=self.width)
        check_in_range(name, "lambda_peak", self.lambda_peak, 0.0, 1.0)
        check_in_closed_range(name, "full_slip_ratio", self.full_slip_ratio, 0.0, 1.0)
        lp = concrete_value(self.lambda_peak)
        if lp is not None and lp.dtype != object:
            hi = np.minimum(lp, 0.5 * (1.0 - lp))
            check_in_closed_range(name, "width", self.width, 0.0, hi)

    def _as_piecewise(self) -> PiecewiseLinear:
        return PiecewiseLinear(self.mu_peak, self.lambda_peak, self.full_slip_ratio)

    @compiled
    def __call__(self, slip: ArrayLike) -> Float[Array, ...]:
        return self._as_piecewise()._evaluate(slip, lambda x: smooth_ramp(x, self.width))

    def peak(self):
        # The blend's maximum: where the parabola's slope a - (a+b)(x+w)/(2w) vanishes.
        a, b = self._as_piecewise()._slopes()
        w = self.width
        s_peak = self.lambda_peak - w + 2.0 * w * a / (a + b)
        return s_peak, self(s_peak)


@TRACTION_CURVES.register("bi_parametric")
class BiParametric(AbstractTractionCurve):
    """The loader paper's bi-parametric curve, eq. (17)-(18).

    ``mu(S) = mu_1 S / (mu_2 + |S|)**2`` with ``mu_1 = 4 mu_max S_kr`` and ``mu_2 = S_kr``,
    so the peak is ``mu_max`` at ``S = S_kr``.

    Fields:
        mu_max: peak adhesion coefficient, dimensionless (> 0).
        s_kr: critical slip at the peak, dimensionless (> 0).
    """

    mu_max: ScalarLike = param()
    s_kr: ScalarLike = param(0.15)

    def __check_init__(self):
        check_positive(type(self).__name__, mu_max=self.mu_max, s_kr=self.s_kr)

    @compiled
    def __call__(self, slip: ArrayLike) -> Float[Array, ...]:
        s = jnp.asarray(slip)
        mu1 = 4.0 * self.mu_max * self.s_kr  # eq. (18)
        mu2 = self.s_kr
        return mu1 * s / (mu2 + jnp.abs(s)) ** 2  # eq. (17)

    def peak(self):
        return jnp.asarray(self.s_kr), jnp.asarray(self.mu_max)


@TRACTION_CURVES.register("magic_formula")
class MagicFormula(AbstractTractionCurve):
    """Pacejka's Magic Formula, normalised by the load.

    ``mu(s) = D sin(C arctan(B x - E (B x - arctan(B x)))) + S_v`` with ``x = s + S_h``.

    Fields:
        B: stiffness factor, dimensionless (> 0).
        C: shape factor, dimensionless (typically 1.3-1.9 longitudinally).
        D: peak factor (the peak ``mu``), dimensionless (> 0).
        E: curvature factor, dimensionless (<= 1).
        shift_h: horizontal shift ``S_h`` in slip, dimensionless.
        shift_v: vertical shift ``S_v`` in ``mu``, dimensionless.
    """

    B: ScalarLike = param(10.0)
    C: ScalarLike = param(1.9)
    D: ScalarLike = param(1.0)
    E: ScalarLike = param(0.97)
    shift_h: ScalarLike = param(0.0)
    shift_v: ScalarLike = param(0.0)

    def __check_init__(self):
        check_positive(type(self).__name__, B=self.B, C=self.C, D=self.D)

    @compiled
    def __call__(self, slip: ArrayLike) -> Float[Array, ...]:
        x = jnp.asarray(slip) + self.shift_h
        bx = self.B * x
        return self.D * jnp.sin(self.C * jnp.arctan(bx - self.E * (bx - jnp.arctan(bx)))) + (
            self.shift_v
        )


BURCKHARDT_SURFACES: dict[str, tuple[float, float, float]] = {
    # (c1, c2, c3), Burckhardt (1993) as tabulated by Kiencke & Nielsen, "Automotive
    # Control Systems" (2005), Table 7.2.
    "dry_asphalt": (1.2801, 23.99, 0.52),
    "wet_asphalt": (0.857, 33.822, 0.347),
    "dry_concrete": (1.1973, 25.168, 0.5373),
    "dry_cobblestone": (1.3713, 6.4565, 0.6691),
    "wet_cobblestone": (0.4004, 33.708, 0.1204),
    "snow": (0.1946, 94.129, 0.0646),
    "ice": (0.05, 306.39, 0.0),
}


@TRACTION_CURVES.register("burckhardt")
class Burckhardt(AbstractTractionCurve):
    """Burckhardt's curve: ``mu(s) = sign(s) (c1 (1 - exp(-c2 |s|)) - c3 |s|)``.

    Fields:
        c1: asymptotic adhesion, dimensionless (> 0).
        c2: rate of the exponential rise, dimensionless (> 0).
        c3: linear decline past the peak, dimensionless (>= 0).

    :meth:`from_surface` builds it from the classic surface table
    :data:`BURCKHARDT_SURFACES`.
    """

    c1: ScalarLike = param(1.2801)
    c2: ScalarLike = param(23.99)
    c3: ScalarLike = param(0.52)

    def __check_init__(self):
        check_positive(type(self).__name__, c1=self.c1, c2=self.c2)

    @classmethod
    def from_surface(cls, surface: str) -> Burckhardt:
        """The curve of a named surface (see :data:`BURCKHARDT_SURFACES`)."""
        try:
            return cls(*BURCKHARDT_SURFACES[surface])
        except KeyError:
            allowed = ", ".join(sorted(BURCKHARDT_SURFACES))
            raise ValueError(f"unknown surface {surface!r}; allowed: {allowed}") from None

    @compiled
    def __call__(self, slip: ArrayLike) -> Float[Array, ...]:
        s = jnp.asarray(slip)
        u = jnp.abs(s)
        # Written as s * (1 - exp(-c2 u)) / u so that it is odd without sign(s), whose
        # zero derivative would lose the slope c1 c2 - c3 at the origin.
        pos = u > 0
        u_safe = jnp.where(pos, u, 1.0)
        phi = jnp.where(pos, -jnp.expm1(-self.c2 * u_safe) / u_safe, self.c2)
        return self.c1 * s * phi - self.c3 * s

    def peak(self):
        # d mu/ds = c1 c2 exp(-c2 s) - c3 = 0; monotone (peak at s = 1) when c3 <= c1 c2 e^-c2.
        ratio = safe_div(self.c1 * self.c2, self.c3, fill=jnp.inf)
        s_peak = jnp.clip(jnp.log(jnp.maximum(ratio, 1.0)) / self.c2, 0.0, 1.0)
        return s_peak, self(s_peak)


@TRACTION_CURVES.register("dugoff")
class Dugoff(AbstractTractionCurve):
    """Dugoff's combined-slip model (friction ellipse, ``lambda``-saturation form).

    In the loader paper's slips (``S_x`` of eq. (16), ``S_z`` of eq. (19)), Dugoff's forces
    divided by the load read

    ``mu_x = c_x S_x f(L)``, ``mu_z = c_z S_z f(L)``,
    ``L = mu / (2 sqrt((c_x S_x)**2 + (c_z S_z)**2))``,
    ``f(L) = L (2 - L)`` for ``L < 1`` and ``1`` otherwise,

    which is the usual form ``F_x = C_x kappa / (1 + kappa) f``, ``F_y = C_y tan(alpha) /
    (1 + kappa) f`` with ``kappa / (1 + kappa) = S_x`` and ``tan(alpha) / (1 + kappa) = S_z``.
    ``f`` is C1 at ``L = 1``. Below saturation (``L >= 1``) the force is linear in slip;
    saturated, the resultant has magnitude ``mu (1 - L / 2)``: inside the friction circle of
    radius ``mu``, which it approaches as the slip grows (``L -> 0``).

    Fields:
        mu: friction coefficient, dimensionless (> 0).
        cx: longitudinal slip stiffness per unit load, ``C_x / N``, dimensionless (> 0).
        cy: lateral (cornering) stiffness per unit load, ``C_y / N``, per unit slip (> 0).
    """

    mu: ScalarLike = param()
    cx: ScalarLike = param(10.0)
    cy: ScalarLike = param(8.0)

    def __check_init__(self):
        check_positive(type(self).__name__, mu=self.mu, cx=self.cx, cy=self.cy)

    @compiled
    def combined(self, slip_long: ArrayLike, slip_lat: ArrayLike):
        sx = jnp.asarray(slip_long)
        sy = jnp.asarray(slip_lat)
        ax, ay = jnp.broadcast_arrays(self.cx * sx, self.cy * sy)
        den = 2.0 * safe_norm(jnp.stack([ax, ay], axis=-1), axis=-1)
        big = den <= self.mu  # L >= 1, including den = 0
        den_safe = jnp.where(big, 1.0, den)
        L = jnp.where(big, 1.0, self.mu / den_safe)
        f = jnp.where(big, 1.0, L * (2.0 - L))
        return ax * f, ay * f

    @compiled
    def __call__(self, slip: ArrayLike) -> Float[Array, ...]:
        return self.combined(slip, jnp.zeros_like(jnp.asarray(slip)))[0]

    def peak(self):
        # Pure longitudinal: mu_x = mu - mu^2 / (4 cx |S|) once saturated, rising to S = 1.
        s = jnp.asarray(1.0)
        return s, self(s)
