# Parametric optimisation of the unsprung backhoe loader (what the paper calls for): choose
# the tire stiffness and damping and a rear ballast by gradient (optax Adam; forward-mode
# derivatives through the Rodas5 solves, one pass for value and gradient) to reduce the RMS
# vertical and pitch accelerations at the seat and the time with a wheel off the ground,
# averaged over two ISO 8608 class-D realisations, at 20 km/h with an empty bucket (the
# averages run over the rough part of each ride, after the fade-in). summary.json gives the
# parameters and the objective's parts before and after; history.jsonl one line per
# evaluation as it goes; the plots show the history and the pressures before and after.
# About 19 min on a 2-core CPU (measured: 1131 s; the first evaluation, which compiles,
# 195 s; the others 40-55 s each). Results of that run: experiments/results/loader/optimise/
#
#   jaxslip run configs/loader_optimise.yaml --out /tmp/loader_opt
name: loader_optimise
description: Backhoe loader, tire stiffness/damping and ballast against vibration and lift-off
experiment: loader_optimise
road: {road_class: D, seeds: [0, 1], num_waves: 96, fade_in: 2.0}
optimise:
  parameters:
    c1: {lower: 3.0e5, upper: 1.5e6}
    c2: {lower: 5.0e5, upper: 2.5e6}
    delta: {lower: 0.05, upper: 0.6}
    ballast_mass: {lower: 0.0, upper: 1500.0, initial: 200.0}
  weights: {acc: 1.0, pitch: 1.0, liftoff: 10.0, speed: 0.0}
  optimizer: adam
  learning_rate: 0.3
  steps: 20
  gradient: forward
  speed_kmh: 20.0
  alpha: 1.0
  payload_kg: 0.0
time: {t0: 0.0, t1: 6.0, n_save: 301}
solver: {name: Rodas5, rtol: 1e-5, atol: 1e-7, max_steps: 100000, adjoint: forward, group_size: 1}
output: {plots: [history, before_after], dpi: 120}
