# Traction-curve parameters of the three-omni-wheel robot fitted through the ODE to a
# measured open-loop run (jaxslip.fit_dynamics on jaxslip.OmniRobot, single shooting).
#
#   jaxslip run configs/fit_dynamics_robot.yaml --out /tmp/fit_dynamics_robot
#   jaxslip run configs/fit_dynamics_robot.yaml --out /tmp/fit_dynamics_robot --data my_run.csv
#
# The data are SYNTHETIC: data/robot_run.csv is a run of this robot (the paper's masses,
# wheel_angles false) with the TRUE mu_peak = 0.3, lambda_peak = 0.15 on a smooth
# piecewise-linear curve, from rest, under the wheel torques in its columns tau1..3 (two
# trapezoid pulses of opposite sign per wheel, 40-65 N m, which spin every wheel up to a
# slip of 0.44-0.50 and brake it back); 201 samples on [0, 4] s of the body velocities V1,
# V2, psidot and the wheel rates thetadot1..3 with 1 % Gaussian noise (per-sample sigma in
# sigma_*), written by experiments/make_robot_data.py. The torques are the model's inputs
# (data.inputs), interpolated linearly, which reproduces the trapezoids exactly. The start
# below is 50 % off (mu_peak 0.45, lambda_peak 0.225); the fit lands within 2 % of the
# truth (about 0.1 %).
name: fit_dynamics_robot
description: mu_peak and lambda_peak of the omni robot from noisy body and wheel rates
experiment: fit_dynamics

model:                     # the start model (the robot kind's model keys)
  vehicle: omni_robot      # jaxslip.OmniRobot in open loop
  L: 0.5                   # m
  radius: 0.1              # m
  mass: 50.0               # kg
  inertia: 5.0             # kg m^2
  wheel_inertia: 2.0       # kg m^2
  wheel_angles: false      # theta1..3 feed back into nothing and are not measured
  traction:
    model: smooth_piecewise_linear
    mu_peak: 0.45          # start: truth 0.3
    lambda_peak: 0.225     # start: truth 0.15
initial_state: {}          # rest (every state 0); `from_data` takes the first samples

data:
  file: data/robot_run.csv   # relative to this file
  time_column: t             # s
  inputs: {torques: [tau1, tau2, tau3]}   # N m -> OmniRobot.torques[0..2]
  input_interpolation: linear
  channels: {V1: V1, V2: V2, psidot: psidot,
             thetadot1: thetadot1, thetadot2: thetadot2, thetadot3: thetadot3}
  sigma_columns: {V1: sigma_V1, V2: sigma_V2, psidot: sigma_psidot,
                  thetadot1: sigma_thetadot1, thetadot2: sigma_thetadot2,
                  thetadot3: sigma_thetadot3}

params: [curve.mu_peak, curve.lambda_peak]   # dotted paths into jaxslip.OmniRobot
bounds: {}
method: single             # single | multiple shooting
solver: {name: Rodas4, rtol: 1e-8, atol: 1e-10, adjoint: forward}

output: {plots: [fit], dpi: 90}
