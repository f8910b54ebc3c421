"""jaxslip's Rosenbrock solvers: order of convergence, stiffness, agreement with diffrax."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxslip as js
from jaxslip.simulation.solvers import Rodas4, Rodas5


def _vdp(t, y, args):
    return jnp.array([y[1], (1 - y[0] ** 2) * y[1] - y[0] + 0.1 * jnp.sin(t)])


@pytest.fixture(scope="module")
def vdp_reference():
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(_vdp), diffrax.Dopri8(), 0.0, 2.0, 1e-4, jnp.array([2.0, 0.0]),
        max_steps=100_000, saveat=diffrax.SaveAt(ts=jnp.array([0.75, 2.0])),
    )  # fmt: skip
    return np.asarray(sol.ys)


@pytest.mark.parametrize("solver, order", [(Rodas4(), 4), (Rodas5(), 5)])
def test_order_of_convergence(solver, order, vdp_reference):
    errs, dense = [], []
    for n in (20, 40, 80, 160):
        # dt0 as an array: the four step sizes share one compiled solve (a Python float is
        # static under filter_jit).
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(_vdp), solver, 0.0, 2.0, jnp.asarray(2.0 / n), jnp.array([2.0, 0.0]),
            saveat=diffrax.SaveAt(ts=jnp.array([0.75, 2.0])),
        )  # fmt: skip
        ys = np.asarray(sol.ys)
        errs.append(np.abs(ys[1] - vdp_reference[1]).max())
        dense.append(np.abs(ys[0] - vdp_reference[0]).max())  # t = 0.75: between steps
    observed = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(observed[:2] > order - 0.4), observed  # before rounding error takes over
    # Dense output (Rodas4's own third-order interpolant, Rodas5's cubic Hermite).
    dense_order = np.log2(np.array(dense[:-1]) / np.array(dense[1:]))
    assert np.all(dense_order[1:] > 2.6), dense_order  # third order or better, once resolved


def test_linear_solver_variants_agree():
    for cls in (Rodas4, Rodas5):
        a = diffrax.diffeqsolve(diffrax.ODETerm(_vdp), cls(linear_solver="lu"), 0.0, 2.0, 0.05,
                                jnp.array([2.0, 0.0])).ys  # fmt: skip
        for other in ("inverse", "gauss_jordan"):
            b = diffrax.diffeqsolve(diffrax.ODETerm(_vdp), cls(linear_solver=other), 0.0, 2.0,
                                    0.05, jnp.array([2.0, 0.0])).ys  # fmt: skip
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-13)
    with pytest.raises(ValueError, match="linear_solver"):
        Rodas5(linear_solver="qr")


def _robertson(t, y, args):
    k1, k2, k3 = 0.04, 3e7, 1e4
    return jnp.array(
        [
            -k1 * y[0] + k3 * y[1] * y[2],
            k1 * y[0] - k3 * y[1] * y[2] - k2 * y[1] ** 2,
            k2 * y[1] ** 2,
        ]
    )


@pytest.mark.parametrize("name", ["Rodas4", "Rodas5"])
def test_stiff_robertson(name):
    """Robertson's chemical kinetics (stiffness ~1e11): adaptive, few steps, mass conserved."""
    cfg = js.SolverConfig(solver=name, rtol=1e-6, atol=1e-10)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(_robertson), cfg.make_solver(), 0.0, 40.0, None,
        jnp.array([1.0, 0.0, 0.0]), stepsize_controller=cfg.make_controller(None),
        saveat=diffrax.SaveAt(t1=True), max_steps=2000,
    )  # fmt: skip
    y = np.asarray(sol.ys[-1])
    assert sol.result == diffrax.RESULTS.successful
    assert int(sol.stats["num_steps"]) < 300
    np.testing.assert_allclose(y.sum(), 1.0, atol=1e-9)
    # Reference values at t = 40 (e.g. Hairer & Wanner, Sec. IV.10; the y_2 is ~9.2e-6).
    np.testing.assert_allclose(y[0], 0.7158271, rtol=1e-5)
    np.testing.assert_allclose(y[2], 0.2841637457, rtol=2e-5)


@pytest.mark.slow  # 27 s (three tight robot solves); by default Rodas4/5 are checked by their
# orders of convergence here and the robot against SciPy Radau in test_omni_robot
def test_robot_agrees_with_kvaerno5():
    model = js.ClosedLoop(
        js.OmniRobot(curve=js.PiecewiseLinear(mu_peak=0.2)),
        js.ModelBased(kp=1.0, kv=2.0),
        js.Circle(radius=2.0, period=20.0),
    )
    ref = js.simulate(model, t1=6.0, n_save=61,
                      config=js.SolverConfig("Kvaerno5", rtol=1e-10, atol=1e-12))  # fmt: skip
    for name in ("Rodas4", "Rodas5"):
        sol = js.simulate(model, t1=6.0, n_save=61,
                          config=js.SolverConfig(name, rtol=1e-9, atol=1e-11))  # fmt: skip
        assert bool(sol.ok)
        np.testing.assert_allclose(sol.ys, ref.ys, rtol=1e-6, atol=1e-7)


@pytest.mark.slow  # 25 s; a gradient through the default solve against finite differences:
# test_single_wheel::test_gradient_wrt_mu_peak_matches_finite_differences
def test_gradient_through_rodas5_matches_finite_difference():
    def final_x(mu):
        m = js.SingleWheel(curve=js.SmoothPiecewiseLinear(mu_peak=mu),
                           torque=js.Trapezoid(peak=2.0, t_start=0.2, t_rise=0.5))  # fmt: skip
        sol = js.simulate(m, t1=2.0, n_save=5,
                          config=js.SolverConfig("Rodas5", rtol=1e-10, atol=1e-12))  # fmt: skip
        return sol.ys[-1, 1]

    g = jax.grad(final_x)(0.2)
    h = 1e-5
    fd = (final_x(0.2 + h) - final_x(0.2 - h)) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-4)


