# The slipping omni robot through a course of 8-mm poles, fed by the sonar ring
# (jaxslip.sensing.avoidance.run_course; the course of experiments/sonar_course.py).
#
#   jaxslip run configs/sonar_course.yaml --out /tmp/sonar_course
#
# Closed loop in control steps of time.dt: the ring fires (crosstalk, noise), the schedule's
# filter (EERUF's T_delta test, or none) passes readings to a reactive free-corridor law, a
# computed-torque velocity loop sets the wheel torques (held over the step), and diffrax
# integrates the slipping robot (eq. (10)-(11)). Three firing set-ups x three surfaces
# (model.traction.mu_peak, the sweep: members) x three course seeds. Key figures per set-up
# and member in summary.json: poles touched (collisions), max lateral deviation, time to goal,
# erroneous readings passed on; plot paths.png.
#
# From the papers: the robot (Balakrishna & Ghosal Sec. VI), 8-mm poles, 1 m/s, EERUF's test.
# NOT given, chosen here: the course layout, the avoidance law and its gains, the sonar's
# beam, threshold and noise (see configs/sonar_rates.yaml), the traction curve's shape.
name: sonar_course
description: omni robot through 8-mm poles, EERUF vs conventional firing, mu_peak 0.8/0.3/0.1
experiment: sonar_course

model:
  plant: slip               # the slipping OmniRobot (the only plant here)
  L: 0.5                    # m (paper)
  radius: 0.1               # m (paper)
  mass: 50.0                # kg (paper)
  inertia: 5.0              # kg m^2 (paper)
  wheel_inertia: 2.0        # kg m^2 (paper)
  wheel_loads: null         # N; null -> M_p g / 3 each
  traction: {model: smooth_piecewise_linear, mu_peak: 0.8, lambda_peak: 0.15}
  wheel_angles: false       # 9 states: cheaper implicit steps

ring:
  n_sensors: 24
  ring_radius: 0.6          # m
  beam_width_deg: 25.0      # deg
  max_range: 3.0            # m; T_wind = 17.5 ms
  echo_threshold: 0.02
  walls: specular

noise:
  noise_rate: 0.5           # 1/s per sensor
  foreign_period: 0.1       # s
  foreign_exposure: 0.1
  jitter: 2.0e-5            # s
  error_tolerance: 5.0e-4   # s

timing:                     # EERUF's delays and filter; the firing order of both schedules
  T_delta: 1.0e-3           # s
  T_wait_a: null            # s per sensor; null: 0
  T_wait_b: null            # s per sensor; null: 1.5 T_delta (5 i mod 12)
  stride: 7

setups:                     # T_p: s, whole control steps; null: the crosstalk-free period
  - {label: eeruf_50ms, schedule: eeruf, T_p: 0.05}
  - {label: conventional_50ms, schedule: conventional, T_p: 0.05}
  - {label: conventional_safe, schedule: conventional, T_p: null}   # 0.99 s -> 1.0 s

avoidance:
  goal: [15.0, 0.0]         # m
  v_max: 1.0                # m/s (the paper's course speed)
  body_radius: 0.6          # m, free-corridor width is body_radius + margin
  margin: 0.15              # m
  look_ahead: 1.5           # m
  d_slow: 1.0               # m
  hold: 0.5                 # s, how long a range is remembered
  k_v: 3.0                  # 1/s, velocity loop
  a_max: 1.5                # m/s^2
  k_psi: 4.0                # 1/s^2, heading hold
  n_headings: 72            # 5-deg candidate headings

course:
  seeds: [0, 1, 2]          # layout key 100 + s, noise key s
  rows: 6                   # rows of poles every 1.5 m from x = 2 m
  spacing: 1.5              # m
  gap: 2.5                  # m across a row, alternate rows staggered
  pole_diameter: 0.008      # m
  jitter: 0.2               # +- m
  corridor: 3.0             # walls at Y = +-3 m
  start: [0.0, 0.0]         # m, at rest, heading 0
  goal_tolerance: 0.3       # m
  body_radius: null         # m, for collisions; null: ring.ring_radius

time: {t1: 25.0, dt: 0.05}  # s: duration, control step (500 steps)
solver: {name: Kvaerno5, rtol: 1.0e-5, atol: 1.0e-7, max_steps: 4096}   # per control step

sweep:
  grid:
    model.traction.mu_peak: [0.8, 0.3, 0.1]

output: {plots: [paths], dpi: 110}
