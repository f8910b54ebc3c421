"""Reactive obstacle avoidance of the slipping omni robot fed by the sonar ring.

The closed loop runs in discrete sensor steps: ``lax.scan`` over control steps of
``dt`` (s); in each step the ring fires (:func:`jaxslip.sensing.sonar.simulate_firings` at the
current pose, with crosstalk and noise), the schedule's filter (EERUF's ``T_delta`` test
or none) decides which readings reach the controller, the avoidance law turns the
remembered ranges into a body-frame velocity command, a velocity loop turns it into wheel
torques held constant over the step (zero-order hold), and diffrax integrates the
slipping robot (:class:`jaxslip.vehicles.OmniRobot`, eq. (10)-(11)) over the step. Why not
one continuous vector field like :class:`jaxslip.control.ClosedLoop`: sonar readings are
discrete events (one per firing) with random errors, so the controller's input is
piecewise constant by nature; a scan around short solves keeps that exact and keeps
the random draws outside the ODE.

Avoidance law (:class:`AvoidanceLaw`; a documented choice, the paper's own law is not in
the fragment): steer along the free corridor closest to the goal's bearing, slow down
in front of what is ahead. A range is remembered for ``hold`` s after the accepted
reading that gave it; phantom (erroneous) readings block corridors just like real ones.
"""

from __future__ import annotations

import dataclasses

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PRNGKeyArray

from jaxslip._compiled import compiled
from jaxslip._fields import ScalarLike, check_positive, param
from jaxslip._precision import float64_entry
from jaxslip.sensing.sonar import (
    AbstractSchedule,
    EERUFSchedule,
    NoiseModel,
    SonarRing,
    World,
    critical_paths,
    lookback_periods,
    simulate_firings,
)
from jaxslip.simulation.integrate import SolverConfig
from jaxslip.vehicles.omni_robot import OmniRobot, rotation

__all__ = ["AvoidanceLaw", "CourseResult", "run_course", "pole_course"]


class AvoidanceLaw(eqx.Module):
    """Free-corridor steering (a VFH-like law) and a body-frame velocity loop.

    Each remembered range ``r_i`` of sensor ``i`` places three obstacle points at ``r_i``
    along the beam's axis and its two edges (the sonar cannot tell where in the beam the
    echo came from). A candidate heading (``n_headings`` around the circle) is free if no
    point lies ahead within ``look_ahead`` and within ``body_radius + margin`` of its
    line; the law picks the free heading closest to the goal's bearing, at speed
    ``v_max s`` with ``s = clip((d_front - body_radius - margin) / d_slow, 0, 1)``,
    ``d_front`` the nearest point ahead in that corridor (and less near the goal). No free
    heading: stop.

    Fields:
        goal: world position to reach, m, shape ``(2,)``.
        v_max: cruise speed, m/s (1.0: the paper's obstacle-course speed).
        body_radius: robot radius, m (0.6); margin: extra clearance, m (0.15).
        look_ahead: corridor length checked, m (1.5).
        d_slow: distance over which the speed ramps down, m (1.0).
        hold: how long a range is remembered, s (0.5).
        k_v: velocity-loop gain, 1/s (3.0); a_max: acceleration command limit, m/s^2 (1.5).
        k_psi: heading-hold gain, 1/s^2 (4.0).
        n_headings: candidate headings (static, 72: 5 degrees).
    """

    goal: Float[Array, 2] = param()
    v_max: ScalarLike = param(1.0)
    body_radius: ScalarLike = param(0.6)
    margin: ScalarLike = param(0.15)
    look_ahead: ScalarLike = param(1.5)
    d_slow: ScalarLike = param(1.0)
    hold: ScalarLike = param(0.5)
    k_v: ScalarLike = param(3.0)
    a_max: ScalarLike = param(1.5)
    k_psi: ScalarLike = param(4.0)
    n_headings: int = eqx.field(static=True, default=72)

    def __check_init__(self):
        check_positive(
            "AvoidanceLaw",
            v_max=self.v_max,
            body_radius=self.body_radius,
            look_ahead=self.look_ahead,
            d_slow=self.d_slow,
            hold=self.hold,
            k_v=self.k_v,
            a_max=self.a_max,
        )

    @compiled
    def command(
        self,
        pose: Float[Array, 3],
        positions: Float[Array, "N 2"],
        dirs: Float[Array, "N 2"],
        half: ScalarLike,
        ranges: Float[Array, " N"],
    ) -> Float[Array, 2]:
        """World-frame velocity command, m/s, from remembered ranges (m; inf: none) of
        sensors at ``positions`` pointing along ``dirs`` with beam half-angle ``half``."""
        known = jnp.isfinite(ranges)
        r = jnp.where(known, ranges, 0.0)
        edges = [dirs] + [jax.vmap(lambda u, a=a: _rot2(u, a))(dirs) for a in (half, -half)]
        pts = jnp.concatenate([positions + r[:, None] * e for e in edges])  # (3N, 2)
        valid = jnp.concatenate([known] * 3)
        q = pts - pose[:2]
        ang = jnp.arange(self.n_headings) * (2.0 * jnp.pi / self.n_headings)
        h = jnp.stack([jnp.cos(ang), jnp.sin(ang)], axis=-1)  # (H, 2)
        along = h @ q.T  # (H, 3N)
        lateral = jnp.abs(h[:, :1] * q[None, :, 1] - h[:, 1:] * q[None, :, 0])
        width = self.body_radius + self.margin
        in_lane = valid[None] & (along > 0) & (lateral < width)
        blocked = jnp.any(in_lane & (along < self.look_ahead), axis=1)
        to_goal = self.goal - pose[:2]
        dist_goal = jnp.sqrt(jnp.sum(to_goal**2))
        g = to_goal / jnp.maximum(dist_goal, 1e-9)
        score = jnp.where(blocked, -jnp.inf, h @ g)
        best = jnp.argmax(score)
        front = jnp.min(jnp.where(in_lane[best], along[best], jnp.inf))
        s = jnp.clip((front - width) / self.d_slow, 0.0, 1.0)
        s = jnp.where(jnp.any(~blocked), s, 0.0)
        s = jnp.minimum(s, dist_goal / 0.5)  # slow down on the final approach
        return self.v_max * s * h[best]

    def torque(self, plant: OmniRobot, y: Float[Array, " s"], v_world: Float[Array, 2]):
        """Wheel torques (N m, ``(3,)``) by computed torque on the ideal model (eq. (16)
        in the body frame) tracking ``v_world`` (m/s) and heading 0."""
        pose, V = plant.pose(y), plant.body_velocity(y)
        Vd = rotation(pose[2]).T @ v_world
        a_xy = self.k_v * (Vd - V[:2])
        n = jnp.sqrt(jnp.sum(a_xy**2))
        a_xy = a_xy * jnp.minimum(1.0, self.a_max / jnp.maximum(n, 1e-12))
        a_psi = -self.k_psi * pose[2] - 2.0 * jnp.sqrt(self.k_psi) * V[2]
        a = jnp.concatenate([a_xy, a_psi[None]])
        rhs = plant.ideal_mass_matrix() @ a + plant.coriolis(V)
        return jnp.linalg.solve(plant.jacobian().T, rhs)


