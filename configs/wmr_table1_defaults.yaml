# Fig. 6 / Table I of Balakrishna & Ghosal: the three-omni-wheel robot with slip
# (eq. (5)-(11)) tracking a circle of radius 2 m about the origin under the model-based
# law (eq. (16)), on three surfaces, one member each (a `zip` sweep):
#
#   mu_peak  Kp  Kv = 2 sqrt(Kp)   paper's max radial error max |2 - sqrt(x^2 + y^2)|
#   0.80     2   2.83              0.15 m
#   0.20     1   2.00              0.58 m
#   0.08     2   2.83              1.71 m
#
#   jaxslip run configs/wmr_table1_defaults.yaml --out /tmp/t1
#
# From the paper: L = 0.5 m, r = 0.1 m, M_p = 50 kg, I_p = 5 kg m^2, I_i = 2 kg m^2, the
# piecewise-linear curve of eq. (23) (peak at lambda = 0.15, mu(1) = 0.66 mu_peak), Ki = 0.
# NOT given in the paper, chosen here (so the figures need not match the paper's):
#   * the lap time of the reference: 20 s (0.63 m/s on the circle);
#   * the start state: at rest at (2, 0) with heading 0, where the reference is at t = 0
#     (it moves off counter-clockwise at once, so the start has a velocity error);
#   * the load split: M_p g / 3 on each wheel (wheel_loads: null);
#   * the horizon (one lap, 20 s), the save grid (every 0.05 s) and slip_eps = 0.01 rad/s.
name: wmr_table1_defaults
description: Table I with plain defaults for the unknowns (20 s lap, rest, fixed heading, equal loads)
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
  traction:           # eq. (23); mu_peak is swept below
    model: piecewise_linear
    mu_peak: 0.8
    lambda_peak: 0.15
    full_slip_ratio: 0.66

controller:
  law: model_based    # eq. (16), on the ideal-rolling model of eq. (13)
  kp: 2.0             # 1/s^2; swept below
  kv: null            # null -> Kv = 2 sqrt(Kp), per member (the paper's choice)
  frame: body

reference:
  path: circle
  radius: 2.0         # m (paper)
  center: [0.0, 0.0]  # m (paper)
  period: 20.0        # s, lap time (not in the paper)
  phase: 0.0          # starts at (2, 0)
  heading: fixed      # psi_d = 0

initial_state:
  start: rest         # at the reference pose at t = 0, i.e. (2, 0, 0), not moving
  offset: [0.0, 0.0, 0.0]

compare:
  table: table1
  source: Balakrishna & Ghosal (1995), Table I (max radial error)
  paper:
    max_radial_error_m: [0.15, 0.58, 1.71]

time: {t0: 0.0, t1: 20.0, n_save: 401}   # s; one lap

solver:               # jaxslip's Rosenbrock solver (the equations are stiff near rolling)
  name: Rodas5
  linear_solver: gauss_jordan
  rtol: 1e-6
  atol: 1e-8
  max_steps: 16384

sweep:
  zip:                # the three cases of Table I, varied together
    model.traction.mu_peak: [0.80, 0.20, 0.08]
    controller.kp: [2.0, 1.0, 2.0]

output:
  plots: [xy_time, paths, error_dynamics]
  dpi: 150
