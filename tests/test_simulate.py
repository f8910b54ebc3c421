"""Entry points: ``simulate``, ``simulate_batch``, ``stack_models``, ``SolverConfig``.

Batched solves are checked against loops of single solves, failures against the member
that was built to fail, and solver choices against a tight reference solve.
"""

import dataclasses

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxslip
from jaxslip import (
    BiParametric,
    PiecewiseLinear,
    SingleWheel,
    SolverConfig,
    Trapezoid,
    simulate,
    simulate_batch,
    solver_names,
    stack_models,
)
from jaxslip.simulation.integrate import TRACE_COUNTS

TORQUE = Trapezoid(peak=1.5, t_start=0.5, t_rise=1.0, t_hold=2.0, t_fall=1.0)
ROLLING = jnp.array([0.0, 3.0, 0.0, 10.0])  # v = r thetadot: rolling at 10 rad/s
N_SAVE = 5  # one save-grid size throughout, so that compiled solves are reused
TIGHT = SolverConfig(rtol=1e-10, atol=1e-12)


def wheel(mu_peak, **kw):
    return SingleWheel(curve=PiecewiseLinear(mu_peak=mu_peak), torque=TORQUE, **kw)


def stack_solutions(sols):
    return jax.tree.map(lambda *x: jnp.stack(x), *sols)


@pytest.fixture(scope="module")
def reference_solution():
    """A tight solve of the mu_peak = 0.3 wheel from rolling, 2 s, 5 save points."""
    sol = simulate(wheel(0.3), ROLLING, t1=2.0, n_save=N_SAVE, config=TIGHT)
    assert sol.failures() == []
    return sol


# --------------------------------------------------------------------------------------
# simulate_batch == loop of simulate
# --------------------------------------------------------------------------------------


def test_batch_equals_loop(allclose):
    params = [(0.1, 2.0), (0.3, 2.5), (0.8, 1.5)]
    models = [wheel(mu, mass=m) for mu, m in params]
    batch = stack_models(models)
    sol = simulate_batch(batch, t1=6.0, n_save=N_SAVE)
    loop = stack_solutions([simulate(m, t1=6.0, n_save=N_SAVE) for m in models])
    assert sol.ys.shape == (3, N_SAVE, 4)
    assert np.all(np.asarray(sol.ok))
    assert allclose(sol, loop, rtol=1e-8, atol=1e-10)
    # Per-member initial states.
    y0 = jnp.stack([jnp.zeros(4), ROLLING, 0.5 * ROLLING])
    sol_y0 = simulate_batch(batch, y0, t1=6.0, n_save=N_SAVE)
    loop_y0 = stack_solutions(
        [simulate(m, y, t1=6.0, n_save=N_SAVE) for m, y in zip(models, y0, strict=True)]
    )
    assert allclose(sol_y0, loop_y0, rtol=1e-8, atol=1e-10)
    assert not allclose(sol_y0, sol)  # the comparison can fail


def test_stack_models_keeps_float64_numpy_and_checks_structure():
    batch = stack_models([wheel(0.1), wheel(0.3)])
    assert isinstance(batch.curve.mu_peak, np.ndarray)
    assert batch.curve.mu_peak.dtype == np.float64
    np.testing.assert_array_equal(batch.curve.mu_peak, [0.1, 0.3])
    with pytest.raises(ValueError, match="model 1 differs"):
        stack_models([wheel(0.1), SingleWheel(curve=BiParametric(mu_max=0.3), torque=TORQUE)])
    with pytest.raises(ValueError, match="at least one"):
        stack_models([])
    with pytest.raises(ValueError, match="leading batch axis"):
        simulate_batch(wheel(0.3), t1=1.0)


