# A Magic Formula traction curve fitted to tyre samples by least squares (jaxslip.fit_curve).
#
#   jaxslip run configs/fit_curve.yaml --out /tmp/fit_curve
#   jaxslip run configs/fit_curve.yaml --out /tmp/fit_curve --data my_samples.csv
#
# The data are SYNTHETIC: data/goodyear_60psi_fx_nominal.csv holds the braking force of the
# shipped Goodyear 335/65R22.5 G275 MSA 60 psi .tir file's MF 5.2 model
# (jaxslip.tires.tir.MagicFormula52) at its nominal load FNOMIN = 21674 N, mirrored to positive slip,
# at 41 slips on [0, 0.8], with Gaussian noise of 0.5 % of the load on the force (written by
# experiments/make_wheel_data.py; the recipe is in the file's header). At a fixed load the MF
# 5.2 Fx0 is itself a 4-parameter Magic Formula, so the truth is known: B = 5.8124,
# C = 1.4, D = 0.93385, E = -5.8966 (no shifts); the start below is well off it.
name: fit_curve_goodyear_60psi
description: Magic Formula (B, C, D, E) fitted to noisy MF 5.2 samples of the 60 psi tyre
experiment: fit_curve

data:
  file: data/goodyear_60psi_fx_nominal.csv   # relative to this file
  slip_column: slip        # s = -kappa, dimensionless
  force_column: force      # N
  load_column: load        # N; mu = force / load

curve:                     # start values
  model: magic_formula
  B: 10.0
  C: 1.65
  D: 0.9
  E: 0.0
  shift_h: 0.0             # not fitted
  shift_v: 0.0             # not fitted
params: [B, C, D, E]
bounds:                    # open bounds: the start must lie strictly inside
  B: [0.1, 200.0]
  C: [0.5, 3.0]
  D: [0.0, 3.0]
  E: [-20.0, 1.0]
method: levenberg_marquardt
sigma: null                # null: the noise variance is estimated from the residuals

output: {plots: [fit], dpi: 130}
