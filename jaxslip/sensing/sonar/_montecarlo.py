"""Monte-Carlo statistics: counts of one trial, random rooms, vmapped trials (see
:mod:`jaxslip.sensing.sonar`)."""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from jaxslip._compiled import compiled
from jaxslip._fields import ScalarLike
from jaxslip.sensing.sonar._firing import NoiseModel, SonarTrace, simulate_firings
from jaxslip.sensing.sonar._geometry import SonarRing, World, critical_paths
from jaxslip.sensing.sonar._schedules import AbstractSchedule

__all__ = ["TrialStats", "trial_stats", "RoomSpec", "random_world", "monte_carlo"]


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
