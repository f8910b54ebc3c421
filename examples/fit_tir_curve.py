"""A traction curve fitted to a measured truck tire: the Magic Formula 5.2 of a shipped
.tir file gives the braking force Fx0 against slip at its nominal load (the files hold
braking only: slip ratio kappa in [-0.8, 0]); Burckhardt's curve is fitted to the mirrored
mu(s) = -Fx0(-s) / Fz, with standard errors.

    python examples/fit_tir_curve.py [OUT.png]
"""

import sys

import numpy as np

import jaxslip as js
from jaxslip.plot import curves
from jaxslip.tires.tir import BUILTIN_TIR_FILES, MagicFormula52

out = sys.argv[1] if len(sys.argv) > 1 else "fit_tir_curve.png"
name = BUILTIN_TIR_FILES[0]
tire = MagicFormula52.from_tir(name)  # a built-in name or a path
fz = float(tire.FNOMIN)  # N
slip = np.linspace(0.0, 0.8, 161)
with js.float64_mode():
    mu = -np.asarray(tire.fx0(-slip, fz)) / fz
fit = js.fit_curve("burckhardt", slip, mu)
print(f"{name} at {fz:.0f} N: {type(fit.curve).__name__}, RMSE {fit.rmse:.2e}")
for p in fit.param_names:
    print(f"  {p} = {float(fit.values[p]):.4g} +- {float(fit.standard_errors[p]):.2g}")
fig = curves.fit(fit, slip, mu, title=f"{name}: Fx0 / Fz and Burckhardt's curve")
fig.savefig(out, dpi=120)
print(f"wrote {out}")
