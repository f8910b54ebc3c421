# Fig. 6 / Table I of Balakrishna & Ghosal: the three-omni-wheel robot with slip
# (eq. (5)-(11)) tracking a circle of radius 2 m about the origin under the model-based
# law (eq. (16)), on three surfaces, one member each (a `zip` sweep):
#
#   mu_peak  Kp  Kv = 2 sqrt(Kp)   paper's max radial error max |2 - sqrt(x^2 + y^2)|
#   0.80     2   2.83              0.15 m
#   0.20     1   2.00              0.58 m
#   0.08     2   2.83              1.71 m
#
#   jaxslip run configs/wmr_table1.yaml --out /tmp/t1
#
# From the paper: L = 0.5 m, r = 0.1 m, M_p = 50 kg, I_p = 5 kg m^2, I_i = 2 kg m^2, the
# piecewise-linear curve of eq. (23) (peak at lambda = 0.15, mu(1) = 0.66 mu_peak), Ki = 0.
# NOT given in the paper: here they take the values that `experiments/fit_table1.py` found
# to reproduce Table I best (a vmapped jaxslip search over lap time, start speed, heading
# law and load split; see the README):
#   * the lap time of the reference: 12 s (1.05 m/s on the circle);
#   * the heading law: tangent (psi_d follows the direction of travel);
#   * the start state: at (2, 0) with heading psi_d(0), moving at 5% of the reference speed;
#   * the load split: 41.3% of M_p g on wheel 1, the rest shared by wheels 2 and 3;
#   * the horizon (20 s), the save grid (every 0.05 s) and slip_eps = 0.01 rad/s.
name: wmr_table1
description: Table I with the fitted unknowns (lap 12 s, tangent heading, 5% start speed, loads 41/29/29%)
experiment: robot

model:
  plant: slip         # OmniRobot, eq. (5)-(11)
  L: 0.5              # m (paper)
  radius: 0.1         # m (paper)
  mass: 50.0          # M_p, kg (paper)
  inertia: 5.0        # I_p, kg m^2 (paper)
  wheel_inertia: 2.0  # I_i, kg m^2 (paper)
  wheel_loads: [202.67, 143.83, 143.83]   # N: 0.4133, 0.2933, 0.2933 of M_p g (fitted)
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
  period: 12.0        # s, lap time (fitted)
  phase: 0.0          # starts at (2, 0)
  heading: tangent    # psi_d along the direction of travel (fitted)

initial_state:
  start: rest
  speed_fraction: 0.05   # start moving at 5% of the reference velocity (fitted)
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
