# Resolved config written by jaxslip from /work/main/configs/loader_optimise.yaml on 2026-12-12T18:40:18+00:00.
# Every default is filled in; `jaxslip run` accepts this file as it is.
name: loader_optimise
description: Backhoe loader, tire stiffness/damping and ballast against vibration and lift-off
experiment: loader_optimise
machine:
  c1: 767600.0
  c2: 1383000.0
  delta: 0.2
  f1: 0.03
  f2: 0.03
  mu_max: 0.7
  s_kr: 0.15
  mu_max_lateral: 0.6
  s_kr_lateral: 0.3
  ballast_mass: 0.0
  ballast_x: -1.9491
  wheel_inertia: 40.0
  beta: 20.0
road:
  road_class: D
  seeds: [0, 1]
  num_waves: 96
  fade_in: 2.0
  start: 2.0
optimise:
  parameters:
    c1:
      lower: 300000.0
      upper: 1500000.0
      initial: null
    c2:
      lower: 500000.0
      upper: 2500000.0
      initial: null
    delta:
      lower: 0.05
      upper: 0.6
      initial: null
    ballast_mass:
      lower: 0.0
      upper: 1500.0
      initial: 200.0
  weights:
    acc: 1.0
    pitch: 1.0
    liftoff: 10.0
    speed: 0.0
  optimizer: adam
  learning_rate: 0.3
  steps: 20
  gradient: forward
  speed_kmh: 20.0
  alpha: 1.0
  payload_kg: 0.0
time:
  t0: 0.0
  t1: 6.0
  n_save: 301
solver:
  name: Rodas5
  rtol: 1.0e-05
  atol: 1.0e-07
  max_steps: 100000
  dt0: null
  root_finder: newton
  adjoint: forward
  pcoeff: 0.0
  icoeff: 1.0
  linear_solver: lu
sweep: null
output:
  plots: [history, before_after]
  dpi: 120
