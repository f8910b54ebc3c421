# EERUF's claim, measured: erroneous-reading and missed-obstacle rates of conventional firing
# and Borenstein & Koren's Error Eliminating Rapid Ultrasonic Firing against the firing rate
# 1/T_p of a 24-sensor ring (jaxslip.sensing.sonar; the same Monte-Carlo as experiments/eeruf_rates.py,
# whose defaults and seeds these are: it measured the table of SONAR_NOTES.md in 74 s).
#
#   jaxslip run configs/sonar_rates.yaml --out /tmp/sonar_rates
#
# Every trial is a random 8 m x 8 m room with poles (8 mm to 0.1 m) and another robot, seen
# by a static robot at a random pose; crosstalk through critical paths, Poisson noise and a
# periodic foreign robot; both schedules see the same rooms and noise draws. Writes rates.md
# (every rate with its standard error; trials are the independent units), summary.json (the
# key figures per T_p) and rates.png.
#
# From the paper: the ring of 24 sensors at 15 deg, the timing quantities and EERUF's test
# |T_echo[n] - T_echo[n-1]| <= T_delta. NOT given in the fragment, chosen here (see
# jaxslip/sensing/sonar.py): beam width, echo threshold, the noise rates, the EERUF delays
# (T_wait_a = 0, T_wait_b = 1.5 T_delta (5 i mod 12)), the firing order, the rooms.
name: sonar_rates
description: EERUF vs conventional firing, error rates against firing rate (24-sensor ring)
experiment: sonar_rates

ring:
  n_sensors: 24             # N (paper: 24 at 15 deg)
  ring_radius: 0.6          # m, transducers from the robot's centre
  beam_width_deg: 25.0      # full beam angle, deg (wider than the 15-deg spacing)
  max_range: 3.0            # m; T_wind = 2 max_range / c = 17.5 ms
  T_wind: null              # s; give it instead of max_range to set the window directly
  speed_of_sound: 343.0     # c, m/s
  echo_threshold: 0.02      # relative to a wall at 1 m: walls to 7.1 m, 8-mm poles to 3.8 m
  reference_diameter: 0.1   # m; thinner poles echo sqrt(d / 0.1) as strongly
  heading_offset_deg: 0.0   # deg, sensor 0 in the body frame
  walls: specular           # specular | diffuse

noise:
  noise_rate: 0.5           # Poisson noise pulses per sensor, 1/s
  foreign_period: 0.1       # s, a foreign robot firing periodically
  foreign_exposure: 0.1     # probability that a sensor hears it (per trial)
  jitter: 2.0e-5            # s, sd of every arrival time
  error_tolerance: 5.0e-4   # s: a reading further than this (8.6 cm) from the true one is T_err

timing:
  # Periods, s: from about conventional firing's crosstalk-free period (0.99 s here) down
  # to just above T_wind + max |T_wait_b - T_wait_a| (34 ms): 1 to 28.6 Hz per sensor.
  T_p: [1.0, 0.5, 0.3, 0.2, 0.15, 0.1, 0.07, 0.05, 0.035]
  T_delta: 1.0e-3           # s, largest difference of consecutive readings (17 cm of range)
  T_wait_a: null            # s, per sensor (list of 24); null: 0
  T_wait_b: null            # s, per sensor; null: wait_step_factor T_delta (5 i mod wait_levels)
  wait_step_factor: 1.5     # x T_delta
  wait_levels: 12
  stride: 7                 # firing order 0, 7, 14, ... (consecutive firings 105 deg apart)

room:
  size: 8.0                 # m, square room
  n_poles: 12
  pole_diameter: [0.008, 0.1]   # m, [min, max]
  n_robots: 1               # other robots, circles of robot_radius
  robot_radius: 0.3         # m
  clearance: 1.0            # m, free radius around our robot

monte_carlo:
  seeds: [0, 1, 2]          # pooled; 3 x 64 rooms per T_p
  trials: 64                # rooms per seed and T_p
  periods: 40               # fired per room (the first 2 dropped)

output: {plots: [rates], dpi: 120}
