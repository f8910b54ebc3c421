"""Gradients through adaptive solves agree with tight central finite differences.

A gradient through an adaptive solve is the gradient of the discretised solution. With the
tolerance jaxslip recommends for gradient work (Rodas5 or Kvaerno5, rtol 1e-8, reverse mode
through ``RecursiveCheckpointAdjoint``) the robot's tracking-loss gradient w.r.t. mu_peak
agrees with a central difference of rtol-1e-11 solves to well within 1%, for the
piecewise-linear curve of eq. (23) and its smooth variant. The finite-difference step must
be small (1e-5): this loss is rough in mu_peak on the 1e-3 scale (a step of 1e-3 gives a
difference quotient off by a factor of two), which a loose check would mistake for a
gradient error.
"""

from pathlib import Path

import jax
import jax.numpy as jnp
import pytest

import jaxslip as js

RTOL_GRAD = 1e-8


def _loss(mu_peak, curve_cls, rtol, solver="Rodas5"):
    model = js.ClosedLoop(
        js.OmniRobot(curve=curve_cls(mu_peak=mu_peak), wheel_angles=False),
        js.ModelBased(kp=1.0, kv=2.0),
        js.Circle(radius=2.0, period=12.0),
    )
    sol = js.simulate(model, model.initial_state("rest"), t1=10.0, n_save=101,
                      config=js.SolverConfig(solver, rtol=rtol, atol=rtol * 1e-2))  # fmt: skip
    out = model.evaluate_outputs(sol.ts, sol.ys)
    return jnp.mean(out["tracking_error"] ** 2)


def _on_reference(mu_peak):
    model = js.ClosedLoop(
        js.OmniRobot(curve=js.SmoothPiecewiseLinear(mu_peak=mu_peak), wheel_angles=False),
        js.ModelBased(kp=1.0, kv=2.0),
        js.Circle(radius=2.0, period=12.0),
    )
    return model, model.initial_state("rest")


def test_tracking_error_gradient_is_finite_on_the_reference():
    # At a state exactly on the reference the tracking error's norm is at its singular point
    # (zero): its gradient, and that of the vector field there, must be finite.
    def err(mu, y):
        model, _ = _on_reference(mu)
        return model.outputs(0.0, y)["tracking_error"] + jnp.sum(model.vector_field(0.0, y, None))

    _, y0 = _on_reference(0.3)
    assert float(_on_reference(0.3)[0].outputs(0.0, y0)["tracking_error"]) == 0.0
    g_mu, g_y = jax.jit(jax.grad(err, argnums=(0, 1)))(0.3, y0)
    assert jnp.isfinite(g_mu) and jnp.all(jnp.isfinite(g_y))


@pytest.mark.slow  # 60 s (reverse mode through the closed loop); the point itself: above
def test_tracking_error_gradient_is_finite_at_a_start_on_the_reference():
    # The tracking error is exactly zero at t = 0 here; its norm must not poison the gradient.
    g = jax.grad(_loss)(0.3, js.SmoothPiecewiseLinear, 1e-6)
    assert jnp.isfinite(g)


@pytest.mark.slow
@pytest.mark.parametrize("curve_cls", [js.PiecewiseLinear, js.SmoothPiecewiseLinear])
@pytest.mark.parametrize("solver", ["Rodas5", "Kvaerno5"])
def test_gradient_matches_tight_central_difference(curve_cls, solver):
    mu, h = 0.2, 1e-5
    if solver == "Kvaerno5":
        # Kvaerno5's gradient (through its Newton iterations) depends on rounding: under the
        # suite's cheaper code generation (conftest: no fused multiply-adds) it is 2.4 % off
        # (-9.85 against -9.62); with XLA's default, what a user runs, 0.03 %. So it is
        # checked in a process of its own with the default.
        g, fd = _in_default_xla(curve_cls.__name__, solver, mu, h)
    else:
        fd = (_loss(mu + h, curve_cls, 1e-11) - _loss(mu - h, curve_cls, 1e-11)) / (2 * h)
        g = jax.grad(_loss)(mu, curve_cls, RTOL_GRAD, solver)
    assert abs(g - fd) <= 0.01 * abs(fd), (float(g), float(fd))


def _in_default_xla(curve: str, solver: str, mu: float, h: float) -> tuple[float, float]:
    import json
    import os
    import subprocess
    import sys

    code = f"""
import json, sys, jax
jax.config.update("jax_enable_x64", True)
sys.path.insert(0, {str(Path(__file__).parent)!r})
import jaxslip as js
from test_gradient_accuracy import RTOL_GRAD, _loss
c = js.{curve}
fd = (_loss({mu} + {h}, c, 1e-11) - _loss({mu} - {h}, c, 1e-11)) / (2 * {h})
g = jax.grad(_loss)({mu}, c, RTOL_GRAD, {solver!r})
print(json.dumps([float(g), float(fd)]))
"""
    env = dict(os.environ, XLA_FLAGS="")  # set, so conftest's cheaper flags stay off
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       timeout=600)  # fmt: skip
    assert p.returncode == 0, p.stderr[-2000:]
    g, fd = json.loads(p.stdout.strip().splitlines()[-1])
    return g, fd


# --------------------------------------------------------------------------------------
# The solve fit_dynamics differentiates (jaxslip.identification.dynamics.DEFAULT_CONFIG)


def _wheel_loss(theta, curve_cls, config):
    from jaxslip.vehicles import SingleWheel

    torque = js.Trapezoid(peak=9.0, t_start=0.1, t_rise=1.0, t_hold=0.2, t_fall=0.5)
    model = SingleWheel(curve=curve_cls(mu_peak=theta[0], lambda_peak=theta[1]), torque=torque)
    sol = js.simulate(model, ts=jnp.linspace(0.0, 2.5, 101), t1=2.5, config=config)
    v, w = sol.ys[:, 1], sol.ys[:, 3]
    # A least-squares misfit against fixed "data" (a run at other parameter values).
    return jnp.sum((v - 0.9 * v[-1]) ** 2) + jnp.sum((0.3 * w - 1.0) ** 2) * 1e-2


@pytest.mark.parametrize(
    "curve_cls",
    # the kinked curve: 18 s more of compilation for the same property
    [pytest.param(js.PiecewiseLinear, marks=pytest.mark.slow), js.SmoothPiecewiseLinear],
)
def test_fit_dynamics_solve_gives_gradients_within_one_percent(curve_cls):
    from jaxslip.identification.dynamics import DEFAULT_CONFIG

    theta = jnp.array([0.8, 0.15])  # the wheel's slip passes the peak in this run
    tight = js.SolverConfig("Rodas4", rtol=1e-12, atol=1e-14, max_steps=200_000)
    h = 1e-6
    loss = lambda th: _wheel_loss(th, curve_cls, tight)  # noqa: E731
    fd = jnp.array([(loss(theta + h * e) - loss(theta - h * e)) / (2 * h) for e in jnp.eye(2)])
    # fit_dynamics differentiates its default solve in forward mode (adjoint "forward").
    g = jax.jacfwd(_wheel_loss)(theta, curve_cls, DEFAULT_CONFIG)
    assert jnp.all(jnp.abs(g - fd) <= 0.01 * jnp.abs(fd)), (g, fd)
