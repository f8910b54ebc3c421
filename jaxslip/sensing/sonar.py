"""Ultrasonic range sensing with a sonar ring, crosstalk, external noise and EERUF.

After Borenstein & Koren, "Error Eliminating Rapid Ultrasonic Firing for Mobile Robot
Obstacle Avoidance" (the second paper of ``shared/papers/000_48efaa60cd6858f0.txt``; only
its abstract, nomenclature and introduction survive there). Timing quantities carry the
paper's names (nomenclature):

* ``T_p``: period in which each sensor fires once, s;
* ``T_wind``: the time a sensor is "open" for an echo after firing, s (``2 max_range / c``);
* ``T_i_nom = T_p / N``: nominal interval between scheduled firings, s;
* ``T_lag``: when a sensor is scheduled after the beginning of a period, s;
* ``T_wait_a`` / ``T_wait_b``: EERUF's alternating delays after the scheduled time, s;
* ``T_fire = T_lag + T_wait``: when the sensor actually fires in its period, s;
* ``T_echo``: time from firing to receiving an echo, s;
* ``T_L = L / c``: travel time of a burst through a critical path ``x -> y`` of length ``L``;
* ``T_delta``: largest allowed difference between two consecutive readings of a sensor, s;
* ``T_idle``: time from receiving an echo to the beginning of the next period, s;
* ``T_err``: an erroneous reading (here: flagged in the ground truth, :class:`SonarTrace`).

Model (choices the fragment does not fix are documented where they are made):

* **Geometry.** A ring of ``N`` sensors on a circle of radius ``ring_radius`` around the
  robot's centre, sensor ``i`` pointing at ``heading_offset + 2 pi i / N`` in the body
  frame. A sensor's beam is a 2D cone of full angle ``beam_width``. The world holds wall
  segments and circles (poles of any diameter, other robots).
* **Ranging ("ray casting within the beam").** A sensor reports the *first* echo above
  threshold, i.e. the shortest path to any reflecting point inside its beam: the minimum
  over the continuum of rays in the cone, computed exactly (convex distance over a convex
  set: the unconstrained minimiser clamped to the in-beam interval; see
  :func:`segment_path_length` and :func:`circle_cone_range`). Circles (poles, robots)
  echo from their nearest in-beam point. Walls are specular by default (smooth at a
  7-mm wavelength: a wall echoes only if the perpendicular from the sensor, or for
  crosstalk Heron's mirror point, lies in the beam, so oblique walls are invisible);
  ``SonarRing.walls = "diffuse"`` makes every wall point in the beam echo.
* **Echo strength.** Amplitude ``A = s / r^2`` at range ``r`` (m), ``s = 1`` for walls and
  for circles of diameter >= ``reference_diameter`` (0.1 m), ``s = sqrt(d /
  reference_diameter)`` for thinner ones (the echo of a cylinder large against the
  wavelength grows as ``sqrt(radius)``). An echo counts if ``A >= echo_threshold``. The
  default threshold 0.02 detects walls to 7.1 m and an 8-mm pole to 3.8 m, beyond the
  default 3-m ``max_range``: the paper found 15-degree spacing detects 8-mm poles.
* **Crosstalk.** A burst of sensor ``x`` reaches sensor ``y`` through a reflector along the
  shortest path ``x -> q -> y`` with ``q`` inside both beams (for a wall: the Heron
  mirror point clamped to the common in-beam interval; for a circle: via its centre,
  ``|x c| + |c y| - 2 r``). Occlusion of the two legs by other reflectors is neglected.
  ``x == y`` is the sensor's own echo: landing in a *later* window of the same sensor
  it is an error too (an echo from beyond ``max_range``).
* **External noise.** Two sources, rates as parameters: a Poisson process of noise pulses
  at every sensor (``noise_rate``, 1/s), and a foreign robot firing its own sensors
  periodically (period ``foreign_period``), whose bursts reach each of our sensors with
  probability ``foreign_exposure`` per trial at a random phase (the worst case of the
  paper's "other robots at the same frequency": a strictly periodic interferer).
* **A reading.** The earliest arrival in the window: own echo, crosstalk or noise. It is
  erroneous (``T_err``) if it differs from the own echo (or from "no echo", reported as
  ``T_wind``) by more than ``error_tolerance``.

Schedules (:class:`ConventionalSchedule`, :class:`EERUFSchedule`) give the firing times;
EERUF's filter accepts reading ``n`` of a sensor only if
``|T_echo[n] - T_echo[n-1]| <= T_delta`` (the paper's comparison of consecutive readings).
Because the alternating delays change the relative firing time of every pair of sensors
from one period to the next, a crosstalk (or foreign) arrival moves by
``(T_wait_b - T_wait_a)_x - (T_wait_b - T_wait_a)_y`` between consecutive readings of ``y``
and is rejected, while a true echo stays put.
"""

