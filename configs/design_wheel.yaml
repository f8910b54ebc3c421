# Which run tells a friction torque on the wheel from a rolling resistance on the body?
#
#   jaxslip design configs/design_wheel.yaml --out runs/design_wheel
#
# Both explain runs in which the wheel rolls (the force is the torque over the radius); they
# part once the wheel slips. The design finds a 10 s torque profile within the rig's limits
# that separates them, by gradient through the stiff solves, and compares it with a chirp of
# the same limits. input.csv is the run to drive (t in s, torque in N m at 100 Hz).
name: design_wheel
description: a run that separates Coulomb drivetrain friction from rolling resistance
experiment: design

model:                         # the calibrated baseline
  vehicle: single_wheel
  mass: 2.0                    # kg
  radius: 0.3                  # m
  traction: {model: smooth_piecewise_linear, mu_peak: 0.8, lambda_peak: 0.15}
candidates:
  effects:
    - {effect: coulomb_drivetrain_friction, values: {T_c: 0.18}}   # N m
    - {effect: rolling_resistance, values: {c_rr: 0.03}}           # 1: 0.03 M g = 0.59 N
params: [curve.mu_peak]        # refitted with each candidate when confronted with the other
criterion: discriminate
limits: {duration: 10.0, sample_rate: 100.0, torque_max: 9.0, torque_rate_max: 30.0,
         n_knots: 21}
sigma: {v: 0.01, thetadot: 0.03}   # m/s, rad/s
starts: 4
steps: 30
check: true
output: {plots: [torque, predicted, history], dpi: 100}
