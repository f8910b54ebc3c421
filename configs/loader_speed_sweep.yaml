# Lift-off and speed loss of the unsprung backhoe loader from 5 to 30 km/h, over three
# ISO 8608 class-D road realisations plus the smooth road, empty and with a 2000 kg bucket:
# 6 x 2 x 4 = 48 rides in one compiled solve, one ride after another (solver.group_size 1:
# a smooth-road ride takes ~60 steps, a rough one up to ~3700, and rides vmapped in lockstep
# would all take the most). Does the rear axle lift off below about
# 24 km/h (the paper's Fig. 5)? summary.json's "table" gives, per speed and load, the
# time fraction with a wheel off the ground per axle and the mean speed loss.
#
#   jaxslip run configs/loader_speed_sweep.yaml --out /tmp/loader_sweep
name: loader_speed_sweep
description: Backhoe loader, 5-30 km/h, ISO 8608 class D, 3 realisations, bucket 0 / 2000 kg
experiment: loader_speed_sweep
road: {road_class: D, seeds: [0, 1, 2], num_waves: 96, fade_in: 5.0}
ride:
  speeds_kmh: [5.0, 10.0, 15.0, 20.0, 25.0, 30.0]
  alpha: 1.0
  payloads_kg: [0.0, 2000.0]
time: {t0: 0.0, t1: 12.0, n_save: 601}
solver: {name: Rodas5, rtol: 1e-5, atol: 1e-7, max_steps: 200000, adjoint: forward, group_size: 1}
output: {plots: [liftoff, speed_loss], dpi: 120}
