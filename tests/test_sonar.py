"""Sonar ring, crosstalk and EERUF (jaxslip.sensing.sonar) against hand geometry and Monte-Carlo
error bars."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxslip.sensing import sonar as S

C = S.SPEED_OF_SOUND
POSE0 = jnp.array([0.0, 0.0, 0.0])


def _ranges(ring, world, pose=POSE0):
    return np.asarray(S.true_ranges(ring, world, pose))


# --------------------------------------------------------------------------------------
# Ray casting against hand geometry


def test_wall_range_specular_and_diffuse():
    """A wall x = 2 in front of a ring of radius 0.6 at the origin."""
    world = S.World(walls=[[2.0, -5.0, 2.0, 5.0]])
    spec = _ranges(S.SonarRing(), world)
    assert spec[0] == pytest.approx(1.4, abs=1e-12)  # perpendicular on the beam axis
    # Sensor 1 points at 15 deg, its beam (+-12.5 deg) misses the normal: no specular echo.
    assert spec[1] > 1e5
    diff = _ranges(S.SonarRing(walls="diffuse"), world)
    # Diffuse: the nearest in-beam point lies on the beam edge at 15 - 12.5 = 2.5 deg.
    x1 = 0.6 * np.cos(np.deg2rad(15.0))
    assert diff[1] == pytest.approx((2.0 - x1) / np.cos(np.deg2rad(2.5)), rel=1e-12)
    assert diff[0] == pytest.approx(1.4, abs=1e-12)
    # Sensors facing away see nothing.
    assert np.all(spec[7:18] > 1e5) and np.all(diff[7:18] > 1e5)


def test_wall_segment_end_limits_range():
    """A short segment whose perpendicular foot is off the segment: specular misses it,
    diffuse ranges to the in-beam end point."""
    ring = S.SonarRing(walls="diffuse")
    world = S.World(walls=[[2.0, 0.1, 2.0, 1.0]])
    r = _ranges(ring, world)
    assert r[0] == pytest.approx(np.hypot(1.4, 0.1), rel=1e-12)  # end point at 4.1 deg
    assert _ranges(S.SonarRing(), world)[0] > 1e5


def test_pole_ranges():
    ring = S.SonarRing()
    # 8-mm pole on sensor 6's axis (90 deg), 1.5 m from the centre.
    r = _ranges(ring, S.World(circles=[[0.0, 1.5, 0.004]]))
    assert r[6] == pytest.approx(1.5 - 0.6 - 0.004, abs=1e-12)
    # Sensors 5 and 7: the centre is 15 deg off axis; the disk is outside the 12.5-deg edge.
    assert r[5] > 1e5 and r[7] > 1e5
    # A thick pole straddling sensor 0's beam edge: the first hit is on the edge ray.
    rc, cx, cy = 0.2, 2.0, 0.45
    r = _ranges(ring, S.World(circles=[[cx, cy, rc]]))
    half = np.deg2rad(12.5)
    e = np.array([np.cos(half), np.sin(half)])
    w = np.array([cx - 0.6, cy])
    assert np.degrees(np.arctan2(w[1], w[0])) > 12.5  # centre outside the beam
    proj = w @ e
    s = proj - np.sqrt(rc**2 - (w @ w - proj**2))
    assert r[0] == pytest.approx(s, rel=1e-10)
    # A robot-sized circle nearest along its centre line.
    r = _ranges(ring, S.World(circles=[[3.0, 0.0, 0.3]]))
    assert r[0] == pytest.approx(3.0 - 0.6 - 0.3, abs=1e-12)


def test_echo_threshold_cuts_thin_poles():
    """Amplitude s / r^2 with s = sqrt(d / 0.1 m): an 8-mm pole fades at sqrt(s / 0.02)."""
    ring = S.SonarRing(max_range=10.0)
    s = np.sqrt(0.008 / 0.1)
    r_max = np.sqrt(s / 0.02)
    near = S.World(circles=[[0.6 + r_max - 0.05, 0.0, 0.004]])
    far = S.World(circles=[[0.6 + r_max + 0.05, 0.0, 0.004]])
    assert _ranges(ring, near)[0] < 1e5
    assert _ranges(ring, far)[0] > 1e5


def test_pose_rotates_and_translates():
    world = S.World(walls=[[2.0, -5.0, 2.0, 5.0]])
    pose = jnp.array([-1.0, 0.5, np.pi / 2])  # sensor 18 (270 deg body) now points at -y...
    r = _ranges(S.SonarRing(), world, pose)
    # ... and sensor 18 + 6 = 0 mod 24 -> body angle -90 deg points at world +x: sensor 18.
    assert r[18] == pytest.approx(2.0 - (-1.0) - 0.6, abs=1e-12)


# --------------------------------------------------------------------------------------
# Crosstalk paths


def test_crosstalk_path_via_wall_where_heron_says():
    ring = S.SonarRing(beam_width=np.deg2rad(40.0))
    world = S.World(walls=[[2.0, -5.0, 2.0, 5.0]])
    L = np.asarray(S.critical_paths(ring, world, POSE0))
    p0 = np.array([0.6, 0.0])
    p1 = 0.6 * np.array([np.cos(np.deg2rad(15)), np.sin(np.deg2rad(15))])
    mirror = np.array([4.0 - p1[0], p1[1]])
    assert L[0, 1] == pytest.approx(np.linalg.norm(mirror - p0), rel=1e-12)
    assert L[1, 0] == pytest.approx(L[0, 1], rel=1e-12)
    assert L[0, 0] == pytest.approx(2.8, abs=1e-12)
    # With the default 25-deg beam the mirror point is outside sensor 1's beam: no path.
    L25 = np.asarray(S.critical_paths(S.SonarRing(), world, POSE0))
    assert L25[0, 1] > 1e5
    # Sensors on the far side of the ring have no path through this wall.
    assert np.all(L[12, :] > 1e5)


def test_crosstalk_path_via_pole():
    ring = S.SonarRing(beam_width=np.deg2rad(40.0))
    # A pole at 7.5 deg, 2 m out: inside the beams of sensors 0 (0 deg) and 1 (15 deg).
    a = np.deg2rad(7.5)
    c = 2.0 * np.array([np.cos(a), np.sin(a)])
    rc = 0.02
    L = np.asarray(S.critical_paths(ring, S.World(circles=[[c[0], c[1], rc]]), POSE0))
    p0 = np.array([0.6, 0.0])
    p1 = 0.6 * np.array([np.cos(2 * a), np.sin(2 * a)])
    expect = np.linalg.norm(c - p0) + np.linalg.norm(c - p1) - 2 * rc
    assert L[0, 1] == pytest.approx(expect, rel=1e-12)
    assert L[2, 0] > 1e5  # sensor 2 (30 deg +- 20) does not see it: 22.5 deg off
    assert L[23, 1] > 1e5


# --------------------------------------------------------------------------------------
# Schedules and the EERUF filter


def _planted(schedule, n_periods=12):
    """Four sensors, T_p = 0.1 s; sensor 0's burst reaches sensor 1 after 30 ms through a
    10.3-m critical path, i.e. 5 ms into sensor 1's window (it fires at T_lag = 25 ms),
    earlier than sensor 1's own echo from 2 m (11.7 ms). Sensor 2 has a clean echo at 1.5 m."""
    ring = S.SonarRing(n_sensors=4)
    big = 1e6
    L = np.full((4, 4), big)
    L[0, 1] = 0.030 * C
    L[1, 1] = 2 * 2.0
    L[2, 2] = 2 * 1.5
    noise = S.NoiseModel(noise_rate=0.0, foreign_exposure=0.0, jitter=0.0)
    return S.simulate_firings(jax.random.key(0), ring, L, schedule, noise, n_periods, 2)