def _rot2(v, a):
    c, s = jnp.cos(a), jnp.sin(a)
    return jnp.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]])


class CourseResult(eqx.Module):
    """A run of :func:`run_course` (leading axis: control steps ``K``).

    Fields:
        t: step end times, s, ``(K,)``.
        pose: ``(X, Y, psi)`` at step ends, m, m, rad, ``(K, 3)``.
        speed: ground speed, m/s, ``(K,)``.
        clearance: distance from the body edge to the nearest circle's surface, m, ``(K,)``
            (negative: collision).
        errors: erroneous readings passed to the controller per step, ``(K,)``.
        fired: readings produced per step, ``(K,)``.
        slip: largest ``|lambda|`` of the three wheels, ``(K,)``.
        result: diffrax result code of each step's solve, ``(K,)`` (0: successful).
        contacts: number of circles touched so far (collisions), ``(K,)``.
    """

    t: Float[Array, " K"]
    pose: Float[Array, "K 3"]
    speed: Float[Array, " K"]
    clearance: Float[Array, " K"]
    errors: Float[Array, " K"]
    fired: Float[Array, " K"]
    slip: Float[Array, " K"]
    result: Float[Array, " K"]
    contacts: Float[Array, " K"]


def pole_course(
    key: PRNGKeyArray,
    rows: int = 6,
    spacing: float = 1.5,
    gap: float = 2.5,
    diameter: float = 0.008,
    jitter: float = 0.2,
    corridor: float = 3.0,
) -> World:
    """A corridor of densely spaced thin poles (the paper's 8 mm), a documented choice.

    Rows every ``spacing`` m from x = 2 m, poles ``gap`` m apart across the row, alternate
    rows staggered by half a gap, each position jittered uniformly by ``+-jitter`` m;
    walls along ``y = +-corridor``.
    """
    xs, ys = [], []
    for i in range(rows):
        off = 0.5 * gap * (i % 2)
        for yy in np.arange(-corridor + 0.5 + off, corridor - 0.4, gap):
            xs.append(2.0 + i * spacing)
            ys.append(yy)
    xy = np.stack([xs, ys], axis=-1)
    xy = xy + np.asarray(jax.random.uniform(key, xy.shape, minval=-jitter, maxval=jitter))
    circles = np.concatenate([xy, np.full((len(xs), 1), 0.5 * diameter)], axis=-1)
    length = 2.0 + rows * spacing + 4.0
    walls = np.array([[-1.0, -corridor, length, -corridor], [-1.0, corridor, length, corridor]])
    return World(walls=walls, circles=circles)


@dataclasses.dataclass(frozen=True)
class _Static:
    n_steps: int
    steps_per_period: int
    lookback: int


