"""The sonar ring, the world and the exact first-arrival geometry: each sensor's range and
the critical paths ``x -> y`` of crosstalk (see :mod:`jaxslip.sensing.sonar`)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxslip._compiled import compiled
from jaxslip._fields import ScalarLike, check_positive, concrete_value, param

__all__ = [
    "SPEED_OF_SOUND",
    "SonarRing",
    "World",
    "segment_path_length",
    "circle_cone_range",
    "true_ranges",
    "critical_paths",
]

SPEED_OF_SOUND = 343.0
"""Speed of sound in air at 20 C, m/s."""

_BIG = 1e6  # m: "no path"; finite so that sums and differences stay free of inf - inf


def _rot(v, a):
    c, s = jnp.cos(a), jnp.sin(a)
    return jnp.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def _cross(a, b):
    return a[0] * b[1] - a[1] * b[0]


def _in_cone(d, u, half):
    """Whether direction ``d`` lies within ``half`` (rad) of the unit vector ``u``."""
    n = jnp.sqrt(jnp.sum(d * d))
    return jnp.dot(d, u) >= n * jnp.cos(half) - 1e-12


# --------------------------------------------------------------------------------------
# Sensor ring and world


class SonarRing(eqx.Module):
    """A ring of ``N`` ultrasonic range sensors (URS) on the robot.

    Fields:
        n_sensors: ``N`` (static; the paper's ring: 24 at 15 degrees).
        ring_radius: distance of the transducers from the robot's centre, m (0.6: the
            omni robot's wheels sit at ``L = 0.5`` m; not in the paper).
        beam_width: full angle of the beam cone, rad (25 degrees, a Polaroid-like value
            wider than the 15-degree spacing so that beams overlap; not in the fragment).
        max_range: range limit, m; sets ``T_wind = 2 max_range / c`` (3 m, a choice).
        speed_of_sound: ``c``, m/s (343).
        echo_threshold: smallest echo amplitude detected, relative to a wall at 1 m
            (dimensionless, 0.02; see the module docstring).
        reference_diameter: circles at least this thick echo like a wall, m (0.1).
        heading_offset: body-frame angle of sensor 0, rad (0).
        walls: how walls reflect (static): ``"specular"`` (default; smooth walls at
            ultrasonic wavelengths: an echo only where the mirror point lies in the beams)
            or ``"diffuse"`` (every wall point in the beam echoes).
    """

    n_sensors: int = eqx.field(static=True, default=24)
    ring_radius: ScalarLike = param(0.6)
    beam_width: ScalarLike = param(np.deg2rad(25.0))
    max_range: ScalarLike = param(3.0)
    speed_of_sound: ScalarLike = param(SPEED_OF_SOUND)
    echo_threshold: ScalarLike = param(0.02)
    reference_diameter: ScalarLike = param(0.1)
    heading_offset: ScalarLike = param(0.0)
    walls: str = eqx.field(static=True, default="specular")

    def __check_init__(self):
        if self.walls not in ("specular", "diffuse"):
            raise ValueError(f"SonarRing.walls must be 'specular' or 'diffuse', got {self.walls!r}")
        if not (isinstance(self.n_sensors, int) and self.n_sensors >= 1):
            raise ValueError(f"SonarRing.n_sensors must be an integer >= 1, got {self.n_sensors}")
        check_positive(
            "SonarRing",
            ring_radius=self.ring_radius,
            max_range=self.max_range,
            speed_of_sound=self.speed_of_sound,
            echo_threshold=self.echo_threshold,
            reference_diameter=self.reference_diameter,
        )
        bw = concrete_value(self.beam_width)
        if bw is not None and not (np.all(bw > 0) and np.all(bw < np.pi)):
            raise ValueError(f"SonarRing.beam_width must lie in (0, pi) rad, got {bw.tolist()}")

    @property
    def T_wind(self) -> Float[Array, ""]:
        """Time window ``T_wind = 2 max_range / c``, s."""
        return 2.0 * self.max_range / self.speed_of_sound

    def sensor_angles(self) -> Float[Array, " N"]:
        """Body-frame pointing angles, rad, shape ``(N,)``."""
        return self.heading_offset + 2.0 * jnp.pi * jnp.arange(self.n_sensors) / self.n_sensors

    def placement(self, pose: Float[ArrayLike, 3]):
        """World positions (m, ``(N, 2)``) and unit pointing directions (``(N, 2)``) of the
        sensors for the robot pose ``(X, Y, psi)`` (m, m, rad)."""
        pose = jnp.asarray(pose)
        a = pose[2] + self.sensor_angles()
        u = jnp.stack([jnp.cos(a), jnp.sin(a)], axis=-1)
        return pose[:2] + self.ring_radius * u, u

    def max_path(self) -> Float[Array, ""]:
        """Longest detectable echo path, m: ``2 sqrt(1 / echo_threshold)`` (a wall echo)."""
        return 2.0 * jnp.sqrt(1.0 / self.echo_threshold)


class World(eqx.Module):
    """The 2D world: wall segments and circles (poles, other robots).

    Fields:
        walls: segments ``(x1, y1, x2, y2)``, m, shape ``(W, 4)``; a zero-length segment is
            padding (it echoes nothing).
        circles: ``(x, y, radius)``, m, shape ``(C, 3)``; radius 0 is padding.
    """

    walls: Float[Array, "W 4"] = param()
    circles: Float[Array, "C 3"] = param()

    def __init__(self, walls: ArrayLike | None = None, circles: ArrayLike | None = None):
        self.walls = np.zeros((0, 4)) if walls is None else walls
        self.circles = np.zeros((0, 3)) if circles is None else circles

    def __check_init__(self):
        for name, width in (("walls", 4), ("circles", 3)):
            a = concrete_value(getattr(self, name))
            if a is not None and a.dtype != object and (a.ndim != 2 or a.shape[1] != width):
                raise ValueError(f"World.{name} must have shape (n, {width}), got {a.shape}")
        c = concrete_value(self.circles)
        if c is not None and c.dtype != object and c.size and np.any(c[:, 2] < 0):
            raise ValueError("World.circles radii (column 2) must be >= 0 m")

    def circle_strength(self, ring: SonarRing) -> Float[Array, " C"]:
        """Echo strength ``s`` of each circle (dimensionless; 0 for padding)."""
        d = 2.0 * self.circles[:, 2]
        return jnp.minimum(1.0, jnp.sqrt(jnp.maximum(d, 0.0) / ring.reference_diameter))

    def wall_strength(self) -> Float[Array, " W"]:
        """Echo strength of each wall: 1, or 0 for zero-length padding."""
        w = self.walls
        return jnp.where(jnp.sum((w[:, 2:] - w[:, :2]) ** 2, axis=-1) > 0, 1.0, 0.0)


# --------------------------------------------------------------------------------------
# Exact first-arrival geometry


def _cone_interval(p, u, half, a, d):
    """Parameters ``[t_lo, t_hi]`` of the line ``a + t d`` inside the cone ``(p, u, half)``.

    The bearing of ``a + t d`` seen from ``p`` is monotone in ``t``, so the in-cone set is
    one interval, bounded by crossings of the two edge rays (forward part only) or
    unbounded where the asymptotic direction ``+-d`` is inside the cone. Empty: lo > hi.
    """
    ts, ok = [], []
    for sgn in (1.0, -1.0):
        e = _rot(u, sgn * half)
        den = _cross(e, d)
        safe = jnp.where(jnp.abs(den) > 1e-15, den, 1.0)
        w = a - p
        t = _cross(w, e) / safe  # p + s e = a + t d
        s = _cross(w, d) / safe
        ts.append(t)
        ok.append((jnp.abs(den) > 1e-15) & (s >= 0))
    t1, t2 = ts
    ok1, ok2 = ok
    big = jnp.asarray(_BIG * 1e3)
    fwd_in = _in_cone(d, u, half)
    bwd_in = _in_cone(-d, u, half)
    both = ok1 & ok2
    one_t = jnp.where(ok1, t1, t2)
    lo = jnp.where(both, jnp.minimum(t1, t2), jnp.where(fwd_in, one_t, -big))
    hi = jnp.where(both, jnp.maximum(t1, t2), jnp.where(bwd_in, one_t, big))
    one = ok1 ^ ok2
    lo = jnp.where(both | one, lo, big)  # no crossing: the whole line is outside
    hi = jnp.where(both | one, hi, -big)
    return lo, hi


def segment_path_length(
    p_x: Float[ArrayLike, 2],
    u_x: Float[ArrayLike, 2],
    p_y: Float[ArrayLike, 2],
    u_y: Float[ArrayLike, 2],
    half: ScalarLike,
    seg: Float[ArrayLike, 4],
    specular: bool = False,
) -> Float[Array, ""]:
    """Shortest path ``|p_x q| + |q p_y|`` (m) over points ``q`` of the segment ``seg``
    that lie in both beams (half-angle ``half``, rad); ``1e6`` if there is none.

    ``p_x == p_y`` gives twice the range of the nearest in-beam point. The path length is
    convex along the segment, so its constrained minimum is the unconstrained one (the
    mirror point of Heron's problem, the perpendicular foot for ``x == y``) clamped to the
    in-beam interval. Sensors on opposite sides of the wall get no path. With
    ``specular=True`` (a smooth wall: angle of incidence = angle of reflection) only the
    unclamped mirror point counts: no path unless it lies on the segment in both beams.
    """
    p_x, u_x, p_y, u_y, seg = map(jnp.asarray, (p_x, u_x, p_y, u_y, seg))
    a, b = seg[:2], seg[2:]
    d = b - a
    dd = jnp.sum(d * d)
    dd_safe = jnp.where(dd > 0, dd, 1.0)
    lo1, hi1 = _cone_interval(p_x, u_x, half, a, d)
    lo2, hi2 = _cone_interval(p_y, u_y, half, a, d)
    lo = jnp.maximum(jnp.maximum(lo1, lo2), 0.0)
    hi = jnp.minimum(jnp.minimum(hi1, hi2), 1.0)
    # Mirror p_y in the wall's line; the straight line p_x -> mirror crosses it at Heron's q.
    n = jnp.stack([-d[1], d[0]]) / jnp.sqrt(dd_safe)
    hx, hy = jnp.dot(p_x - a, n), jnp.dot(p_y - a, n)
    same_side = hx * hy > 0
    mirror = p_y - 2.0 * hy * n
    den = hx + hy  # q = p_x + (hx / (hx + hy)) (mirror - p_x)
    q_star = p_x + jnp.where(same_side, hx / jnp.where(same_side, den, 1.0), 0.0) * (mirror - p_x)
    t_star = jnp.dot(q_star - a, d) / dd_safe
    t = jnp.clip(t_star, lo, jnp.maximum(hi, lo))
    q = a + t * d
    length = jnp.sqrt(jnp.sum((q - p_x) ** 2)) + jnp.sqrt(jnp.sum((q - p_y) ** 2))
    valid = (dd > 0) & same_side & (lo <= hi)
    if specular:
        valid = valid & (t_star >= lo) & (t_star <= hi)
    return jnp.where(valid, length, _BIG)


def circle_cone_range(
    p: Float[ArrayLike, 2],
    u: Float[ArrayLike, 2],
    half: ScalarLike,
    circle: Float[ArrayLike, 3],
) -> Float[Array, ""]:
    """Distance (m) from ``p`` to the nearest point of the disk ``circle = (x, y, r)``
    inside the beam ``(u, half)``; ``1e6`` if none (or a padding circle, ``r = 0``).

    The disk's nearest point lies on the line to its centre; if that direction is in the
    beam the range is ``|c - p| - r``, else the minimum sits on an edge ray: its first
    intersection with the circle.
    """
    p, u, circle = map(jnp.asarray, (p, u, circle))
    c, r = circle[:2], circle[2]
    w = c - p
    dist = jnp.sqrt(jnp.sum(w * w))
    centre_in = _in_cone(w, u, half)
    best = jnp.where(centre_in, jnp.maximum(dist - r, 0.0), _BIG)
    for sgn in (1.0, -1.0):
        e = _rot(u, sgn * half)
        proj = jnp.dot(w, e)
        disc = r * r - (dist * dist - proj * proj)
        root = jnp.sqrt(jnp.maximum(disc, 0.0))
        s = jnp.where(proj - root >= 0, proj - root, 0.0)  # p inside the disk: range 0
        hit = (disc >= 0) & (proj + root >= 0)
        best = jnp.minimum(best, jnp.where(hit, s, _BIG))
    return jnp.where(r > 0, best, _BIG)


@compiled
def true_ranges(ring: SonarRing, world: World, pose: Float[ArrayLike, 3]) -> Float[Array, " N"]:
    """Range of each sensor's first detectable echo, m, shape ``(N,)`` (``1e6``: none).

    Not cut at ``max_range``: an echo from farther away than the window is what lands in a
    later window (see :func:`critical_paths`). Amplitude ``s / r^2 >= echo_threshold``.
    """
    L = critical_paths(ring, world, pose)
    return 0.5 * jnp.diagonal(L)


@compiled
def critical_paths(ring: SonarRing, world: World, pose: Float[ArrayLike, 3]) -> Float[Array, "N N"]:
    """Critical-path lengths ``L[x, y]`` (m) from sensor ``x``'s burst to sensor ``y``
    through the shortest detectable reflection, shape ``(N, N)``; ``1e6`` where none.

    The diagonal is the own echo, ``2 r``. Off the diagonal: walls by
    :func:`segment_path_length`; circles via their centre, ``|x c| + |c y| - 2 r``, if the
    circle is inside both beams (approximate for thick circles; exact for the thin poles
    that matter). Detectable: ``s / (L / 2)^2 >= echo_threshold``.
    """
    P, U = ring.placement(pose)
    half = 0.5 * ring.beam_width
    thr = ring.echo_threshold

    def wall_paths(seg, s):
        f = jax.vmap(
            jax.vmap(segment_path_length, in_axes=(None, None, 0, 0, None, None, None)),
            in_axes=(0, 0, None, None, None, None, None),
        )
        L = f(P, U, P, U, half, seg, ring.walls == "specular")
        return jnp.where(s / (0.5 * L) ** 2 >= thr, L, _BIG)

    def circle_paths(circle, s):
        own = jax.vmap(circle_cone_range, in_axes=(0, 0, None, None))(P, U, half, circle)
        r = circle[2]
        w = circle[:2] - P  # (N, 2)
        dist = jnp.sqrt(jnp.sum(w * w, axis=-1))
        # The centre's bearing may be off-beam by up to asin(r / dist) with the disk still in it.
        widen = jnp.arcsin(jnp.clip(r / jnp.maximum(dist, 1e-9), 0.0, 1.0))
        seen = jax.vmap(lambda w_, u_, h: _in_cone(w_, u_, h))(w, U, half + widen)
        L = dist[:, None] + dist[None, :] - 2.0 * r
        L = jnp.where(seen[:, None] & seen[None, :], L, _BIG)
        L = jnp.where(jnp.eye(ring.n_sensors, dtype=bool), 2.0 * own, L)
        ok = (s > 0) & (s / (0.5 * L) ** 2 >= thr)
        return jnp.where(ok, L, _BIG)

    out = jnp.full((ring.n_sensors, ring.n_sensors), _BIG)
    if world.walls.shape[0]:
        Lw = jax.vmap(wall_paths)(world.walls, world.wall_strength())
        out = jnp.minimum(out, jnp.min(Lw, axis=0))
    if world.circles.shape[0]:
        Lc = jax.vmap(circle_paths)(world.circles, world.circle_strength(ring))
        out = jnp.minimum(out, jnp.min(Lc, axis=0))
    return out
