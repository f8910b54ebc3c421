"""Gradient-safe elementary functions.

Slip is a ratio of speeds and is singular when the wheel stands still. Every division
and norm that can meet a zero in jaxslip goes through one of these helpers, so that
values *and* reverse-mode gradients stay finite (and ``jax_debug_nans`` stays quiet).

The two tools used are

* **smooth regularisation** – ``smooth_abs(x, eps) = sqrt(x**2 + eps**2)``, which is
  C-infinity, never below ``eps`` and equal to ``|x|`` to relative order
  ``(eps/x)**2``;
* **the double-``where`` trick** – a plain ``jnp.where(x == 0, a, f(x))`` still
  differentiates ``f`` at the masked point and produces ``0 * inf = nan`` in the
  cotangent; feeding ``f`` a safe dummy value at masked points avoids that.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

__all__ = ["safe_div", "safe_norm", "safe_sqrt", "smooth_abs", "smooth_sign", "ramp", "smooth_ramp"]


def smooth_abs(x: ArrayLike, eps: ArrayLike) -> Float[Array, ...]:
    """``sqrt(x**2 + eps**2)``: a C-infinity stand-in for ``|x|`` bounded below by ``eps``.

    Units are those of ``x``; ``eps`` must have the same units and be positive.
    """
    x = jnp.asarray(x)
    return jnp.sqrt(x * x + jnp.asarray(eps) ** 2)


def smooth_sign(x: ArrayLike, eps: ArrayLike) -> Float[Array, ...]:
    """``x / sqrt(x**2 + eps**2)``: a C-infinity sign function, ``0`` at ``x = 0``."""
    x = jnp.asarray(x)
    return x / smooth_abs(x, eps)


def safe_div(num: ArrayLike, den: ArrayLike, fill: ArrayLike = 0.0) -> Float[Array, ...]:
    """``num / den``, with ``fill`` where ``den == 0``, and finite gradients everywhere.

    Uses the double-``where`` trick: the division is evaluated on a dummy denominator
    of one at the masked points, so the masked branch contributes a zero cotangent
    rather than ``nan``.
    """
    num = jnp.asarray(num)
    den = jnp.asarray(den)
    zero = den == 0
    safe_den = jnp.where(zero, jnp.ones_like(den), den)
    return jnp.where(zero, jnp.asarray(fill, dtype=jnp.result_type(num, den)), num / safe_den)


def safe_norm(x: ArrayLike, axis: int = -1, eps: ArrayLike = 0.0) -> Float[Array, ...]:
    """Euclidean norm along ``axis`` whose gradient at the origin is ``0`` instead of ``nan``.

    With ``eps > 0`` it returns the regularised ``sqrt(|x|**2 + eps**2)`` instead.
    """
    x = jnp.asarray(x)
    sq = jnp.sum(x * x, axis=axis) + jnp.asarray(eps) ** 2
    zero = sq == 0
    safe_sq = jnp.where(zero, jnp.ones_like(sq), sq)
    return jnp.where(zero, jnp.zeros_like(sq), jnp.sqrt(safe_sq))


def safe_sqrt(x: ArrayLike) -> Float[Array, ...]:
    """``sqrt(x)`` for ``x >= 0`` whose gradient at ``x = 0`` is ``0`` instead of ``inf``
    (an RMS of an all-zero signal, say), by the double-``where`` trick."""
    x = jnp.asarray(x)
    zero = x <= 0
    return jnp.where(zero, jnp.zeros_like(x), jnp.sqrt(jnp.where(zero, jnp.ones_like(x), x)))


def ramp(x: ArrayLike) -> Float[Array, ...]:
    """``max(x, 0)``, the building block of piecewise-linear curves."""
    return jnp.maximum(jnp.asarray(x), 0.0)


def smooth_ramp(x: ArrayLike, width: ArrayLike) -> Float[Array, ...]:
    """C1 quadratic smoothing of ``max(x, 0)`` over ``|x| < width``.

    Equal to ``max(x, 0)`` outside ``[-width, width]``, and to ``(x + width)**2 / (4 width)``
    inside: continuous with a continuous first derivative, and at most ``width / 4`` away
    from the ramp (at ``x = 0``). ``width`` has the units of ``x`` and must be positive.
    """
    x = jnp.asarray(x)
    w = jnp.asarray(width)
    inside = jnp.abs(x) < w
    # Double where: keep the quadratic branch finite even where it is not selected.
    w_safe = jnp.where(w > 0, w, 1.0)
    quad = (x + w_safe) ** 2 / (4.0 * w_safe)
    return jnp.where(inside, quad, jnp.maximum(x, 0.0))
