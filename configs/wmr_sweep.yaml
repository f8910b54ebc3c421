# A 32 x 32 sweep around Fig. 6 / Table I of Balakrishna & Ghosal: the robot with slip
# (eq. (5)-(11)) on the 2 m circle under the model-based law (eq. (16)), over the peak
# adhesion mu_peak in [0.05, 0.9] and the gain Kp in [0.5, 4] (32 equally spaced values
# each; Kv = 2 sqrt(Kp) for every member), reduced to the max radial error per member.
#
#   jaxslip run configs/wmr_sweep.yaml --out /tmp/wmr_sweep
#
# The 1024 members are solved 256 at a time (4 compiled, vmapped chunks) into the
# resumable store DIR/sweep.zarr: rerun the same command on the same DIR after an
# interruption and only the unfinished chunks are computed. Trajectories are not kept
# (more than 64 members); the heatmap shows the max radial error over the grid.
#
# Robot and curve as in the paper (see wmr_table1.yaml); NOT given in the paper, chosen
# here as in wmr_table1.yaml: the lap time (20 s), the start (at rest at (2, 0)), the
# load split (M_p g / 3 per wheel), the horizon (one lap) and the save grid (every 0.1 s).
name: wmr_sweep
description: max radial error over mu_peak x Kp, circle R = 2 m, model-based control
experiment: robot

model:
  plant: slip
  L: 0.5
  radius: 0.1
  mass: 50.0
  inertia: 5.0
  wheel_inertia: 2.0
  wheel_loads: null   # N; null -> M_p g / 3 per wheel (not in the paper)
  slip_eps: 0.01
  wheel_angles: false # drop theta_1..3 from the state (they feed back into nothing): cheaper steps
  traction:
    model: piecewise_linear
    mu_peak: 0.8      # swept below
    lambda_peak: 0.15
    full_slip_ratio: 0.66

controller:
  law: model_based
  kp: 2.0             # swept below
  kv: null            # Kv = 2 sqrt(Kp), per member
  frame: body

reference:
  path: circle
  radius: 2.0
  center: [0.0, 0.0]
  period: 20.0        # s (not in the paper)
  phase: 0.0
  heading: fixed

initial_state: {start: rest, offset: [0.0, 0.0, 0.0]}

time: {t0: 0.0, t1: 20.0, n_save: 201}

solver:
  name: Rodas5
  linear_solver: gauss_jordan
  rtol: 1e-6
  atol: 1e-8
  max_steps: 16384

sweep:
  grid:               # 32 x 32 = 1024 members, mu_peak varying slowest
    model.traction.mu_peak: [
      0.05, 0.077419, 0.104839, 0.132258, 0.159677, 0.187097, 0.214516, 0.241935,
      0.269355, 0.296774, 0.324194, 0.351613, 0.379032, 0.406452, 0.433871, 0.46129,
      0.48871, 0.516129, 0.543548, 0.570968, 0.598387, 0.625806, 0.653226, 0.680645,
      0.708065, 0.735484, 0.762903, 0.790323, 0.817742, 0.845161, 0.872581, 0.9
    ]
    controller.kp: [
      0.5, 0.612903, 0.725806, 0.83871, 0.951613, 1.064516, 1.177419, 1.290323,
      1.403226, 1.516129, 1.629032, 1.741935, 1.854839, 1.967742, 2.080645, 2.193548,
      2.306452, 2.419355, 2.532258, 2.645161, 2.758065, 2.870968, 2.983871, 3.096774,
      3.209677, 3.322581, 3.435484, 3.548387, 3.66129, 3.774194, 3.887097, 4.0
    ]
  chunk_size: 256

output:
  plots: [heatmap]
  dpi: 150
  keep_trajectories: null   # null -> kept only up to 64 members
