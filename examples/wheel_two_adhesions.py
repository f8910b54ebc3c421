"""The single wheel of Balakrishna & Ghosal driven past its traction peak on two grounds
(mu_peak 0.3 and 0.8), solved as one batch, and its states, slip and traction plotted.

    python examples/wheel_two_adhesions.py [OUT.png]
"""

import sys

import jaxslip as js
from jaxslip.plot import trajectories

out = sys.argv[1] if len(sys.argv) > 1 else "wheel_two_adhesions.png"
torque = js.Trapezoid(peak=9.0, t_start=0.1, t_rise=1.0, t_hold=1.0, t_fall=0.5)  # N m
grounds = (0.3, 0.8)
models = js.stack_models(
    [js.SingleWheel(curve=js.PiecewiseLinear(mu_peak=mu), torque=torque) for mu in grounds]
)
sol = js.simulate_batch(models, t1=4.0, n_save=401)  # s
print(sol.failures() or "both solves succeeded")

ds = sol.to_xarray(models)  # dims (member, time), units as attributes
for k, mu in enumerate(grounds):
    print(f"mu_peak {mu}: top speed {float(ds.v[k].max()):.2f} m/s, "
          f"peak slip {float(abs(ds.slip[k]).max()):.2f}")  # fmt: skip

fig = trajectories.states(
    sol, models, names=["v", "thetadot", "slip", "mu"],
    member_labels=[f"mu_peak {mu}" for mu in grounds],
)  # fmt: skip
fig.savefig(out, dpi=120)
print(f"wrote {out}")
