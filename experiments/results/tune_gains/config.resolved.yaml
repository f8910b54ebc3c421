# Resolved config written by jaxslip from /work/main/configs/tune_gains.yaml on 2026-12-12T10:17:31+00:00.
# Every default is filled in; `jaxslip run` accepts this file as it is.
name: tune_gains
description: model-based gains tuned by gradient over mu_peak 0.15 / 0.2 / 0.3, vs a 32x32 grid
experiment: tune_gains
model:
  plant: slip
  L: 0.5
  radius: 0.1
  mass: 50.0
  inertia: 5.0
  wheel_inertia: 2.0
  wheel_loads: null
  slip_eps: 0.01
  gravity: 9.80665
  traction:
    model: smooth_piecewise_linear
    mu_peak: 0.2
    lambda_peak: 0.15
    full_slip_ratio: 0.66
    width: 0.03
  wheel_angles: false
controller:
  law: model_based
  kp: 0.5
  kv: 5.0
  ki: null
  frame: body
reference:
  path: circle
  radius: 2.0
  center: [0.0, 0.0]
  period: 20.0
  phase: 0.0
  heading_offset: 0.0
  heading: tangent
initial_state:
  start: rest
  offset: [0.0, 0.0, 0.0]
  speed_fraction: null
tune:
  gains: [kp, kv]
  per_axis: false
  optimizer: adam
  learning_rate: 0.15
  schedule: constant
  final_fraction: 0.1
  steps: 40
  patience: null
  ftol: 0.001
  gtol: 1.0e-06
  loss:
    mse_weight: 1.0
    max_weight: 1.0
    effort_weight: 0.001
    power: 8.0
  scenarios:
    mu_peak: [0.15, 0.2, 0.3]
  risk: mean
  cvar_alpha: 0.25
grid:
  axes:
    kp:
      low: 0.1
      high: 30.0
      n: 32
      spacing: log
    kv:
      low: 0.2
      high: 30.0
      n: 32
      spacing: log
  chunk_size: 128
time:
  t0: 0.0
  t1: 20.0
  n_save: 121
solver:
  name: Rodas5
  rtol: 1.0e-08
  atol: 1.0e-10
  max_steps: 16384
  dt0: null
  root_finder: newton
  adjoint: recursive_checkpoint
  pcoeff: 0.0
  icoeff: 1.0
  linear_solver: lu
sweep: null
output:
  plots: [loss, gains, paths, grid]
  dpi: 110
