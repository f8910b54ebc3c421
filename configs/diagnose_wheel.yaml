# What physics is the single-wheel model missing? The discrepancy workflow on three
# measured runs (two for training, one held out):
#
#   jaxslip diagnose configs/diagnose_wheel.yaml --out runs/diagnose_wheel
#
# The runs in data/diagnose_wheel/ are SYNTHETIC: experiments/hidden_effects.py made them
# from the paper's wheel (M = 2 kg, r = 0.3 m, SmoothPiecewiseLinear mu_peak 0.8,
# lambda_peak 0.15) with effects switched on that the baseline below does not know about,
# and 1 % noise; the answer is in data/diagnose_wheel/truth.json, which the diagnosis does
# not read. Each CSV has the time, the commanded torque (the model's input) and the
# measured wheel speed v (m/s) and rate thetadot (rad/s) with their per-sample noise sd.
name: diagnose_wheel
description: find the effects missing from the single-wheel model
experiment: diagnose

model:                     # the baseline (as in the single_wheel kind)
  vehicle: single_wheel
  mass: 2.0                # kg
  radius: 0.3              # m
  traction:
    model: smooth_piecewise_linear
    mu_peak: 1.0           # start of the calibration
    lambda_peak: 0.15      # held: known from traction tests (free, it would absorb a
                           # peak-slip shift, which then no diagnosis can see)
initial_state: {x: 0.0, v: 0.0, theta: 0.0, thetadot: 0.0}
params: [curve.mu_peak]    # calibrated with every candidate

data:                      # the column layout every run shares
  time_column: t           # s
  inputs: {torque: torque} # N m -> SingleWheel.torque (Sampled, linear)
  channels: {v: v, thetadot: thetadot}
  sigma_columns: {v: sigma_v, thetadot: sigma_thetadot}
runs:
  - {file: data/diagnose_wheel/spin.csv, role: train}      # 9 N m past the traction peak
  - {file: data/diagnose_wheel/cruise.csv, role: train}    # 1.5 N m for 4 s, coasting
  - {file: data/diagnose_wheel/reverse.csv, role: validate}  # +3 / -3 N m through standstill

candidates: all            # the whole effect library (jaxslip effects)
max_effects: 2
prescreen: 5               # full fits per round: the 5 best by score test (+ saturation, lag)
sparse_fallback: true
solver: {name: Rodas4, rtol: 1e-6, atol: 1e-8, adjoint: forward}

output: {plots: [fit, residuals, ranking, conditions], dpi: 100}
