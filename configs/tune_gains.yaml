# Gradient tuning of the model-based controller's gains (eq. (16)) of the three-omni-wheel
# robot with slip (eq. (5)-(11)), robust over three surfaces, compared with a grid search.
#
#   jaxslip run configs/tune_gains.yaml --out runs/tune_gains
#
# Task: track a circle of radius 2 m in one 20 s lap (0.63 m/s), starting at rest, on
# mu_peak 0.15, 0.2 and 0.3 (the loss is the mean over the three). Loss of one run:
#   mean(e^2) [1/m^2]  +  power-mean_8(radial error) [1/m]  +  1e-3 mean(|tau|^2) [1/(N m)^2]
# The effort term makes high gains costly: on low adhesion they spin the wheels (large
# torques, large slip) without tracking better, so the optimum is interior.
#
# Start: kp = 0.5 1/s^2, kv = 5 1/s (sluggish, over-damped). Adam on log gains, 40
# evaluations x 3 members = 120 simulations (each with its forward-mode tangents). The grid
# section runs the same loss on a 32 x 32 log grid (1024 points x 3 members = 3072
# simulations) to compare:
# summary.json's grid block has both losses, both simulation counts and their ratios.
name: tune_gains
description: model-based gains tuned by gradient over mu_peak 0.15 / 0.2 / 0.3, vs a 32x32 grid
experiment: tune_gains

model:
  plant: slip
  L: 0.5              # m (paper)
  radius: 0.1         # m (paper)
  mass: 50.0          # kg (paper)
  inertia: 5.0        # kg m^2 (paper)
  wheel_inertia: 2.0  # kg m^2 (paper)
  wheel_loads: null   # equal split, M_p g / 3
  wheel_angles: false # the wheel angles feed back into nothing: 9 states
  traction:
    model: smooth_piecewise_linear   # C1 variant of eq. (23); mu_peak set per scenario
    mu_peak: 0.2
    lambda_peak: 0.15

controller:
  law: model_based
  kp: 0.5             # 1/s^2, start
  kv: 5.0             # 1/s, start

reference:
  path: circle
  radius: 2.0         # m
  period: 20.0        # s per lap
  heading: tangent

initial_state: {start: rest}

time: {t0: 0.0, t1: 20.0, n_save: 121}

tune:
  gains: [kp, kv]
  optimizer: adam
  learning_rate: 0.15
  schedule: constant
  steps: 40
  loss: {mse_weight: 1.0, max_weight: 1.0, effort_weight: 1.0e-3, power: 8}
  scenarios:
    mu_peak: [0.15, 0.2, 0.3]
  risk: mean

grid:
  axes:
    kp: {low: 0.1, high: 30.0, n: 32}
    kv: {low: 0.2, high: 30.0, n: 32}
  chunk_size: 128

# Rodas5 at rtol 1e-8 (this kind's default): gradients within 1% of the true ones.
solver: {name: Rodas5, rtol: 1.0e-8, atol: 1.0e-10, max_steps: 16384}

output: {plots: [loss, gains, paths, grid], dpi: 110}
