# Traction-curve parameters of a single wheel fitted through the ODE to a measured run
# (jaxslip.fit_dynamics, single shooting).
#
#   jaxslip run configs/fit_dynamics_wheel.yaml --out /tmp/fit_dynamics
#   jaxslip run configs/fit_dynamics_wheel.yaml --out /tmp/fit_dynamics --data my_run.csv
#
# The data are SYNTHETIC: data/wheel_run.csv is a run of this same wheel and torque with the
# TRUE mu_peak = 0.8, lambda_peak = 0.15 on a smooth piecewise-linear curve, 401 samples of v
# and thetadot on [0, 2.5] s with 1 % Gaussian noise (per-sample sigma in sigma_v,
# sigma_thetadot), written by experiments/make_wheel_data.py. The start below is 50 % off
# (mu_peak 1.2, lambda_peak 0.225); the fit should land within about 1 % of the truth.
name: fit_dynamics_wheel
description: mu_peak and lambda_peak of a single wheel from noisy v and thetadot
experiment: fit_dynamics

model:                     # the start model (as in the single_wheel kind)
  mass: 2.0                # kg
  radius: 0.3              # m
  traction:
    model: smooth_piecewise_linear
    mu_peak: 1.2           # start: truth 0.8
    lambda_peak: 0.225     # start: truth 0.15
  torque: {signal: trapezoid, peak: 9.0, t_start: 0.1, t_rise: 1.0, t_hold: 0.2, t_fall: 0.5}
initial_state: {x: 0.0, v: 0.0, theta: 0.0, thetadot: 0.0}

data:
  file: data/wheel_run.csv   # relative to this file
  time_column: t             # s
  channels: {v: v, thetadot: thetadot}                     # channel: column
  sigma_columns: {v: sigma_v, thetadot: sigma_thetadot}    # per-sample noise sd

params: [curve.mu_peak, curve.lambda_peak]   # dotted paths into jaxslip.SingleWheel
bounds: {}
method: single             # single | multiple shooting
n_segments: 8              # multiple shooting only
solver: {name: Rodas4, rtol: 1e-8, atol: 1e-10, adjoint: forward}

output: {plots: [fit], dpi: 110}