def test_conventional_reports_planted_crosstalk():
    tr = _planted(S.ConventionalSchedule(T_p=0.1, stride=1))
    np.testing.assert_allclose(np.asarray(tr.T_echo[:, 1]), 0.005, atol=1e-12)
    assert np.all(np.asarray(tr.erroneous[:, 1])) and np.all(np.asarray(tr.cause[:, 1]) == 1)
    assert np.all(np.asarray(tr.accepted))
    np.testing.assert_allclose(np.asarray(tr.T_echo[:, 2]), 3.0 / C, atol=1e-12)
    assert not np.any(np.asarray(tr.erroneous[:, 2]))


def test_eeruf_rejects_planted_crosstalk_and_keeps_true_echo():
    wb = np.array([0.0, 0.003, 0.0, 0.0])  # sensor 1 alternates by 3 ms > T_delta
    sch = S.EERUFSchedule(T_p=0.1, T_wait_a=np.zeros(4), T_wait_b=wb, T_delta=1e-3, stride=1)
    tr = _planted(sch)
    T1 = np.asarray(tr.T_echo[:, 1])
    # The crosstalk moves with sensor 1's alternating delay: 5 ms, 2 ms, 5 ms, ...
    np.testing.assert_allclose(T1[0::2], 0.005, atol=1e-12)
    np.testing.assert_allclose(T1[1::2], 0.002, atol=1e-12)
    assert np.all(np.asarray(tr.erroneous[:, 1]))
    assert not np.any(np.asarray(tr.accepted[:, 1]))  # every planted T_err rejected
    acc2 = np.asarray(tr.accepted[:, 2])
    assert not acc2[0] and np.all(acc2[1:])  # the true echo is kept (after the first)
    np.testing.assert_allclose(np.asarray(tr.T_echo[:, 2]), 3.0 / C, atol=1e-12)


