# What physics is the omni-robot model missing? The discrepancy workflow on a 20 s
# measured run (training) and a 10 s one (held out):
#
#   jaxslip diagnose configs/diagnose_robot.yaml --out runs/diagnose_robot
#
# The runs in data/diagnose_robot/ are SYNTHETIC: experiments/hidden_effects.py
# (--vehicle robot) made them from the open-loop three-omni-wheel robot (the paper's
# masses, SmoothPiecewiseLinear mu_peak 0.3, lambda_peak 0.15) with an effect the baseline
# does not know about and 1 % noise (the answer: data/diagnose_robot/truth.json, not read
# by the diagnosis). Columns: time, the wheel torques tau1..3 (N m, the inputs), the body
# velocities V1, V2 (m/s), psidot and the wheel rates thetadot1..3 (rad/s) with their
# per-sample noise sd.
name: diagnose_robot
description: find the effect missing from the open-loop omni-robot model
experiment: diagnose

model:
  vehicle: omni_robot
  L: 0.5                   # m
  radius: 0.1              # m
  mass: 50.0               # kg
  inertia: 5.0             # kg m^2
  wheel_inertia: 2.0       # kg m^2
  wheel_angles: false
  traction:
    model: smooth_piecewise_linear
    mu_peak: 0.4           # start of the calibration
    lambda_peak: 0.15      # held: known from traction tests (free, it would absorb a
                           # peak-slip shift, which then no diagnosis can see)
initial_state: {}          # rest
params: [curve.mu_peak]    # calibrated with every candidate

data:
  time_column: t
  inputs: {torques: [tau1, tau2, tau3]}
  channels: {V1: V1, V2: V2, psidot: psidot,
             thetadot1: thetadot1, thetadot2: thetadot2, thetadot3: thetadot3}
  sigma_columns: {V1: sigma_V1, V2: sigma_V2, psidot: sigma_psidot,
                  thetadot1: sigma_thetadot1, thetadot2: sigma_thetadot2,
                  thetadot3: sigma_thetadot3}
runs:
  - {file: data/diagnose_robot/drive.csv, role: train}     # 20 s
  - {file: data/diagnose_robot/check.csv, role: validate}  # 10 s

candidates: all
max_effects: 2
prescreen: 5
sparse_fallback: true
solver: {name: Rodas4, rtol: 1e-6, atol: 1e-8, adjoint: forward}

output: {plots: [fit, residuals, ranking, conditions], dpi: 90}