@float64_entry
def run_course(
    key: PRNGKeyArray,
    plant: OmniRobot,
    ring: SonarRing,
    schedule: AbstractSchedule,
    noise: NoiseModel,
    world: World,
    law: AvoidanceLaw,
    start: Float[Array, 3],
    dt: float,
    t1: float,
    body_radius: float | None = None,
    solver: SolverConfig | None = None,
) -> CourseResult:
    """Drive the robot from ``start`` (pose, m, m, rad; at rest) toward ``law.goal``.

    Arguments:
        dt: control step, s; ``T_p`` must be a whole number of steps (a sensor fires in
            the step that contains its ``T_lag``; EERUF's delays stay within the step).
        t1: duration, s.
        body_radius: robot radius for collisions, m (default ``ring.ring_radius``).
        solver: solver of each step (default Kvaerno5, rtol 1e-5, atol 1e-7, max_steps
            4096 per step: stiff near rolling; the step's end state is all that is used; its
            ``adjoint`` is not used: each step is solved in forward mode).
    Traceable in ``plant``, ``noise``, ``world`` values and ``law`` (vmap over mu_peak
    or seeds); ``schedule.T_p``, ``dt`` and ``t1`` must be concrete.
    """
    T_p = float(schedule.T_p)
    m = int(round(T_p / dt))
    if m < 1 or abs(m * dt - T_p) > 1e-9 * T_p:
        raise ValueError(
            f"schedule.T_p = {T_p} s must be a whole number of control steps dt = {dt} s"
        )
    st = _Static(int(round(t1 / dt)), m, lookback_periods(ring, T_p, 0.02))
    body = ring.ring_radius if body_radius is None else body_radius
    N = ring.n_sensors
    lag_step = jnp.floor(schedule.T_lag(N) / dt + 1e-9).astype(int)  # step of the period
    is_eeruf = isinstance(schedule, EERUFSchedule)
    T_wind = ring.T_wind
    if solver is None:
        solver = SolverConfig(solver="Kvaerno5", rtol=1e-5, atol=1e-7, max_steps=4096)
    term = diffrax.ODETerm(lambda t, y, tau: plant.dynamics(t, y, tau))
    dsolver = solver.make_solver()
    controller = solver.make_controller(None)

    def step(carry, k):
        y, T_prev, r_mem, t_mem, touched = carry
        t = k * dt
        pose = plant.pose(y)
        L = critical_paths(ring, world, pose)
        n = k // m
        tr = simulate_firings(
            jax.random.fold_in(key, k), ring, L, schedule, noise, 1, st.lookback, n
        )
        T_new, err = tr.T_echo[0], tr.erroneous[0]
        fired = lag_step == (k % m)
        ok = jnp.abs(T_new - T_prev) <= schedule.T_delta if is_eeruf else jnp.ones(N, bool)
        acc = fired & ok
        r_new = jnp.where(T_new < T_wind, 0.5 * ring.speed_of_sound * T_new, jnp.inf)
        r_mem = jnp.where(acc, r_new, r_mem)
        t_mem = jnp.where(acc, t, t_mem)
        T_prev = jnp.where(fired, T_new, T_prev)
        ranges = jnp.where(t - t_mem <= law.hold, r_mem, jnp.inf)
        positions, dirs = ring.placement(pose)
        v_cmd = law.command(pose, positions, dirs, 0.5 * ring.beam_width, ranges)
        tau = law.torque(plant, y, v_cmd)
        sol = diffrax.diffeqsolve(
            term, dsolver, t, t + dt, None, y, args=tau, stepsize_controller=controller,
            max_steps=solver.max_steps, throw=False, adjoint=diffrax.ForwardMode(),
        )  # fmt: skip
        y1 = sol.ys[-1]
        p1 = plant.pose(y1)
        d = jnp.sqrt(jnp.sum((world.circles[:, :2] - p1[:2]) ** 2, axis=-1))
        gap = jnp.where(world.circles[:, 2] > 0, d - world.circles[:, 2], jnp.inf) - body
        touched = touched | (gap < 0)
        clearance = jnp.min(gap) + body
        out = (
            t + dt,
            p1,
            jnp.sqrt(jnp.sum(plant.body_velocity(y1)[:2] ** 2)),
            clearance - body,
            jnp.sum((acc & err).astype(float)),
            jnp.sum(fired.astype(float)),
            jnp.max(jnp.abs(plant.slips(y1))),
            sol.result._value,
        )
        return (y1, T_prev, r_mem, t_mem, touched), (*out, jnp.sum(touched.astype(float)))

    y0 = plant.rolling_state(jnp.asarray(start, float), jnp.zeros(3))
    touched0 = jnp.zeros(world.circles.shape[0], bool)
    init = (y0, jnp.full(N, T_wind), jnp.full(N, jnp.inf), jnp.full(N, -jnp.inf), touched0)
    _, outs = jax.lax.scan(step, init, jnp.arange(st.n_steps))
    return CourseResult(*outs)