def test_eeruf_filter_and_firing_times():
    T = jnp.array([[0.010], [0.0105], [0.013], [0.0135]])
    np.testing.assert_array_equal(
        np.asarray(S.eeruf_accept(T, 1e-3))[:, 0], [False, True, False, True]
    )
    sch = S.EERUFSchedule.default(0.2, n_sensors=24)
    t = np.asarray(sch.firing_times(24, jnp.arange(2)))
    lag = np.asarray(sch.T_lag(24))
    np.testing.assert_allclose(t[0], lag + np.asarray(sch.T_wait_a), atol=1e-15)
    np.testing.assert_allclose(t[1], 0.2 + lag + np.asarray(sch.T_wait_b), atol=1e-15)
    # Stride 7: sensor 7 fires second, T_i_nom = T_p / N after sensor 0.
    assert lag[7] == pytest.approx(0.2 / 24) and lag[0] == 0.0
    assert sorted(np.round(lag / (0.2 / 24)).astype(int)) == list(range(24))


def test_conventional_period_from_threshold():
    ring = S.SonarRing()
    T_idle = 2 * np.sqrt(1 / 0.02) / C - 2 * 3.0 / C
    assert float(S.conventional_period(ring)) == pytest.approx(24 * (6.0 / C + T_idle))


def test_bad_input_names_the_field():
    with pytest.raises(ValueError, match="beam_width"):
        S.SonarRing(beam_width=4.0)
    with pytest.raises(ValueError, match="SonarRing.walls"):
        S.SonarRing(walls="rough")
    with pytest.raises(ValueError, match="T_delta"):
        S.EERUFSchedule(T_p=0.1, T_wait_a=np.zeros(24), T_wait_b=np.zeros(24), T_delta=0.0)
    with pytest.raises(ValueError, match="stride"):
        S.ConventionalSchedule(T_p=0.1, stride=6).T_lag(24)
    with pytest.raises(ValueError, match="foreign_exposure"):
        S.NoiseModel(foreign_exposure=1.5)
    with pytest.raises(ValueError, match="World.walls"):
        S.World(walls=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="T_p must be >= T_wind"):
        S.rate_sweep(jax.random.key(0), S.SonarRing(), S.NoiseModel(), [0.02], 2, 4)


# --------------------------------------------------------------------------------------
# Monte-Carlo claims