@pytest.mark.parametrize("group_size", [1, 3])
def test_members_in_lockstep_groups(group_size):
    """``group_size`` solves the batch a group at a time (3 of 4: a group and a short last
    group, filled): the same states, failures and per-member step counts as the whole
    batch in lockstep."""
    config = SolverConfig(solver="Tsit5", max_steps=2000)
    grouped = dataclasses.replace(config, group_size=group_size)
    models = stack_models([wheel(mu) for mu in (0.3, 0.5, 1000.0, 0.8)])
    y0 = jnp.stack([ROLLING, 0.5 * ROLLING, ROLLING, 0.8 * ROLLING])
    ref = simulate_batch(models, y0, t1=2.0, n_save=N_SAVE, config=config)
    sol = simulate_batch(models, y0, t1=2.0, n_save=N_SAVE, config=grouped)
    assert [f["member"] for f in sol.failures()] == [2]
    assert sol.failures()[0]["result"] == "max_steps_reached"
    np.testing.assert_allclose(sol.ys, ref.ys, rtol=1e-10, atol=1e-12)  # NaN where failed
    np.testing.assert_array_equal(sol.num_steps, ref.num_steps)

    # Shared initial state, and a gradient through the groups equal to the lockstep one.
    def loss(mu, cfg):
        ms = stack_models([wheel(mu), wheel(2.0 * mu), wheel(0.5 * mu), wheel(1.5 * mu)])
        s = simulate_batch(ms, ROLLING, t1=1.0, n_save=N_SAVE, config=cfg)
        return jnp.sum(s.ys[:, -1, 1])

    cfg = SolverConfig(solver="Tsit5", rtol=1e-8, atol=1e-10)
    g_ref = jax.grad(loss)(0.3, cfg)
    g = jax.grad(loss)(0.3, dataclasses.replace(cfg, group_size=group_size))
    np.testing.assert_allclose(g, g_ref, rtol=1e-9)
    assert abs(float(g_ref)) > 1e-3  # the check can fail


# --------------------------------------------------------------------------------------
# Compilation
# --------------------------------------------------------------------------------------


def test_no_recompilation_for_new_parameter_values():
    ts = jnp.linspace(0.0, 2.0, N_SAVE)
    simulate(wheel(0.3), ROLLING, t1=2.0, ts=ts)
    n_single = TRACE_COUNTS["simulate"]
    a = simulate(wheel(0.5, mass=3.0, radius=0.25), ROLLING * 1.1, t1=2.5, ts=ts + 0.1)
    b = simulate(wheel(0.7), 0.5 * ROLLING, t0=0.1, t1=1.5, ts=ts * 0.5 + 0.1)
    assert TRACE_COUNTS["simulate"] == n_single
    assert not np.allclose(a.ys, b.ys)
    # A new structure does trace again: the counter works (a cheap explicit solve).
    simulate(
        jaxslip.IdealRollingWheel(), t1=1.0, n_save=2, config=SolverConfig(solver="Euler", dt0=0.5)
    )
    assert TRACE_COUNTS["simulate"] == n_single + 1

    # Batches of three with per-member initial states (the shapes of test_batch_equals_loop).
    y0 = jnp.stack([ROLLING, 0.5 * ROLLING, jnp.zeros(4)])
    simulate_batch(stack_models([wheel(0.3), wheel(0.4), wheel(0.5)]), y0, t1=2.0, ts=ts)
    n_batch = TRACE_COUNTS["simulate_batch"]
    other = stack_models([wheel(0.6), wheel(0.9, mass=4.0), wheel(0.2, radius=0.4)])
    simulate_batch(other, 0.5 * y0, t1=3.0, ts=ts + 0.5)
    assert TRACE_COUNTS["simulate_batch"] == n_batch


# --------------------------------------------------------------------------------------
# Failures
# --------------------------------------------------------------------------------------


