"""How to check a gradient through an adaptive solve: the gradient (autodiff) beside central
finite differences of two step sizes, for two solvers at two tolerances.

The quantity is the single wheel's final speed (Fig. 4's trapezoidal torque, eq. (23)) as a
function of mu_peak, at 0.3 (the wheel rolls again at the end: the derivative is tiny)
and at 0.1 (it still spins: the derivative is large). Prints a Markdown table.

    python experiments/gradient_check_tolerance.py
"""

import jax

import jaxslip as js

TORQUE = js.Trapezoid(peak=2.0, t_start=0.5, t_rise=1.0, t_hold=2.0, t_fall=1.0)  # N m


def final_v(mu_peak, config):  # m/s
    wheel = js.SingleWheel(curve=js.PiecewiseLinear(mu_peak=mu_peak), torque=TORQUE)
    return js.simulate(wheel, t1=6.0, n_save=2, config=config).state("v")[-1]


def main() -> None:
    print("| mu_peak | solver | rtol | gradient | FD h=1e-3 | FD h=1e-5 |")
    print("|---|---|---|---|---|---|")
    for mu in (0.3, 0.1):
        for solver in ("Kvaerno5", "Rodas5"):
            for rtol in (1e-6, 1e-10):
                config = js.SolverConfig(solver, rtol=rtol, atol=rtol * 1e-2)
                with js.float64_mode():
                    grad = float(jax.grad(final_v)(mu, config))
                    fds = [
                        float((final_v(mu + h, config) - final_v(mu - h, config)) / (2 * h))
                        for h in (1e-3, 1e-5)
                    ]
                print(
                    f"| {mu} | {solver} | {rtol:g} | {grad:.4g} | {fds[0]:.4g} | {fds[1]:.4g} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
