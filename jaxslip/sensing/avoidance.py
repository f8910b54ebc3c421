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

Many runs at once: :func:`run_courses` drives stacked robots (e.g. a sweep of
``mu_peak``) through stacked courses (one per seed) in one vmapped program;
:func:`courses_dataset` gathers the runs of several firing set-ups into an xarray Dataset
with units and the per-run figures, which :func:`course_metrics`, :func:`course_runs` and
:func:`course_statuses` reduce per robot.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int, PRNGKeyArray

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

if TYPE_CHECKING:
    import xarray as xr

__all__ = [
    "AvoidanceLaw",
    "CourseResult",
    "run_course",
    "pole_course",
    "run_courses",
    "COURSE_METRICS",
    "courses_dataset",
    "course_metrics",
    "course_runs",
    "course_statuses",
]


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


# --------------------------------------------------------------------------------------
# Many runs: robots x course seeds x firing set-ups


@float64_entry
def run_courses(
    plants: OmniRobot,
    worlds: World,
    seeds: Int[ArrayLike, " S"],
    ring: SonarRing,
    schedule: AbstractSchedule,
    noise: NoiseModel,
    law: AvoidanceLaw,
    start: Float[ArrayLike, 3],
    dt: float,
    t1: float,
    body_radius: float | None = None,
    solver: SolverConfig | None = None,
) -> CourseResult:
    """:func:`run_course` for every robot on every course, in one vmapped program.

    Arguments:
        plants: the robots, stacked along a leading axis ``B`` (e.g.
            :func:`jaxslip.stack_models` of a sweep over ``mu_peak``).
        worlds: the courses, stacked along a leading axis ``S`` (one per seed).
        seeds: PRNG seed of each course's sonar noise (``jax.random.key(seed)``), ``(S,)``.
        start: start pose ``(X, Y, psi)``, m, m, rad (at rest).
        The others as :func:`run_course`'s (one firing schedule for all runs).

    Returns:
        A :class:`CourseResult` with NumPy leaves of leading axes ``(B, S)``, then the
        control steps ``K``. Compiles once per call.
    """
    start = np.asarray(start, dtype=np.float64)

    def one(plant, world, seed):
        return run_course(
            jax.random.key(seed), plant, ring, schedule, noise, world, law, start, dt, t1,
            body_radius=body_radius, solver=solver,
        )  # fmt: skip

    f = eqx.filter_jit(
        eqx.filter_vmap(
            eqx.filter_vmap(one, in_axes=(None, eqx.if_array(0), 0)),
            in_axes=(eqx.if_array(0), None, None),
        )
    )
    return jax.tree.map(np.asarray, f(plants, worlds, np.asarray(seeds)))


COURSE_METRICS = {
    "poles_touched": "distinct poles whose surface came within the body radius at a control "
    "step's end (collisions; resolution one control step), mean over the course seeds",
    "max_lateral_deviation_m": "max |Y - start Y| along the path, m, mean over the seeds",
    "time_to_goal_s": "first step end within course.goal_tolerance of the goal, s, mean over "
    "the seeds that reached it (null: none did; resolution time.dt)",
    "reached_goal_fraction": "fraction of the course seeds that reached the goal",
    "path_length_m": "length of the path (step ends), m, mean over the seeds",
    "min_clearance_m": "smallest distance from the body edge to a pole surface, m, over the "
    "seeds (negative: collision)",
    "accepted_erroneous_readings": "erroneous readings passed on to the law per run, mean "
    "over the seeds",
    "max_abs_slip": "largest |slip| of the three wheels over the runs (dimensionless)",
}
"""Per-robot figures of :func:`course_metrics` (one per set-up) -> what each is."""

_STEP_UNITS = {"speed": "m/s", "clearance": "m", "errors": "1", "fired": "1", "slip": "1",
               "contacts": "1"}  # fmt: skip
_RUN_UNITS = {"poles_touched": "1", "max_lateral_deviation_m": "m", "time_to_goal_s": "s",
              "path_length_m": "m", "accepted_erroneous_readings": "1"}  # fmt: skip