def test_failed_member_is_reported_and_isolated():
    """An explicit solver on a stiff member: mu_peak = 1000 makes the rolling wheel's slip
    dynamics ~4e4 /s fast, far beyond Tsit5's stability at 2000 steps over 2 s, while the
    soft members need a few dozen steps."""
    config = SolverConfig(solver="Tsit5", max_steps=2000)
    mus = [0.3, 0.5, 1000.0, 0.8]
    models = [wheel(mu) for mu in mus]
    sol = simulate_batch(stack_models(models), ROLLING, t1=2.0, n_save=N_SAVE, config=config)
    fails = sol.failures()
    assert [f["member"] for f in fails] == [2]
    assert fails[0]["result"] == "max_steps_reached"
    assert "max_steps" in fails[0]["message"]
    assert list(sol.status_names()) == ["successful"] * 2 + ["max_steps_reached", "successful"]
    np.testing.assert_array_equal(sol.ok, [True, True, False, True])
    assert np.all(np.isnan(np.asarray(sol.ys[2])))
    assert int(sol.num_steps[2]) == 2000
    for i in (0, 1, 3):
        alone = simulate(models[i], ROLLING, t1=2.0, n_save=N_SAVE, config=config)
        assert alone.failures() == []
        np.testing.assert_allclose(sol.ys[i], alone.ys, rtol=1e-10, atol=1e-12)
        assert int(sol.num_steps[i]) == int(alone.num_steps) < 200
    # The failing member alone fails the same way; an unbatched failure has no member index.
    alone = simulate(models[2], ROLLING, t1=2.0, n_save=N_SAVE, config=config)
    assert alone.failures() == [
        {"member": None, "result": "max_steps_reached", "message": fails[0]["message"]}
    ]
    assert not bool(alone.ok)
    assert np.all(np.isnan(np.asarray(alone.ys)))
    # The default stiff solver handles the same member.
    ok = simulate(models[2], ROLLING, t1=2.0, n_save=N_SAVE)
    assert ok.failures() == [] and np.all(np.isfinite(np.asarray(ok.ys)))


# --------------------------------------------------------------------------------------
# Solvers and configuration
# --------------------------------------------------------------------------------------

SOLVER_CASES = [
    ("Kvaerno5", {}, 1e-4),
    ("Tsit5", {"max_steps": 2000}, 1e-4),  # the configuration of the failure test
    ("Dopri5", {}, 1e-4),
    pytest.param("Kvaerno3", {"root_finder": "chord"}, 1e-4, marks=pytest.mark.slow),
    ("ImplicitEuler", {"dt0": 1e-3}, 2e-2),  # first order
    ("Euler", {"dt0": 1e-4, "max_steps": 30_000}, 2e-2),  # constant steps, first order
]


@pytest.mark.parametrize(
    ("name", "kw", "tol"),
    SOLVER_CASES,
    ids=["Kvaerno5", "Tsit5", "Dopri5", "Kvaerno3", "ImplicitEuler", "Euler"],
)
def test_diffrax_solvers_by_name(name, kw, tol, reference_solution):
    config = SolverConfig(solver=name, **kw)
    assert config.adaptive == (name != "Euler")
    sol = simulate(wheel(0.3), ROLLING, t1=2.0, n_save=N_SAVE, config=config)
    assert sol.failures() == []
    np.testing.assert_allclose(sol.ys, reference_solution.ys, rtol=tol, atol=tol)
    if name == "Euler":
        assert int(sol.num_steps) == 20_000  # 2 s / dt0


# Two-step / reversible methods whose stability region hugs the imaginary axis: on the
# dissipative slip dynamics (real negative eigenvalues) they go unstable (LeapfrogMidpoint)
# or shrink their steps to max_steps (ReversibleHeun). Measured, not a jaxslip defect.
NOT_DISSIPATIVE_STABLE = {"LeapfrogMidpoint", "ReversibleHeun"}


@pytest.mark.slow
@pytest.mark.parametrize("name", solver_names())
def test_every_listed_solver_runs(name, reference_solution):
    config = SolverConfig(solver=name, dt0=1e-3, max_steps=100_000)
    sol = simulate(wheel(0.3), ROLLING, t1=2.0, n_save=N_SAVE, config=config)
    ys = np.asarray(sol.ys)
    # Whatever the outcome, it is reported: NaN states exactly for a failed solve.
    assert np.all(np.isnan(ys)) == (not bool(sol.ok))
    if name in NOT_DISSIPATIVE_STABLE:
        return
    assert sol.failures() == []
    np.testing.assert_allclose(ys, reference_solution.ys, rtol=5e-2, atol=5e-2)


