# Fig. 5 of Balakrishna & Ghosal (case 1): the three-omni-wheel robot with slip
# (eq. (5)-(11)) following a straight line under the Cartesian PID law of eq. (14)-(15),
# Kp = 15, Kv = 2 sqrt(Kp) = 7.75, Ki = 0.10, on a surface of peak adhesion mu_peak = 0.8.
#
#   jaxslip run configs/wmr_case1_pid_line.yaml --out /tmp/case1
#
# From the paper: L = 0.5 m, r = 0.1 m, M_p = 50 kg, I_p = 5 kg m^2, I_i = 2 kg m^2, the
# piecewise-linear curve of eq. (23), the gains and mu_peak above.
# NOT given in the paper, chosen here:
#   * the line: along x from the origin at 0.5 m/s, heading held at 0 (a walking-pace
#     speed for a 50 kg platform);
#   * the start state: at rest at the origin, where the reference is at t = 0;
#   * the load split: M_p g / 3 on each wheel (wheel_loads: null);
#   * the horizon (30 s), the save grid (every 0.05 s) and slip_eps = 0.01 rad/s.
# The PID gains act on forces (N/m, N s/m, N/(m s)) through tau = [R]^-T F, and the
# wheels' inertia adds 3/2 I_i / r^2 = 300 kg to the robot's 50 kg along x and y, so with
# these gains the loop is slow and lightly damped (natural period ~30 s).
name: wmr_case1_pid_line
description: Balakrishna & Ghosal Fig. 5, straight line at 0.5 m/s, PID, mu_peak 0.8
experiment: robot

model:
  plant: slip         # OmniRobot, eq. (5)-(11)
  L: 0.5              # m (paper)
  radius: 0.1         # m (paper)
  mass: 50.0          # M_p, kg (paper)
  inertia: 5.0        # I_p, kg m^2 (paper)
  wheel_inertia: 2.0  # I_i, kg m^2 (paper)
  wheel_loads: null   # N; null -> M_p g / 3 per wheel (not in the paper)
  slip_eps: 0.01      # rad/s
  traction:           # eq. (23)
    model: piecewise_linear
    mu_peak: 0.8
    lambda_peak: 0.15
    full_slip_ratio: 0.66

controller:
  law: pid            # eq. (14)-(15)
  kp: 15.0            # paper
  kv: null            # null -> Kv = 2 sqrt(Kp) = 7.746 (paper)
  ki: 0.10            # paper
  frame: body

reference:
  path: line
  start: [0.0, 0.0]   # m (our choice)
  velocity: [0.5, 0.0]  # m/s, along x (our choice)
  heading: 0.0        # rad

initial_state:
  start: rest         # at the origin, not moving (our choice)
  offset: [0.0, 0.0, 0.0]

time: {t0: 0.0, t1: 30.0, n_save: 601}   # s

solver:               # jaxslip's Rosenbrock solver (the equations are stiff near rolling)
  name: Rodas5
  linear_solver: gauss_jordan
  rtol: 1e-6
  atol: 1e-8
  max_steps: 16384

output:
  plots: [xy_time]   # a straight line: its path figure would show one line (x(t) is panel a)
  dpi: 150