def courses_dataset(
    runs: Mapping[str, CourseResult],
    T_p: Mapping[str, float],
    seeds: Sequence[int],
    *,
    start: Float[ArrayLike, " 2"],
    goal: Float[ArrayLike, " 2"],
    goal_tolerance: float,
) -> xr.Dataset:
    """The runs of :func:`run_courses`, one per firing set-up, as one xarray Dataset.

    Arguments:
        runs: set-up label -> its :class:`CourseResult`, leading axes ``(member, seed)``
            (robots, course seeds), then the control steps; every set-up on the same steps.
        T_p: set-up label -> its period, s.
        seeds: the course seeds, ``(seed,)``.
        start: start position ``(X, Y)``, m; goal: the goal ``(X, Y)``, m.
        goal_tolerance: the goal counts as reached within this distance, m.

    Returns:
        Dims ``(member, setup, seed, step)``: ``X``, ``Y`` (m), ``psi`` (rad) and every
        other :class:`CourseResult` series (``result``: the diffrax code of each step's
        solve); per run ``(member, setup, seed)``: ``poles_touched``,
        ``max_lateral_deviation_m`` (m), ``time_to_goal_s`` (s, NaN: not reached; resolution
        one step), ``path_length_m`` (m, from ``start``), ``accepted_erroneous_readings``;
        ``status`` per member (0: every step's solve of every set-up and seed succeeded).
        Coordinates ``time`` (s, the step ends) and ``T_p`` (s, per set-up).
    """
    import xarray as xr

    labels = list(runs)
    keys = ("pose", "speed", "clearance", "errors", "fired", "slip", "result", "contacts")
    stack = {k: np.stack([np.asarray(getattr(runs[s], k)) for s in labels], axis=1) for k in keys}
    pose = stack["pose"]  # (member, setup, seed, step, 3)
    t = np.asarray(runs[labels[0]].t)[0, 0]
    start, goal = np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
    reached = np.hypot(pose[..., 0] - goal[0], pose[..., 1] - goal[1]) <= goal_tolerance
    seg = np.hypot(np.diff(pose[..., 0], axis=-1), np.diff(pose[..., 1], axis=-1))
    per = {
        "poles_touched": stack["contacts"][..., -1],
        "max_lateral_deviation_m": np.abs(pose[..., 1] - start[1]).max(-1),
        "time_to_goal_s": np.where(reached.any(-1), t[np.argmax(reached, axis=-1)], np.nan),
        "path_length_m": seg.sum(-1)
        + np.hypot(pose[..., 0, 0] - start[0], pose[..., 0, 1] - start[1]),
        "accepted_erroneous_readings": stack["errors"].sum(-1),
    }
    codes = stack["result"].astype(np.int64)
    dims = ("member", "setup", "seed", "step")
    data: dict[str, Any] = {}
    for i, (name, unit) in enumerate((("X", "m"), ("Y", "m"), ("psi", "rad"))):
        data[name] = (dims, pose[..., i], {"units": unit})
    for k, u in _STEP_UNITS.items():
        data[k] = (dims, stack[k], {"units": u})
    data["result"] = (
        dims,
        codes.astype(np.int16),
        {"long_name": "diffrax result code of the step's solve (0 = ok)"},
    )
    for k, v in per.items():
        data[k] = (("member", "setup", "seed"), v, {"units": _RUN_UNITS[k]})
    data["status"] = (
        ("member",),
        np.where(np.all(codes == 0, axis=(1, 2, 3)), 0, 1).astype(np.int16),
        {"long_name": "0: every control step's solve of the member was successful"},
    )
    coords: dict[str, Any] = {
        "member": ("member", np.arange(pose.shape[0])),
        "setup": ("setup", np.asarray(labels)),
        "seed": ("seed", np.asarray(seeds)),
        "step": ("step", np.arange(t.size)),
        "time": ("step", t, {"units": "s", "long_name": "control step end time"}),
        "T_p": ("setup", [float(T_p[s]) for s in labels], {"units": "s"}),
    }
    return xr.Dataset(data, coords=coords)


