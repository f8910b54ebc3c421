# Which run of the omni robot tells a drag on its body from viscous friction in its wheel
# bearings?
#
#   jaxslip design configs/design_robot.yaml --out runs/design_robot
#
# Both slow the robot down; the drag acts on the body's speed, the bearing friction on the
# wheels' rates, so they part when the wheels slip. The design finds the three wheel torques
# of a 3 s run within each wheel's limits and within a 1 m safety box around the start, by
# gradient through the stiff solves, and compares it with phase-shifted chirps of the same
# limits. input.csv is the run to drive (t in s, tau1..3 in N m at 20 Hz: the columns of
# the robot's measured runs).
name: design_robot
description: a run of the omni robot that separates body drag from bearing friction
experiment: design

model:                         # the calibrated baseline (open loop)
  vehicle: omni_robot
  L: 0.5                       # m
  radius: 0.1                  # m
  mass: 50.0                   # kg
  inertia: 5.0                 # kg m^2
  wheel_inertia: 2.0           # kg m^2
  wheel_angles: false          # theta1..3 feed back into nothing
  traction: {model: smooth_piecewise_linear, mu_peak: 0.3, lambda_peak: 0.15}
candidates:
  effects:
    - {effect: linear_drag, values: {c_v: 20.0}}               # N s/m
    - {effect: viscous_bearing_friction, values: {b: 0.1}}     # N m s
params: [curve.mu_peak]        # refitted with each candidate when confronted with the other
criterion: discriminate
limits: {duration: 3.0, sample_rate: 20.0, torque_max: [20.0, 20.0, 10.0],
         torque_rate_max: 60.0, n_knots: 7, position_max: 1.0}   # s, Hz, N m, N m/s, -, m
sigma: {V1: 0.01, V2: 0.01, psidot: 0.01, thetadot1: 0.03, thetadot2: 0.03,
        thetadot3: 0.03}       # m/s, rad/s
starts: 2
steps: 10
check: true
output: {plots: [torque, predicted, history], dpi: 100}