@pytest.fixture(scope="module")
def sweeps():
    ring, noise = S.SonarRing(), S.NoiseModel()
    T_p = [1.0, 0.05]
    return [S.rate_sweep(jax.random.key(s), ring, noise, T_p, 24, 20) for s in (11, 12)]


def test_rates_reproduce_across_seeds(sweeps):
    a, b = sweeps
    for sched in ("conventional", "eeruf"):
        for num, den in (("errors", "firings"), ("missed", "obstacle_firings")):
            pa, sa = a.rate(sched, num, den)
            pb, sb = b.rate(sched, num, den)
            assert np.all(sa > 0) or num == "errors"
            z = np.abs(pa - pb) / np.sqrt(sa**2 + sb**2 + 1e-12)
            assert np.all(z < 4.0), (sched, num, pa, pb, sa, sb)


def test_eeruf_fewer_errors_and_conventional_degrades(sweeps):
    for sw in sweeps:
        pc, sc = sw.rate("conventional", "errors")
        pe, se = sw.rate("eeruf", "errors")
        # At 20 Hz, crosstalk dominates the conventional schedule ...
        assert pc[1] > pc[0] + 3 * np.hypot(sc[0], sc[1])
        # ... and EERUF cuts the accepted errors by at least 5x at both rates (bound at 3 SE).
        assert np.all(pe + 3 * se < pc / 5)
        # EERUF at 20x the crosstalk-free rate beats conventional firing at that rate.
        assert pe[1] + 3 * se[1] < pc[0]


# --------------------------------------------------------------------------------------
# Avoidance law


def test_avoidance_law_steers_around_a_pole_ahead():
    from jaxslip.sensing import avoidance as A

    ring = S.SonarRing()
    law = A.AvoidanceLaw(goal=jnp.array([10.0, 0.0]))
    P, U = ring.placement(POSE0)
    half = 0.5 * ring.beam_width
    free = np.asarray(law.command(POSE0, P, U, half, jnp.full(24, jnp.inf)))
    np.testing.assert_allclose(free, [1.0, 0.0], atol=1e-12)  # straight to the goal, v_max
    # A pole 0.6 m ahead of sensor 0: heading 0 is blocked, the law turns to the nearest
    # free heading (50 deg: the three beam points must clear the 0.75-m half-width lane).
    r = jnp.full(24, jnp.inf).at[0].set(0.6)
    v = np.asarray(law.command(POSE0, P, U, half, r))
    ang = np.degrees(np.arctan2(v[1], v[0]))
    assert abs(ang) == pytest.approx(50.0) and np.hypot(*v) <= 1.0 + 1e-12
    # Blocked all round: stop.
    v = np.asarray(law.command(POSE0, P, U, half, jnp.full(24, 0.3)))
    np.testing.assert_allclose(v, 0.0, atol=1e-12)


@pytest.mark.slow
def test_course_eeruf_reaches_goal():
    from jaxslip.sensing import avoidance as A
    from jaxslip.vehicles import OmniRobot

    ring = S.SonarRing()
    world = A.pole_course(jax.random.key(100))
    law = A.AvoidanceLaw(goal=jnp.array([15.0, 0.0]))
    r = A.run_course(jax.random.key(0), OmniRobot(wheel_angles=False), ring,
                     S.EERUFSchedule.default(0.05), S.NoiseModel(), world, law,
                     jnp.zeros(3), 0.05, 25.0)  # fmt: skip
    assert int(np.max(np.asarray(r.result))) == 0
    assert np.hypot(float(r.pose[-1, 0]) - 15.0, float(r.pose[-1, 1])) < 0.3


# --------------------------------------------------------------------------------------
# The rate sweep's dataset, table and key figures (hand counts)


def _hand_sweep(conv_errors, eeruf_errors, firings=100.0, seed=None):
    """Two periods (0.5 s, 0.1 s) x two trials, every count but ``errors`` fixed."""

    def stats(errors):
        e = np.asarray(errors, dtype=float)
        f = np.full_like(e, firings)
        return S.TrialStats(f, 2 * e, e, f - e, f / 2, e / 2, e, 0 * e, 0 * e)

    T_p = np.array([0.5, 0.1])
    return S.RateSweep(T_p, {"conventional": stats(conv_errors), "eeruf": stats(eeruf_errors)},
                       seed=seed)  # fmt: skip