def _finite_or_none(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def course_metrics(ds: xr.Dataset) -> tuple[list[dict[str, float | None]], dict[str, str]]:
    """Per member (robot) of a :func:`courses_dataset`, the figures of
    :data:`COURSE_METRICS` for each set-up, named ``{setup}.{figure}``, and what each
    means (units in the definitions; ``time_to_goal_s`` is ``None`` where no seed reached
    the goal)."""
    labels = [str(s) for s in ds["setup"].values]
    T_p = [float(x) for x in ds["T_p"].values]
    defs = {
        f"{s}.{k}": f"{s} (T_p = {tp:g} s): {v}"
        for s, tp in zip(labels, T_p, strict=True)
        for k, v in COURSE_METRICS.items()
    }
    touched, dev = ds["poles_touched"].values, ds["max_lateral_deviation_m"].values
    t_goal, length = ds["time_to_goal_s"].values, ds["path_length_m"].values
    acc_err, clearance = ds["accepted_erroneous_readings"].values, ds["clearance"].values
    slip = ds["slip"].values
    metrics = []
    for k in range(ds.sizes["member"]):
        m: dict[str, float | None] = {}
        for j, s in enumerate(labels):
            tg = t_goal[k, j]
            m[f"{s}.poles_touched"] = float(touched[k, j].mean())
            m[f"{s}.max_lateral_deviation_m"] = float(dev[k, j].mean())
            m[f"{s}.time_to_goal_s"] = (
                _finite_or_none(np.nanmean(tg)) if np.isfinite(tg).any() else None
            )
            m[f"{s}.reached_goal_fraction"] = float(np.isfinite(tg).mean())
            m[f"{s}.path_length_m"] = float(length[k, j].mean())
            m[f"{s}.min_clearance_m"] = float(clearance[k, j].min())
            m[f"{s}.accepted_erroneous_readings"] = float(acc_err[k, j].mean())
            m[f"{s}.max_abs_slip"] = float(slip[k, j].max())
        metrics.append(m)
    return metrics, defs


def course_runs(ds: xr.Dataset) -> list[dict[str, dict[str, Any]]]:
    """Per member of a :func:`courses_dataset`, per set-up: its ``T_p_s`` (s) and, one
    value per course seed, ``poles_touched``, ``max_lateral_deviation_m`` (m),
    ``time_to_goal_s`` (s, ``None``: not reached), ``accepted_erroneous_readings`` and
    ``min_clearance_m`` (m)."""
    labels = [str(s) for s in ds["setup"].values]
    T_p = [float(x) for x in ds["T_p"].values]
    out = []
    for k in range(ds.sizes["member"]):
        runs: dict[str, Any] = {}
        for j, s in enumerate(labels):
            runs[s] = {
                "T_p_s": T_p[j],
                "poles_touched": ds["poles_touched"].values[k, j].tolist(),
                "max_lateral_deviation_m": ds["max_lateral_deviation_m"].values[k, j].tolist(),
                "time_to_goal_s": [_finite_or_none(x) for x in ds["time_to_goal_s"].values[k, j]],
                "accepted_erroneous_readings": ds["accepted_erroneous_readings"]
                .values[k, j]
                .tolist(),
                "min_clearance_m": ds["clearance"].values[k, j].min(-1).tolist(),
            }
        out.append(runs)
    return out


def course_statuses(ds: xr.Dataset) -> list[dict[str, Any]]:
    """Per member of a :func:`courses_dataset`: ``ok`` (every control step's solve of every
    set-up and seed returned diffrax's ``successful``; collisions are results, not
    failures), ``result`` (``"successful"`` or the first failing code's name),
    ``message`` and ``stats`` (``failed_steps``, ``steps``). :class:`CourseResult` has no
    status of its own: this is derived from its per-step result codes."""
    names = {int(item._value): name for name, item in diffrax.RESULTS._name_to_item.items()}
    codes = ds["result"].values.astype(np.int64)
    out = []
    for k in range(codes.shape[0]):
        bad = codes[k][codes[k] != 0]
        ok = not bad.size
        out.append(
            {
                "ok": ok,
                "result": "successful" if ok else names.get(int(bad[0]), str(int(bad[0]))),
                "message": "" if ok else f"{int(bad.size)} control step solve(s) not successful",
                "stats": {"failed_steps": int(bad.size), "steps": int(codes[k].size)},
            }
        )
    return out
