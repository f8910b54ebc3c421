"""Road profiles for the ride models: a smooth road and ISO 8608 random roads.

A road here is two tracks, right (index 0) and left (index 1), each a height profile
``h(x)`` (m) along the world ``x`` axis (m). Every road is an ``eqx.Module`` whose arrays
are leaves, so realisations can be stacked and vmapped, and its height and slope are
smooth (C-infinity) functions of ``x``, so solver steps and gradients see no kinks.

**ISO 8608.** The displacement PSD of a road class is
``G_d(n) = G_d(n0) (n / n0)**(-w)`` with the spatial frequency ``n`` in cycles/m,
``n0 = 0.1`` cycles/m and waviness ``w = 2``. The classes A..H have the geometric-mean
``G_d(n0)`` of :data:`ISO8608_GD0` (16e-6 m^3 for A, times 4 per class). A track is
generated as a sum of sinusoids,

``h(x) = s(x) sum_k A_k cos(2 pi n_k x + phi_k)``,  ``A_k = sqrt(2 G_d(n_k) dn_k)``,

with ``n_k`` log-spaced over ``[n_min, n_max]`` (each jittered inside its bin, so the
profile has no period), ``dn_k`` the bin width and ``phi_k`` uniform phases. The variance
is then ``sum A_k**2 / 2 = integral G_d dn`` over the band. Left and right tracks draw
independent frequencies and phases, so they are uncorrelated. ``s(x)`` is a smooth fade-in
over ``fade_in`` metres from ``x = start`` (level before), so a run that starts from
static equilibrium on the level does not start with a step.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxslip._compiled import compiled
from jaxslip._fields import ScalarLike, check_positive, param

__all__ = [
    "AbstractRoad",
    "FlatRoad",
    "SumOfSinesRoad",
    "ISO8608_GD0",
    "ISO8608_N0",
    "iso8608_road",
    "smooth_road",
]

ISO8608_N0 = 0.1
"""Reference spatial frequency of ISO 8608, cycles/m."""

ISO8608_GD0: dict[str, float] = {c: 16e-6 * 4.0**i for i, c in enumerate("ABCDEFGH")}
"""Geometric-mean ``G_d(n0)`` of the ISO 8608 classes, m^3 (m^2 per cycle/m)."""


class AbstractRoad(eqx.Module):
    """Two height profiles ``h(x)``: track 0 (right wheels) and track 1 (left wheels)."""

    @abc.abstractmethod
    def height(self, x: ArrayLike, track: ArrayLike) -> Float[Array, ...]:
        """Height of the road surface, m, at world ``x`` (m) on ``track`` (0 or 1)."""

    @compiled
    def height_and_slope(
        self, x: ArrayLike, track: ArrayLike
    ) -> tuple[Float[Array, ...], Float[Array, ...]]:
        """``(h, dh/dx)``: height (m) and slope (dimensionless) at ``x`` on ``track``."""
        x = jnp.asarray(x, dtype=float)
        return jax.jvp(lambda xx: self.height(xx, track), (x,), (jnp.ones_like(x),))


class FlatRoad(AbstractRoad):
    """A smooth, level road: ``h = 0`` on both tracks."""

    @compiled
    def height(self, x, track):
        return jnp.zeros_like(jnp.asarray(x, dtype=float))


class SumOfSinesRoad(AbstractRoad):
    """Two tracks, each a faded-in sum of sinusoids (see the module docstring).

    Fields:
        freqs: spatial frequencies ``n_k``, cycles/m, shape ``(2, K)`` (per track).
        amps: amplitudes ``A_k``, m, shape ``(2, K)``.
        phases: phases ``phi_k``, rad, shape ``(2, K)``.
        fade_in: length of the smooth fade-in, m (> 0).
        start: where the fade-in begins, m: the road is level for ``x <= start`` (default
            2 m, ahead of a vehicle's front wheels standing at ``x = 0``).
        scale: a factor on every amplitude, dimensionless (``0`` gives a smooth road of the
            same structure, so it can be stacked with rough ones).
    """

    freqs: Float[ArrayLike, "2 K"] = param()
    amps: Float[ArrayLike, "2 K"] = param()
    phases: Float[ArrayLike, "2 K"] = param()
    fade_in: ScalarLike = param(5.0)
    start: ScalarLike = param(2.0)
    scale: ScalarLike = param(1.0)

    def __check_init__(self):
        check_positive("SumOfSinesRoad", fade_in=self.fade_in)
        shapes = {np.shape(self.freqs)[-2:], np.shape(self.amps)[-2:], np.shape(self.phases)[-2:]}
        if len(shapes) != 1 or np.shape(self.freqs)[-2] != 2:
            raise ValueError(
                "SumOfSinesRoad.freqs, amps and phases must share one shape (2, K), got "
                f"{np.shape(self.freqs)}, {np.shape(self.amps)}, {np.shape(self.phases)}"
            )

    def _fade(self, x):
        # C-infinity step from 0 (x <= 0) to 1 (x >= fade_in): exp(-1/u) blend.
        u = jnp.clip((x - self.start) / self.fade_in, 0.0, 1.0)

        def bump(v):
            pos = v > 0
            return jnp.where(pos, jnp.exp(-1.0 / jnp.where(pos, v, 1.0)), 0.0)

        a, b = bump(u), bump(1.0 - u)
        return a / (a + b)

    @compiled
    def height(self, x, track):
        x = jnp.asarray(x, dtype=float)
        track = jnp.asarray(track)
        f = jnp.take(jnp.asarray(self.freqs), track, axis=0)
        a = jnp.take(jnp.asarray(self.amps), track, axis=0)
        p = jnp.take(jnp.asarray(self.phases), track, axis=0)
        wave = jnp.sum(a * jnp.cos(2.0 * jnp.pi * f * x[..., None] + p), axis=-1)
        return self.scale * self._fade(x) * wave


def iso8608_road(
    road_class: str = "C",
    seed: int = 0,
    *,
    num_waves: int = 96,
    n_min: float = 0.011,
    n_max: float = 2.83,
    waviness: float = 2.0,
    fade_in: float = 5.0,
    start: float = 2.0,
    gd0: float | None = None,
) -> SumOfSinesRoad:
    """A random ISO 8608 road, reproducible from ``seed``.

    Arguments:
        road_class: ``"A"`` .. ``"H"`` (geometric-mean ``G_d(n0)`` of the class).
        seed: random seed (NumPy ``default_rng``); the same seed gives the same road.
        num_waves: sinusoids per track ``K`` (>= 4).
        n_min, n_max: band of spatial frequencies, cycles/m (default: wavelengths from about
            90 m down to 0.35 m, the order of a tire's contact length, below which the
            tire filters the road out).
        waviness: PSD exponent ``w`` (ISO 8608: 2).
        fade_in: smooth fade-in length, m.
        start: the road is level before ``x = start``, m.
        gd0: ``G_d(n0)``, m^3, overriding the class's value.

    Returns:
        A :class:`SumOfSinesRoad` with uncorrelated tracks.
    """
    if gd0 is None:
        key = str(road_class).upper()
        if key not in ISO8608_GD0:
            raise ValueError(
                f"road_class must be one of {', '.join(ISO8608_GD0)} (ISO 8608), got {road_class!r}"
            )
        gd0 = ISO8608_GD0[key]
    if not (isinstance(num_waves, int) and num_waves >= 4):
        raise ValueError(f"num_waves must be an integer >= 4, got {num_waves!r}")
    if not (0 < n_min < n_max):
        raise ValueError(f"need 0 < n_min < n_max (cycles/m), got {n_min!r}, {n_max!r}")
    if not (np.isfinite(gd0) and gd0 >= 0):
        raise ValueError(f"gd0 must be finite and >= 0 (m^3), got {gd0!r}")
    rng = np.random.default_rng(seed)
    edges = np.geomspace(n_min, n_max, num_waves + 1)
    width = np.diff(edges)
    freqs = edges[:-1] + width * rng.uniform(size=(2, num_waves))
    amps = np.sqrt(2.0 * gd0 * (freqs / ISO8608_N0) ** (-waviness) * width)
    phases = rng.uniform(0.0, 2.0 * np.pi, size=(2, num_waves))
    return SumOfSinesRoad(freqs=freqs, amps=amps, phases=phases, fade_in=fade_in, start=start)


def smooth_road(num_waves: int = 96, fade_in: float = 5.0, start: float = 2.0) -> SumOfSinesRoad:
    """A level road with the structure of :func:`iso8608_road` (zero amplitudes), so it can
    be stacked and vmapped together with rough roads."""
    road = iso8608_road("A", 0, num_waves=num_waves, fade_in=fade_in, start=start)
    return eqx.tree_at(lambda r: r.scale, road, np.float64(0.0))