def test_rate_sweep_dataset_table_and_key_figures():
    sweep = _hand_sweep([[2, 4], [10, 20]], [[0, 0], [1, 1]], seed=np.array([5, 6]))
    p, se = sweep.rates()["conventional"]["error_rate"]
    np.testing.assert_allclose(p, [0.03, 0.15], rtol=1e-12)
    # Cluster SE at T_p = 0.5 s: residuals n - p d = (-1, 1), sqrt(2 / 1 * 2) / 200.
    assert se[0] == pytest.approx(0.01, rel=1e-12)
    assert sweep.ok and sweep.status == "successful"

    ds = sweep.to_xarray()
    assert dict(ds.sizes) == {"member": 1, "schedule": 2, "rate": 2, "trial": 2}
    assert list(ds["schedule"].values) == ["conventional", "eeruf"]
    np.testing.assert_allclose(ds["error_rate"].values, [[0.03, 0.15], [0.0, 0.01]], rtol=1e-12)
    np.testing.assert_allclose(ds["error_rate_se"].values[0, 0], 0.01, rtol=1e-12)
    np.testing.assert_array_equal(ds["errors"].values[0], [[2, 4], [10, 20]])
    np.testing.assert_allclose(ds["firing_rate"].values, [2.0, 10.0])
    assert ds["T_p"].attrs["units"] == "s" and ds["firing_rate"].attrs["units"] == "Hz"
    assert all(ds[v].attrs["units"] == "1" for v in ds.data_vars if v != "status")
    assert list(ds["seed"].values) == [5, 6] and int(ds["status"].values[0]) == 0

    table = S.rate_table(sweep)
    assert [r["T_p_s"] for r in table] == [0.5, 0.1]
    assert table[1]["eeruf_error_rate"] == pytest.approx(0.01)
    assert table[0]["error_ratio_conventional_over_eeruf"] is None  # EERUF passed on none
    assert table[1]["error_ratio_conventional_over_eeruf"] == pytest.approx(15.0)
    assert len(table[0]) == 3 + 2 * 2 * len(S.RATE_QUANTITIES)

    m, defs = S.rate_metrics(sweep)
    assert set(m) == set(defs)
    assert m["conventional_error_rate_Tp_0.1s"] == pytest.approx(0.15)
    assert m["error_ratio_conventional_over_eeruf_Tp_0.5s"] is None
    # EERUF at 10 Hz is below conventional firing's 3 % at the slowest 2 Hz: 5x faster.
    assert m["eeruf_speedup_at_conventional_slowest_error"] == pytest.approx(5.0)
    # Conventional at 10 Hz (15 %) is beyond 1.5 x its 3 %: only 2 Hz qualifies.
    assert m["conventional_max_rate_within_1.5x_of_slowest_error_hz"] == pytest.approx(2.0)

    idle = _hand_sweep([[0, 0], [0, 0]], [[0, 0], [0, 0]], firings=0.0)
    assert not idle.ok and idle.status == "no_firings_or_non_finite_counts"
    assert int(idle.to_xarray()["status"].values[0]) == 1 and "seed" not in idle.to_xarray()


def test_crosstalk_free_period_is_the_conventional_period_in_numpy():
    ring = S.SonarRing()
    T = S.crosstalk_free_period(ring)
    assert isinstance(T, float)
    assert T == pytest.approx(float(S.conventional_period(ring)), rel=1e-12)
    # A threshold so high that no echo outlasts the window: T_idle = 0.
    loud = S.SonarRing(echo_threshold=1.0)
    assert S.crosstalk_free_period(loud) == pytest.approx(24 * 6.0 / C, rel=1e-12)