from __future__ import annotations

import abc
import dataclasses
import math
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, PRNGKeyArray

from jaxslip._compiled import compiled
from jaxslip._fields import ScalarLike, check_positive, concrete_value, param
from jaxslip._precision import float64_entry

__all__ = [
    "SonarRing",
    "World",
    "segment_path_length",
    "circle_cone_range",
    "true_ranges",
    "critical_paths",
    "AbstractSchedule",
    "ConventionalSchedule",
    "EERUFSchedule",
    "NoiseModel",
    "SonarTrace",
    "simulate_firings",
    "eeruf_accept",
    "TrialStats",
    "trial_stats",
    "random_world",
    "monte_carlo",
    "conventional_period",
    "default_waits",
    "lookback_periods",
    "RoomSpec",
    "RateSweep",
    "rate_sweep",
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


# --------------------------------------------------------------------------------------
# Firing schedules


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


# --------------------------------------------------------------------------------------
# Firing simulation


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


# --------------------------------------------------------------------------------------
# Monte-Carlo statistics


class TrialStats(eqx.Module):
    """Counts of one trial (scalars; per-firing rates are counts / ``firings``).

    Fields:
        firings: number of firings (readings produced).
        errors_raw: erroneous readings produced (before any filter).
        errors: erroneous readings *accepted* (passed on to the robot).
        accepted: readings accepted.
        obstacle_firings: firings whose own echo lies inside the window.
        missed: of those, firings for which no correct reading was passed on.
        crosstalk, poisson, foreign: erroneous readings produced, by cause.
    """

    firings: Float[Array, ""]
    errors_raw: Float[Array, ""]
    errors: Float[Array, ""]
    accepted: Float[Array, ""]
    obstacle_firings: Float[Array, ""]
    missed: Float[Array, ""]
    crosstalk: Float[Array, ""]
    poisson: Float[Array, ""]
    foreign: Float[Array, ""]


@compiled
def trial_stats(trace: SonarTrace, T_wind: ScalarLike, skip: int = 2) -> TrialStats:
    """Counts over the periods ``skip:`` (the first readings have no predecessor)."""
    sl = slice(skip, None)
    err = trace.erroneous[sl]
    acc = trace.accepted[sl]
    obstacle = trace.T_true[sl] < T_wind
    correct = acc & ~err
    f = lambda b: jnp.sum(b.astype(float))  # noqa: E731
    cause = trace.cause[sl]
    return TrialStats(
        firings=f(jnp.ones_like(err)),
        errors_raw=f(err),
        errors=f(err & acc),
        accepted=f(acc),
        obstacle_firings=f(obstacle),
        missed=f(obstacle & ~correct),
        crosstalk=f(cause == 1),
        poisson=f(cause == 2),
        foreign=f(cause == 3),
    )


@dataclasses.dataclass(frozen=True)
class RoomSpec:
    """Random scenes of :func:`random_world` (choices; the paper's course is not given).

    Attributes:
        size: side of the square room, m.
        n_poles: number of poles.
        pole_diameter: ``(min, max)`` diameter, m (8 mm, the paper's thinnest, to 0.1 m).
        n_robots: other robots (circles of ``robot_radius``).
        robot_radius: m.
        clearance: no pole within this distance of the robot's centre, m.
    """

    size: float = 8.0
    n_poles: int = 12
    pole_diameter: tuple[float, float] = (0.008, 0.1)
    n_robots: int = 1
    robot_radius: float = 0.3
    clearance: float = 1.0


def random_world(key: PRNGKeyArray, room: RoomSpec = RoomSpec()) -> tuple[World, Array]:
    """A square room with random poles and robots, and a random robot pose ``(X, Y, psi)``
    (m, m, rad) at least ``clearance`` from the walls and every circle."""
    s = room.size
    walls = jnp.array([[0, 0, s, 0], [s, 0, s, s], [s, s, 0, s], [0, s, 0, 0]], dtype=float)
    k_pose, k_xy, k_d, k_psi = jax.random.split(key, 4)
    m = room.clearance
    xy = jax.random.uniform(k_pose, (2,), minval=m, maxval=s - m)
    psi = jax.random.uniform(k_psi, (), minval=-jnp.pi, maxval=jnp.pi)
    n = room.n_poles + room.n_robots
    cxy = jax.random.uniform(k_xy, (n, 2), minval=0.3, maxval=s - 0.3)
    # Push circles out of the robot's clearance radius, along the line from the robot.
    w = cxy - xy
    dist = jnp.sqrt(jnp.sum(w * w, axis=-1, keepdims=True))
    cxy = jnp.where(dist < m, xy + w / jnp.maximum(dist, 1e-9) * m, cxy)
    lo, hi = room.pole_diameter
    diam = jax.random.uniform(k_d, (room.n_poles,), minval=lo, maxval=hi)
    radii = jnp.concatenate([0.5 * diam, jnp.full((room.n_robots,), room.robot_radius)])
    circles = jnp.concatenate([cxy, radii[:, None]], axis=-1)
    return World(walls=walls, circles=circles), jnp.stack([xy[0], xy[1], psi])


def monte_carlo(
    key: PRNGKeyArray,
    ring: SonarRing,
    schedule: AbstractSchedule,
    noise: NoiseModel,
    n_trials: int,
    n_periods: int,
    lookback: int,
    room: RoomSpec = RoomSpec(),
) -> TrialStats:
    """``n_trials`` random scenes (vmapped), each fired for ``n_periods``; stats per trial
    (each field shape ``(n_trials,)``)."""

    def one(k):
        k_world, k_fire = jax.random.split(k)
        world, pose = random_world(k_world, room)
        L = critical_paths(ring, world, pose)
        trace = simulate_firings(k_fire, ring, L, schedule, noise, n_periods, lookback)
        return trial_stats(trace, ring.T_wind)

    return jax.vmap(one)(jax.random.split(key, n_trials))


# --------------------------------------------------------------------------------------
# Error rates against firing rate


_monte_carlo_jit = eqx.filter_jit(monte_carlo)  # module level: one compile per shape


@dataclasses.dataclass
class RateSweep:
    """Per-trial statistics of :func:`rate_sweep` (NumPy, shape ``(n_rates, n_trials)``
    per field of :class:`TrialStats`), by schedule name.

    Attributes:
        T_p: periods, s, shape ``(n_rates,)``.
        stats: ``{"conventional": TrialStats, "eeruf": TrialStats}``, NumPy leaves.
    """

    T_p: np.ndarray
    stats: dict[str, TrialStats]

    def rate(self, schedule: str, num: str, den: str = "firings") -> tuple[np.ndarray, np.ndarray]:
        """Pooled ratio ``sum(num) / sum(den)`` per firing rate and its standard error
        (the trials are the independent units: readings of one scene are correlated, so
        the error is the ratio estimator's cluster SE, not a binomial over readings)."""
        s = self.stats[schedule]
        n, d = np.asarray(getattr(s, num)), np.asarray(getattr(s, den))
        D = d.sum(axis=1)
        p = n.sum(axis=1) / np.maximum(D, 1)
        k = n.shape[1]
        resid = n - p[:, None] * d
        se = np.sqrt(k / max(k - 1, 1) * np.sum(resid**2, axis=1)) / np.maximum(D, 1)
        return p, se


@float64_entry
def rate_sweep(
    key: PRNGKeyArray,
    ring: SonarRing,
    noise: NoiseModel,
    T_p: Float[ArrayLike, " R"],
    n_trials: int,
    n_periods: int,
    T_delta: float = 1e-3,
    stride: int = 7,
    room: RoomSpec = RoomSpec(),
    waits: tuple[Any, Any] | None = None,
) -> RateSweep:
    """Monte-Carlo error statistics of conventional firing and EERUF against ``T_p``.

    Both schedules see the same scenes and noise draws (common random numbers) at every
    period. One compile: the schedules are traced arguments and the crosstalk look-back
    is sized for the shortest period. ``waits``: EERUF's ``(T_wait_a, T_wait_b)``, s, shape
    ``(N,)`` each (default :func:`default_waits`). Raises ``ValueError`` if a period is
    shorter than ``T_wind`` plus EERUF's largest alternation (a sensor would fire while
    listening).
    """
    T_p = np.asarray(T_p, dtype=float)
    wa, wb = default_waits(ring.n_sensors, T_delta) if waits is None else waits
    max_wait = float(np.max(np.abs(wb - wa)))
    need = float(ring.T_wind) + max_wait
    if np.any(T_p < need):
        raise ValueError(
            f"T_p must be >= T_wind + max |T_wait_b - T_wait_a| = {need:.4g} s so that no "
            f"sensor fires while it listens, got min {T_p.min():.4g} s"
        )
    K = lookback_periods(ring, float(T_p.min()), max_wait)

    def run(k, schedule):
        return _monte_carlo_jit(k, ring, schedule, noise, n_trials, n_periods, K, room)

    keys = jax.random.split(key, len(T_p))
    out: dict[str, list] = {"conventional": [], "eeruf": []}
    for k, tp in zip(keys, T_p, strict=True):
        conv = ConventionalSchedule(T_p=tp, stride=stride)
        eeruf = EERUFSchedule(T_p=tp, T_wait_a=wa, T_wait_b=wb, T_delta=T_delta, stride=stride)
        out["conventional"].append(run(k, conv))
        out["eeruf"].append(run(k, eeruf))
    stats = {
        name: jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *vals)
        for name, vals in out.items()
    }
    return RateSweep(T_p=T_p, stats=stats)