def _damped_oscillator(t, y, mu):
    return jnp.array([y[1], -(mu**2) * y[0] - 0.1 * y[1]])


@pytest.mark.parametrize("solver", [pytest.param(Rodas4(), marks=pytest.mark.slow), Rodas5()])
def test_vmapped_gradient_is_finite_when_members_finish_at_different_steps(solver):
    # Under vmap a member that has finished keeps being stepped (masked) with t1 == t0; the
    # solver must not divide by that zero step, or NaN leaks into reverse-mode gradients.
    # (The vector field is a module-level function with mu as its args, so the members'
    # one-by-one gradients share one compiled program.) Every step is kept: under the
    # suite's XLA options the reverse pass's recomputed steps need not repeat the forward
    # pass bit for bit (docs/explanation/gradients.md), which moved Rodas4's batched
    # gradient by 6.5e-9 (relative) from the one-by-one one.
    def loss(mu):
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(_damped_oscillator), solver, 0.0, 3.0, None, jnp.array([1.0, 0.0]),
            args=mu, stepsize_controller=diffrax.PIDController(rtol=1e-8, atol=1e-10),
            saveat=diffrax.SaveAt(t1=True), max_steps=4096,
            adjoint=diffrax.RecursiveCheckpointAdjoint(checkpoints=4096),
        )  # fmt: skip
        return jnp.sum(sol.ys**2)

    mus = jnp.array([1.0, 8.0])  # the fast oscillator needs many more steps
    batched = jax.jit(jax.vmap(jax.grad(loss)))
    g_batch = batched(mus)
    # Each member alone: a batch of two identical members finishes both at the same step, so
    # nothing is masked, and it reuses the batch's compiled gradient.
    g_each = jnp.stack([batched(jnp.stack([m, m]))[0] for m in mus])
    assert jnp.all(jnp.isfinite(g_batch)), g_batch
    np.testing.assert_allclose(g_batch, g_each, rtol=1e-10)


# Rodas4 slow (6.6 s): the scan is the same code for both tableaux; Rodas5 checks it by default.
@pytest.mark.parametrize("cls", [pytest.param(Rodas4, marks=pytest.mark.slow), Rodas5])
def test_scanned_stages_equal_unrolled_stages(cls):
    # The stage loop as a lax.scan (the default, for compile time) is the same method.
    def f(t, y, args):
        return jnp.array([y[1], -100.0 * (y[0] - jnp.sin(t)) - 2.0 * y[1] ** 3])

    def solve(solver):
        return diffrax.diffeqsolve(
            diffrax.ODETerm(f), solver, 0.0, 2.0, None, jnp.array([1.0, 0.0]),
            stepsize_controller=diffrax.PIDController(rtol=1e-8, atol=1e-10),
            saveat=diffrax.SaveAt(ts=jnp.linspace(0.0, 2.0, 9)),
        )  # fmt: skip

    a, b = solve(cls()), solve(cls(unroll_stages=True))
    assert int(a.stats["num_steps"]) == int(b.stats["num_steps"])
    np.testing.assert_allclose(a.ys, b.ys, rtol=1e-12, atol=1e-14)
    # The option through SolverConfig, and refused where there are no stages to unroll.
    assert js.SolverConfig(cls.__name__, unroll_stages=True).make_solver().unroll_stages
    with pytest.raises(ValueError, match="unroll_stages=True needs one of jaxslip's Rosenbrock"):
        js.SolverConfig("Kvaerno5", unroll_stages=True)


def test_frozen_jacobian_keeps_the_solution_and_approximates_its_derivative():
    # differentiate_jacobian=False: the same steps and states, and a derivative that
    # differs from the exact discrete one (so the flag acts) by far less than a fit needs.
    def final(mu, frozen):
        m = js.SingleWheel(curve=js.SmoothPiecewiseLinear(mu_peak=mu),
                           torque=js.Trapezoid(peak=2.0, t_start=0.2, t_rise=0.5))  # fmt: skip
        cfg = js.SolverConfig("Rodas4", rtol=1e-6, atol=1e-8, adjoint="forward",
                              differentiate_jacobian=not frozen)  # fmt: skip
        return js.simulate(m, t1=2.0, n_save=21, config=cfg).ys[:, :2]

    mu = jnp.asarray(0.2)
    y_exact, d_exact = jax.jvp(lambda m: final(m, False), (mu,), (jnp.ones(()),))
    y_frozen, d_frozen = jax.jvp(lambda m: final(m, True), (mu,), (jnp.ones(()),))
    np.testing.assert_array_equal(y_frozen, y_exact)
    rel = float(jnp.linalg.norm(d_frozen - d_exact) / jnp.linalg.norm(d_exact))
    assert 0 < rel < 1e-2, rel  # (the exact one against finite differences: test above)


def test_frozen_jacobian_needs_a_rosenbrock_solver():
    with pytest.raises(ValueError, match="differentiate_jacobian=False needs one of jaxslip's"):
        js.SolverConfig("Kvaerno5", differentiate_jacobian=False)
    with pytest.raises(ValueError, match="differentiate_jacobian must be True or False"):
        js.SolverConfig("Rodas4", differentiate_jacobian="no")