@pytest.mark.slow
@pytest.mark.parametrize("adjoint", ["direct", "backsolve"])
def test_other_adjoints_give_the_same_gradient(adjoint):
    def final_speed(mu, adjoint):
        m = SingleWheel(curve=BiParametric(mu_max=mu), torque=TORQUE)
        cfg = SolverConfig(rtol=1e-9, atol=1e-11, adjoint=adjoint)
        return simulate(m, ROLLING, t1=2.0, ts=jnp.array([2.0]), config=cfg).ys[-1, 1]

    g_ref = jax.grad(final_speed)(0.3, "recursive_checkpoint")
    g = jax.grad(final_speed)(0.3, adjoint)
    assert float(g) == pytest.approx(float(g_ref), rel=1e-5)


def test_checkpoints_keep_every_step():
    """``checkpoints=max_steps``: the reverse pass recomputes no step; on this short solve
    the same gradient as with diffrax's default checkpoints."""
    cfg = SolverConfig(solver="Tsit5", rtol=1e-8, atol=1e-10, max_steps=512)
    every = dataclasses.replace(cfg, checkpoints=10_000)
    assert every.make_adjoint().checkpoints == 512  # never more than max_steps
    assert isinstance(
        dataclasses.replace(every, adjoint="forward").make_adjoint(), diffrax.ForwardMode
    )

    def final_speed(mu, config):
        return simulate(wheel(mu), ROLLING, t1=1.0, n_save=N_SAVE, config=config).ys[-1, 1]

    g = jax.grad(final_speed)(0.3, every)
    assert float(g) == pytest.approx(float(jax.grad(final_speed)(0.3, cfg)), rel=1e-9)
    assert abs(float(g)) > 1e-3


def test_fixed_step_solver_needs_dt0():
    with pytest.raises(ValueError, match="dt0"):
        simulate(wheel(0.3), ROLLING, t1=0.1, n_save=2, config=SolverConfig(solver="Euler"))


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"solver": "RK4"}, "solver"),
        ({"solver": "kvaerno5"}, "solver"),
        ({"rtol": 0.0}, "rtol"),
        ({"rtol": -1e-6}, "rtol"),
        ({"rtol": float("nan")}, "rtol"),
        ({"atol": 0.0}, "atol"),
        ({"atol": float("inf")}, "atol"),
        ({"max_steps": 0}, "max_steps"),
        ({"max_steps": 10.5}, "max_steps"),
        ({"dt0": -1e-3}, "dt0"),
        ({"root_finder": "bisection"}, "root_finder"),
        ({"adjoint": "bogus"}, "adjoint"),
        ({"group_size": 0}, "group_size"),
        ({"group_size": 1.5}, "group_size"),
        ({"group_size": True}, "group_size"),
        ({"checkpoints": 0}, "checkpoints"),
        ({"checkpoints": 2.5}, "checkpoints"),
    ],
)
def test_bad_solver_config_raises_naming_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        SolverConfig(**kw)


def test_bad_solver_name_lists_allowed_names():
    with pytest.raises(ValueError) as err:
        SolverConfig(solver="RK4")
    for name in ("Kvaerno5", "Tsit5", "Dopri5", "ImplicitEuler"):
        assert name in str(err.value)
        assert name in solver_names()
    assert hash(SolverConfig()) == hash(SolverConfig())  # static: usable as a jit key


# --------------------------------------------------------------------------------------
# Arguments
# --------------------------------------------------------------------------------------