def test_pooled_rate_sweep_pools_the_seeds_trials(sweeps):
    seen = []

    def progress(seeds):
        seen.append(list(seeds))
        return seeds

    pooled = S.pooled_rate_sweep([11, 12], S.SonarRing(), S.NoiseModel(), [1.0, 0.05], 24, 20,
                                 progress=progress)  # fmt: skip
    assert seen == [[11, 12]]
    assert list(pooled.seed) == [11] * 24 + [12] * 24
    for sched in ("conventional", "eeruf"):
        for f in ("errors", "missed", "firings"):
            want = np.concatenate([np.asarray(getattr(s.stats[sched], f)) for s in sweeps], 1)
            np.testing.assert_array_equal(np.asarray(getattr(pooled.stats[sched], f)), want)
    assert list(pooled.to_xarray()["seed"].values) == list(pooled.seed)


# --------------------------------------------------------------------------------------
# Many course runs: dataset, figures, statuses (hand trajectories)


def _hand_runs():
    """Two robots x two course seeds x three 0.5-s steps, one set-up: robot 0 drives along
    x at 1 m/s and reaches the goal (2, 0) on seed 0; robot 1's second step failed."""
    from jaxslip.sensing import avoidance as A

    B, Sd, K = 2, 2, 3
    t = np.broadcast_to(np.array([0.5, 1.0, 1.5]), (B, Sd, K))
    x = np.broadcast_to(np.array([0.5, 1.0, 1.5]), (B, Sd, K)).copy()
    x[0, 0, 2] = 2.0  # robot 0, seed 0: at the goal at t = 1.5 s
    y = np.zeros((B, Sd, K))
    y[1, :, 1] = -0.4  # robot 1 swerves
    pose = np.stack([x, y, np.zeros((B, Sd, K))], axis=-1)
    ones = np.ones((B, Sd, K))
    result = np.zeros((B, Sd, K))
    result[1, 0, 1] = 1  # max_steps_reached
    contacts = np.zeros((B, Sd, K))
    contacts[1, 1, 2] = 2.0
    run = A.CourseResult(t, pose, ones, 0.3 * ones, ones, 24 * ones, 0.1 * ones, result, contacts)
    return A, run


def test_courses_dataset_figures_and_statuses():
    A, run = _hand_runs()
    ds = A.courses_dataset({"eeruf": run}, {"eeruf": 0.05}, [3, 4], start=[0.0, 0.0],
                           goal=[2.0, 0.0], goal_tolerance=0.1)  # fmt: skip
    assert dict(ds.sizes) == {"member": 2, "setup": 1, "seed": 2, "step": 3}
    assert ds["X"].attrs["units"] == "m" and ds["time_to_goal_s"].attrs["units"] == "s"
    assert ds["time"].attrs["units"] == "s" and float(ds["T_p"].values[0]) == 0.05
    tg = ds["time_to_goal_s"].values[:, 0]
    assert tg[0, 0] == 1.5 and np.isnan(tg[0, 1]) and np.all(np.isnan(tg[1]))
    np.testing.assert_allclose(ds["path_length_m"].values[0, 0], [2.0, 1.5])
    np.testing.assert_allclose(ds["path_length_m"].values[1, 0, 0], 0.5 + 2 * np.hypot(0.5, 0.4))
    np.testing.assert_allclose(ds["max_lateral_deviation_m"].values[1, 0], 0.4)
    np.testing.assert_allclose(ds["accepted_erroneous_readings"].values, 3.0)
    assert list(ds["status"].values) == [0, 1]

    metrics, defs = A.course_metrics(ds)
    assert set(metrics[0]) == {f"eeruf.{k}" for k in A.COURSE_METRICS} == set(defs)
    assert "T_p = 0.05 s" in defs["eeruf.time_to_goal_s"]
    assert metrics[0]["eeruf.time_to_goal_s"] == 1.5  # the mean over the seeds that reached it
    assert metrics[0]["eeruf.reached_goal_fraction"] == 0.5
    assert metrics[1]["eeruf.time_to_goal_s"] is None
    assert metrics[1]["eeruf.poles_touched"] == 1.0  # 0 and 2 over the two seeds
    assert metrics[1]["eeruf.min_clearance_m"] == pytest.approx(0.3)
    assert metrics[0]["eeruf.max_abs_slip"] == pytest.approx(0.1)

    runs = A.course_runs(ds)
    assert runs[0]["eeruf"]["time_to_goal_s"] == [1.5, None]
    assert runs[1]["eeruf"]["poles_touched"] == [0.0, 2.0] and runs[1]["eeruf"]["T_p_s"] == 0.05

    ok, bad = A.course_statuses(ds)
    assert ok == {"ok": True, "result": "successful", "message": "",
                  "stats": {"failed_steps": 0, "steps": 6}}  # fmt: skip
    assert not bad["ok"] and bad["result"] == "max_steps_reached"
    assert bad["stats"]["failed_steps"] == 1 and "1 control step" in bad["message"]


