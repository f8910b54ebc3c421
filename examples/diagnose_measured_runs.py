"""Measured runs of the single wheel read from CSV files with jaxslip.io, diagnosed (which
physics is the baseline model missing?) and the fit and residuals plotted.

The runs are the synthetic ones of configs/diagnose_wheel.yaml (their answer is in the
folder's truth.json). MAX_TIME, s, bounds the diagnosis: it stops cleanly with what it
found so far.

    python examples/diagnose_measured_runs.py [OUT_DIR] [MAX_TIME]
"""

import sys
from pathlib import Path

import jaxslip as js
from jaxslip.io import read_run, write_zarr
from jaxslip.plot import diagnosis as plots

out = Path(sys.argv[1] if len(sys.argv) > 1 else "diagnosis")
max_time = float(sys.argv[2]) if len(sys.argv) > 2 else None
data = Path(__file__).resolve().parents[1] / "configs" / "data" / "diagnose_wheel"
base = js.SingleWheel(curve=js.SmoothPiecewiseLinear(mu_peak=1.0, lambda_peak=0.15))
layout = dict(time_column="t", inputs={"torque": "torque"}, initial=None,
              channels={"v": "v", "thetadot": "thetadot"},
              sigma_columns={"v": "sigma_v", "thetadot": "sigma_thetadot"})  # fmt: skip
roles = {"spin": "train", "cruise": "train", "reverse": "validate"}
runs = [read_run(data / f"{n}.csv", base, role=r, **layout) for n, r in roles.items()]

d = js.diagnose(runs, params=["curve.mu_peak"], max_time=max_time)
print(d.status, "-", d.verdict)
out.mkdir(parents=True, exist_ok=True)
plots.fit(d, runs).savefig(out / "fit.png", dpi=100)
plots.residuals(d, runs).savefig(out / "residuals.png", dpi=100)
write_zarr(d.to_xarray(runs), out / "diagnosis.zarr")  # data and both models, units
print(f"wrote {out}/fit.png, residuals.png, diagnosis.zarr")
