# jaxslip's traction curves fitted to the Goodyear truck tyre's Magic Formula Fx0(kappa)
# (jaxslip.identification.tire_fit.fit_tir; the same fits as experiments/fit_tir.py).
#
#   jaxslip run configs/fit_tir.yaml --out /tmp/fit_tir
#
# For each .tir file (the shipped 335/65R22.5 G275 MSA files at 40, 60, 70 and 95 psi) and
# each load (fractions of the file's FNOMIN, clipped to its [FZMIN, FZMAX]), the file's
# MF 5.2 pure longitudinal force is sampled on the braking side (s = -kappa in [0, 0.8], the
# range the files were fitted on; mirrored, mu = -Fx0(-s) / Fz), and each curve is fitted by
# least squares. Writes fit_tir.md and fit_tir.csv (rmse, max error, fitted mu_peak and slip
# at peak against the MF's own peak, per pressure x load x curve), summary.json and the plots
# fits.png (per pressure and load) and peaks.png (fitted peaks against load).
#
# Note: at a fixed load the MF 5.2 Fx0 is itself a 4-parameter Magic Formula (these files
# have no shifts), so the magic_formula fit reproduces the data to rounding: it checks the
# fitting, it is not a competitor.
name: fit_tir_g275msa
description: five traction curves fitted to the G275 MSA tyre at 4 pressures x 3 loads
experiment: fit_tir

tir_files:                 # built-in names, or .tir paths relative to this file
  - 335_65R22_5_G275MSA_40psi
  - 335_65R22_5_G275MSA_60psi
  - 335_65R22_5_G275MSA_70psi
  - 335_65R22_5_G275MSA_95psi
loads: [0.5, 1.0, 1.5]     # x FNOMIN, clipped to [FZMIN, FZMAX]
curves:
  - piecewise_linear           # the paper's eq. (23)
  - smooth_piecewise_linear    # its C1 variant
  - bi_parametric
  - burckhardt
  - magic_formula              # B, C, D, E; no shifts
num_slips: 81              # samples on [0, slip_max]
slip_max: null             # null: min(-KPUMIN, 1) of each file (0.8 here)

output: {plots: [fits, peaks], dpi: 110}