def test_course_paths_draw_the_first_seed_of_each_setup():
    from jaxslip.plot import sonar as draw

    A, run = _hand_runs()
    ds = A.courses_dataset({"a": run, "b": run}, {"a": 0.05, "b": 1.0}, [3, 4], start=[0.0, 0.0],
                           goal=[2.0, 0.0], goal_tolerance=0.1)  # fmt: skip
    world = S.World(circles=[[1.0, 1.0, 0.004]])
    fig = draw.course_paths(ds, world, member_labels=["mu 0.8", "mu 0.1"], body_radius=0.6)
    assert [ax.get_title() for ax in fig.axes] == [
        "a (T_p = 0.05 s), course seed 3; body radius 0.6 m",
        "b (T_p = 1 s), course seed 3; body radius 0.6 m",
    ]
    lines = fig.axes[0].lines
    assert [ln.get_label() for ln in lines[1:3]] == ["mu 0.8 (0 poles touched)",
                                                     "mu 0.1 (0 poles touched)"]  # fmt: skip
    np.testing.assert_allclose(lines[1].get_xdata(), [0.5, 1.0, 2.0])  # seed 3 reached (2, 0)
    np.testing.assert_allclose(lines[2].get_ydata(), [0.0, -0.4, 0.0])


def test_run_courses_is_run_course_for_every_robot_and_seed():
    import jaxslip
    from jaxslip.sensing import avoidance as A
    from jaxslip.simulation.integrate import SolverConfig
    from jaxslip.tires.traction import SmoothPiecewiseLinear
    from jaxslip.vehicles import OmniRobot

    robots = [OmniRobot(curve=SmoothPiecewiseLinear(mu_peak=m), wheel_angles=False)
              for m in (0.8, 0.3)]  # fmt: skip
    worlds = [A.pole_course(jax.random.key(100 + s), rows=1) for s in (0, 1)]
    stacked = jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *worlds)
    ring, noise = S.SonarRing(), S.NoiseModel()
    sch, law = S.EERUFSchedule.default(0.05), A.AvoidanceLaw(goal=jnp.array([3.0, 0.0]))
    solver = SolverConfig(solver="Tsit5", rtol=1e-4, atol=1e-6, max_steps=4096)
    args = (ring, sch, noise, law, [0.0, 0.0, 0.0], 0.05, 0.1)
    runs = A.run_courses(jaxslip.stack_models(robots), stacked, [0, 1], *args, solver=solver)
    assert np.asarray(runs.pose).shape == (2, 2, 2, 3) and isinstance(runs.pose, np.ndarray)
    one = A.run_course(jax.random.key(1), robots[1], ring, sch, noise, worlds[1], law,
                       jnp.zeros(3), 0.05, 0.1, solver=solver)  # fmt: skip
    for f in ("pose", "speed", "errors", "fired", "slip", "result"):
        np.testing.assert_allclose(getattr(runs, f)[1, 1], np.asarray(getattr(one, f)),
                                   rtol=1e-9, atol=1e-12, err_msg=f)  # fmt: skip
    assert float(runs.pose[0, 0, -1, 0]) > 0.0  # it set off toward the goal
