"""A sweep of the single wheel over adhesion (mu_peak) and axle torque, one compiled
vmapped solve per chunk, and a heat map of the peak slip over the grid.

    python examples/adhesion_sweep.py [OUT.png]
"""

import sys

import jax.numpy as jnp

import jaxslip as js
from jaxslip.plot import sweeps


def build(p):  # traced: p holds one member's parameters as scalar arrays
    torque = js.Trapezoid(peak=p["torque"], t_start=0.1, t_rise=0.5, t_hold=1.0, t_fall=0.5)
    model = js.SingleWheel(curve=js.PiecewiseLinear(mu_peak=p["mu_peak"]), torque=torque)
    return model, model.default_initial_state()


def metrics(model, sol):  # traced, per member
    slip = model.evaluate_outputs(sol.ts, sol.ys)["slip"]
    return {"peak_slip": jnp.max(jnp.abs(slip)), "final_v": sol.ys[-1, 1]}


out = sys.argv[1] if len(sys.argv) > 1 else "adhesion_sweep.png"
grid = {"mu_peak": jnp.linspace(0.2, 1.0, 9), "torque": jnp.linspace(1.0, 10.0, 6)}
res = js.sweep(build, grid, metrics=metrics, t1=2.5, n_save=126, progress=False)
print(f"{int(res.ok.sum())} of {res.ok.size} members solved")
print(res.dataset[["mu_peak", "torque", "peak_slip"]].to_dataframe().head())
fig = sweeps.heatmap(res, "peak_slip", units={"torque": "N m", "peak_slip": "1"})
fig.savefig(out, dpi=120)
print(f"wrote {out}")
