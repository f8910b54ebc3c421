# The loader paper's Fig. 5-7: the unsprung backhoe loader at 20 km/h over an ISO 8608
# class-D road, with an empty and a 2000 kg bucket, each beside its smooth-road twin
# (4 rides in one compiled solve, one after another: solver.group_size 1).
#
#   jaxslip run configs/loader_ride.yaml --out /tmp/loader_ride
#
# From the paper: the machine's masses, inertias, geometry, tire stiffness, delta = 0.2,
# f = 0.03, bucket 0 / 2000 kg. NOT given in the paper, chosen (see jaxslip.BackhoeLoader):
# the road (ISO 8608 class D, seed 0), half tracks 0.95 m, J_a = 40 kg m^2, beta = 20,
# the engine curve family, the adhesion curves, the bucket position.
# The speed is reached by choosing the gear ratio (the drive train sets the actual speed).
name: loader_ride
description: Backhoe loader, 20 km/h, ISO 8608 class D, bucket 0 / 2000 kg (Fig. 5-7)
experiment: loader_ride
machine: {c1: 7.676e5, c2: 1.383e6, delta: 0.2, f1: 0.03, f2: 0.03, mu_max: 0.7, s_kr: 0.15}
road: {road_class: D, seeds: [0], num_waves: 96, fade_in: 5.0}
ride: {speed_kmh: 20.0, alpha: 1.0, payloads_kg: [0.0, 2000.0]}
time: {t0: 0.0, t1: 20.0, n_save: 1001}
solver: {name: Rodas5, rtol: 1e-5, atol: 1e-7, max_steps: 200000, adjoint: forward, group_size: 1}
output: {plots: [fig5, fig6, fig7], dpi: 120}
