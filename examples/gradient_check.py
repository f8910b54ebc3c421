"""The gradient of a speed-tracking error with respect to the adhesion mu_peak, through
the stiff solve, checked against a central finite difference.

The error is the mean square gap between the slipping wheel's speed and the speed it
would have rolling without slip, under the same torque. A gradient through an adaptive
solve is only as accurate as the solve: here the two differ by 1e-4 to 3e-4 at rtol 1e-8
and by 4e-7 at 1e-12 (measured). A Rosenbrock solver (Rodas5) is the one to differentiate:
its derivative is that of fixed linear solves, not of Newton iteration counts.

    python examples/gradient_check.py
"""

import jax

import jaxslip as js

torque = js.Trapezoid(peak=9.0, t_start=0.1, t_rise=1.0, t_hold=0.5, t_fall=0.5)  # N m
config = js.SolverConfig("Rodas5", rtol=1e-12, atol=1e-14)
with js.float64_mode():
    ideal = js.simulate(js.IdealRollingWheel(torque=torque), t1=2.5, n_save=126, config=config)
    v_ideal = ideal.state("v")

    def tracking_error(mu_peak):  # m^2/s^2
        wheel = js.SingleWheel(curve=js.SmoothPiecewiseLinear(mu_peak=mu_peak), torque=torque)
        sol = js.simulate(wheel, t1=2.5, n_save=126, config=config)
        return jax.numpy.mean((sol.state("v") - v_ideal) ** 2)

    mu, h = 0.5, 1e-4
    grad = jax.grad(tracking_error)(mu)
    fd = (tracking_error(mu + h) - tracking_error(mu - h)) / (2 * h)
print(f"d error / d mu_peak at {mu}: gradient {float(grad):.8g}, finite difference "
      f"{float(fd):.8g}, relative gap {abs(float(grad - fd) / float(fd)):.1e}")  # fmt: skip
