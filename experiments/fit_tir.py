"""Fit jaxslip's traction curves to the Goodyear truck tire's Magic Formula Fx0(kappa).

For each shipped ``.tir`` file (335/65R22.5 G275 MSA at 40, 60, 70 and 95 psi) and three
loads (0.5, 1.0 and 1.5 x FNOMIN, clipped to the file's [FZMIN, FZMAX]), the pure
longitudinal force of the file's MF 5.2 model (:class:`jaxslip.tires.tir.MagicFormula52`) is
sampled on the braking side, which is the only slip range the files were fitted on
(KPUMIN..KPUMAX = -0.8..0). jaxslip's curves are odd in slip, so the data are mirrored:

    s = -kappa in [0, 0.8],   mu(s) = -Fx0(-s, Fz) / Fz  (>= 0)

and five curves are fitted to ``mu(s)`` (81 points) by least squares with
:func:`jaxslip.fit_curve`:

* ``PiecewiseLinear``        (mu_peak, lambda_peak, full_slip_ratio), the paper's eq. (23);
* ``SmoothPiecewiseLinear``  (the same + width, its C1 variant);
* ``BiParametric``           (mu_max, s_kr);
* ``Burckhardt``             (c1, c2, c3);
* ``MagicFormula``           (B, C, D, E; zero shifts): a "simple" MF.

The fitting lives in :func:`jaxslip.identification.tire_fit.fit_tir` (shared with ``jaxslip run
configs/fit_tir.yaml``): start values from the MF's own peak (``longitudinal_peak``) and the
initial slope of the data; per fit the rmse and max abs error on the samples, the fitted
peak (``curve.peak()``, on slip in [0, 1]) against the reference MF peak, the solver status,
the identifiability flags, any parameters at bounds and other notes.

    python experiments/fit_tir.py

Writes ``experiments/results/fit_tir/``: ``fit_tir.json``, ``fit_tir.md`` (the tables, also
printed), ``fit_tir.csv`` (one row per pressure x load x curve), ``fit_<pressure>.png``
(data and fits per pressure) and ``peaks.png`` (fitted peaks against load, per pressure).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from jaxslip.identification.tire_fit import DEFAULT_LOAD_FACTORS, fit_tir
from jaxslip.plot import tir as tir_plots
from jaxslip.tires.tir import BUILTIN_TIR_FILES

OUT = Path(__file__).resolve().parent / "results" / "fit_tir"


def plots(result):
    for label in result.files:
        fig = tir_plots.fits(result, files=[label])
        p = result.cases_of(label)[0].pressure_psi
        fig.savefig(OUT / f"fit_{p:g}psi.png", dpi=110)
    fig = tir_plots.peaks(result)
    fig.savefig(OUT / "peaks.png", dpi=110)


def main():
    t0 = time.perf_counter()
    OUT.mkdir(parents=True, exist_ok=True)
    result = fit_tir(BUILTIN_TIR_FILES, load_factors=DEFAULT_LOAD_FACTORS)
    fit_wall = time.perf_counter() - t0
    plots(result)
    wall = time.perf_counter() - t0

    slip = result.cases[0].slip
    loads = "; ".join(
        f"{cs[0].pressure_label}: "
        + ", ".join(f"{c.load_N:.0f}" + (" (FZMAX)" if c.load_clipped else "") for c in cs)
        for cs in (result.cases_of(f) for f in result.files)
    )
    md = "\n\n".join([
        "# Traction curves fitted to the G275 MSA truck tire's MF 5.2 Fx0 (braking, mirrored)",
        "Data: `-Fx0(-s, Fz) / Fz` of each `.tir` file's MagicFormula52 on s = -kappa in "
        f"[0, {slip[-1]:g}] ({slip.size} points; the files' KPUMIN..KPUMAX = -0.8..0, braking "
        f"only), at Fz = 0.5, 1.0, 1.5 x FNOMIN clipped to [FZMIN, FZMAX]. Loads [N]: {loads}.",
        "Columns: MF mu_pk / s_pk = the .tir model's own peak (`longitudinal_peak`, mirrored); "
        "per curve: rmse of mu on the samples, fitted peak mu and slip at peak "
        "(`curve.peak()`). PWL = PiecewiseLinear, SPWL = SmoothPiecewiseLinear, BiP = "
        "BiParametric, Burck = Burckhardt, MF4 = MagicFormula (B, C, D, E; no shifts). "
        "`*` after an rmse: a parameter not identifiable or at a bound; `!`: solver not "
        "successful (details in fit_tir.json).",
        "Note: at a fixed load and zero camber the .tir model's pure-slip Fx0 is itself a "
        "4-parameter Magic Formula (these files have PHX1 = PHX2 = PVX1 = PVX2 = 0, so no "
        "shifts), so the MF4 fit reproduces the data to rounding (C = PCX1 = 1.4): it checks "
        "the fitting, it is not a competitor; its standard errors (~0) are meaningless.",
        result.markdown_wide(),
        "## Per curve, over the 12 data sets",
        result.markdown_summary(),
        "## Every fit: errors and peaks against the MF peak (d = fit - MF)",
        result.markdown_long(),
        f"Run time: {wall:.1f} s total ({fit_wall:.1f} s reading and fitting, incl. "
        "compilation).",
    ])  # fmt: skip
    (OUT / "fit_tir.md").write_text(md + "\n")
    (OUT / "fit_tir.csv").write_text(result.csv_text())
    report = {
        "description": "fits of jaxslip traction curves to -Fx0(-s, Fz)/Fz of the shipped "
        f".tir files, s = -kappa in [0, {slip[-1]:g}] (braking, mirrored)",
        "slip_grid": {"start": 0.0, "stop": float(slip[-1]), "num": int(slip.size)},
        **result.record(),
        "wall_time_s": wall,
    }
    (OUT / "fit_tir.json").write_text(json.dumps(report, indent=1, default=float))
    print(result.markdown_wide())
    print()
    print(result.markdown_summary())
    print()
    for line in result.issues():
        print(line)
    fit_time = result.fit_time_s()
    print(
        "\nfit time per curve type [s]: " + ", ".join(f"{c} {t:.1f}" for c, t in fit_time.items())
    )
    print(f"total wall time {wall:.1f} s; wrote {OUT}")
    return np.isfinite(wall)


if __name__ == "__main__":
    main()