def test_y0_shape_errors():
    m = wheel(0.3)
    with pytest.raises(ValueError, match=r"y0 must have shape \(4,\)"):
        simulate(m, jnp.zeros(3), t1=1.0)
    with pytest.raises(ValueError, match=r"y0 must have shape \(4,\)"):
        simulate(m, jnp.zeros((1, 4)), t1=1.0)
    batch = stack_models([m, wheel(0.5), wheel(0.8)])
    with pytest.raises(ValueError, match=r"\(4,\) or \(3, 4\)"):
        simulate_batch(batch, jnp.zeros((2, 4)), t1=1.0)
    with pytest.raises(ValueError, match=r"\(4,\) or \(3, 4\)"):
        simulate_batch(batch, jnp.zeros(5), t1=1.0)


def test_time_argument_errors():
    m = wheel(0.3)
    with pytest.raises(ValueError, match="t1 must be > t0"):
        simulate(m, t1=0.0)
    with pytest.raises(ValueError, match="t1 must be > t0"):
        simulate(m, t0=2.0, t1=1.0)
    with pytest.raises(ValueError, match="t0 must be finite"):
        simulate(m, t0=float("nan"), t1=1.0)
    with pytest.raises(ValueError, match="n_save"):
        simulate(m, t1=1.0, n_save=1)
    with pytest.raises(ValueError, match="ts must be 1-D"):
        simulate(m, t1=1.0, ts=jnp.zeros((2, 2)))


def test_save_times_are_honoured(reference_solution):
    m = wheel(0.3)
    # Same shape as the reference's linspace(0, 2, 5), other times: 0.1 and 1.3 are new.
    ts_a = jnp.array([0.1, 0.5, 1.3, 1.5, 2.0])
    ts_b = jnp.array([0.0, 0.1, 1.0, 1.3, 2.0])
    a = simulate(m, ROLLING, t1=2.0, ts=ts_a, config=TIGHT)
    b = simulate(m, ROLLING, t1=2.0, ts=ts_b, config=TIGHT)
    np.testing.assert_array_equal(a.ts, ts_a)
    np.testing.assert_array_equal(b.ts, ts_b)
    ref = reference_solution.ys
    tol = dict(rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(a.ys[np.array([1, 3, 4])], ref[np.array([1, 3, 4])], **tol)
    np.testing.assert_allclose(b.ys[np.array([0, 2, 4])], ref[np.array([0, 2, 4])], **tol)
    np.testing.assert_allclose(a.ys[np.array([0, 2])], b.ys[np.array([1, 3])], **tol)
    assert not np.allclose(a.ys[0], ref[0])  # 0.1 s is not 0 s: the comparison can fail
    np.testing.assert_allclose(b.ys[0], ROLLING)
    # Save times outside [t0, t1] are refused by diffrax at run time.
    with pytest.raises(Exception, match="saveat.ts must lie between t0 and t1"):
        simulate(m, ROLLING, t1=1.0, ts=ts_a, config=TIGHT)


def test_default_save_grid_and_solution_fields():
    sol = simulate(wheel(0.3), t1=2.0)
    np.testing.assert_allclose(sol.ts, np.linspace(0.0, 2.0, 201))
    assert sol.ys.shape == (201, 4)
    np.testing.assert_array_equal(sol.ys[0], 0.0)  # default_initial_state
    assert sol.ys.dtype == jnp.float64
    assert isinstance(sol.result, diffrax.RESULTS)
    assert sol.state_names == ("x", "v", "theta", "thetadot")
    np.testing.assert_allclose(sol.state("v"), sol.ys[:, 1])
    with pytest.raises(KeyError, match="no state"):
        sol.state("omega")
    assert int(sol.num_accepted_steps) + int(sol.num_rejected_steps) == int(sol.num_steps)
    assert bool(sol.ok) and sol.failures() == []
    assert jaxslip.Solution is type(sol)


def test_save_times_outside_the_interval_are_a_clear_error():
    with pytest.raises(ValueError, match=r"saveat.ts must lie between t0 and t1 = \[0.0, 1.0\]"):
        jaxslip.simulate(jaxslip.SingleWheel(), t1=1.0, ts=[0.0, 0.5, 2.0])
