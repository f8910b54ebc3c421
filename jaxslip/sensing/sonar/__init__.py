"""Ultrasonic range sensing with a sonar ring, crosstalk, external noise and EERUF.

After Borenstein & Koren, "Error Eliminating Rapid Ultrasonic Firing for Mobile Robot
Obstacle Avoidance" (the second paper of ``shared/papers/000_48efaa60cd6858f0.txt``; only
its abstract, nomenclature and introduction survive there). Timing quantities carry the
paper's names (nomenclature):

* ``T_p``: period in which each sensor fires once, s;
* ``T_wind``: the time a sensor is "open" for an echo after firing, s (``2 max_range / c``);
* ``T_i_nom = T_p / N``: nominal interval between scheduled firings, s;
* ``T_lag``: when a sensor is scheduled after the beginning of a period, s;
* ``T_wait_a`` / ``T_wait_b``: EERUF's alternating delays after the scheduled time, s;
* ``T_fire = T_lag + T_wait``: when the sensor actually fires in its period, s;
* ``T_echo``: time from firing to receiving an echo, s;
* ``T_L = L / c``: travel time of a burst through a critical path ``x -> y`` of length ``L``;
* ``T_delta``: largest allowed difference between two consecutive readings of a sensor, s;
* ``T_idle``: time from receiving an echo to the beginning of the next period, s;
* ``T_err``: an erroneous reading (here: flagged in the ground truth, :class:`SonarTrace`).

Model (choices the fragment does not fix are documented where they are made):

* **Geometry.** A ring of ``N`` sensors on a circle of radius ``ring_radius`` around the
  robot's centre, sensor ``i`` pointing at ``heading_offset + 2 pi i / N`` in the body
  frame. A sensor's beam is a 2D cone of full angle ``beam_width``. The world holds wall
  segments and circles (poles of any diameter, other robots).
* **Ranging ("ray casting within the beam").** A sensor reports the *first* echo above
  threshold, i.e. the shortest path to any reflecting point inside its beam: the minimum
  over the continuum of rays in the cone, computed exactly (convex distance over a convex
  set: the unconstrained minimiser clamped to the in-beam interval; see
  :func:`segment_path_length` and :func:`circle_cone_range`). Circles (poles, robots)
  echo from their nearest in-beam point. Walls are specular by default (smooth at a
  7-mm wavelength: a wall echoes only if the perpendicular from the sensor, or for
  crosstalk Heron's mirror point, lies in the beam, so oblique walls are invisible);
  ``SonarRing.walls = "diffuse"`` makes every wall point in the beam echo.
* **Echo strength.** Amplitude ``A = s / r^2`` at range ``r`` (m), ``s = 1`` for walls and
  for circles of diameter >= ``reference_diameter`` (0.1 m), ``s = sqrt(d /
  reference_diameter)`` for thinner ones (the echo of a cylinder large against the
  wavelength grows as ``sqrt(radius)``). An echo counts if ``A >= echo_threshold``. The
  default threshold 0.02 detects walls to 7.1 m and an 8-mm pole to 3.8 m, beyond the
  default 3-m ``max_range``: the paper found 15-degree spacing detects 8-mm poles.
* **Crosstalk.** A burst of sensor ``x`` reaches sensor ``y`` through a reflector along the
  shortest path ``x -> q -> y`` with ``q`` inside both beams (for a wall: the Heron
  mirror point clamped to the common in-beam interval; for a circle: via its centre,
  ``|x c| + |c y| - 2 r``). Occlusion of the two legs by other reflectors is neglected.
  ``x == y`` is the sensor's own echo: landing in a *later* window of the same sensor
  it is an error too (an echo from beyond ``max_range``).
* **External noise.** Two sources, rates as parameters: a Poisson process of noise pulses
  at every sensor (``noise_rate``, 1/s), and a foreign robot firing its own sensors
  periodically (period ``foreign_period``), whose bursts reach each of our sensors with
  probability ``foreign_exposure`` per trial at a random phase (the worst case of the
  paper's "other robots at the same frequency": a strictly periodic interferer).
* **A reading.** The earliest arrival in the window: own echo, crosstalk or noise. It is
  erroneous (``T_err``) if it differs from the own echo (or from "no echo", reported as
  ``T_wind``) by more than ``error_tolerance``.

Schedules (:class:`ConventionalSchedule`, :class:`EERUFSchedule`) give the firing times;
EERUF's filter accepts reading ``n`` of a sensor only if
``|T_echo[n] - T_echo[n-1]| <= T_delta`` (the paper's comparison of consecutive readings).
Because the alternating delays change the relative firing time of every pair of sensors
from one period to the next, a crosstalk (or foreign) arrival moves by
``(T_wait_b - T_wait_a)_x - (T_wait_b - T_wait_a)_y`` between consecutive readings of ``y``
and is rejected, while a true echo stays put.

The package's modules, cut along the way a reading is made (each imports only those
before it; everything public is here, at ``jaxslip.sensing.sonar``): ``_geometry`` (the
ring, the world, ranges and critical paths), ``_schedules`` (conventional firing, EERUF),
``_firing`` (noise and the readings of a static scene), ``_montecarlo`` (counts per
trial, random rooms), ``_rates`` (error rates against the firing rate: the sweep, its
dataset, table and key figures). It imports JAX, xarray (for its dataset) and jaxslip's
private helpers only, never another part of jaxslip (the closed loop that drives the robot
with it is :mod:`jaxslip.sensing.avoidance`).
"""

from jaxslip.sensing.sonar._firing import (
    NoiseModel,
    SonarTrace,
    lookback_periods,
    simulate_firings,
)
from jaxslip.sensing.sonar._geometry import (
    SPEED_OF_SOUND,
    SonarRing,
    World,
    circle_cone_range,
    critical_paths,
    segment_path_length,
    true_ranges,
)
from jaxslip.sensing.sonar._montecarlo import (
    RoomSpec,
    TrialStats,
    monte_carlo,
    random_world,
    trial_stats,
)
from jaxslip.sensing.sonar._rates import (
    RATE_QUANTITIES,
    SCHEDULES,
    RateSweep,
    pool_rate_sweeps,
    pooled_rate_sweep,
    rate_metrics,
    rate_sweep,
    rate_table,
)
from jaxslip.sensing.sonar._schedules import (
    AbstractSchedule,
    ConventionalSchedule,
    EERUFSchedule,
    conventional_period,
    crosstalk_free_period,
    default_waits,
    eeruf_accept,
)

__all__ = [
    "SPEED_OF_SOUND",
    "SonarRing",
    "World",
    "segment_path_length",
    "circle_cone_range",
    "true_ranges",
    "critical_paths",
    "AbstractSchedule",
    "ConventionalSchedule",
    "EERUFSchedule",
    "eeruf_accept",
    "default_waits",
    "conventional_period",
    "crosstalk_free_period",
    "NoiseModel",
    "SonarTrace",
    "lookback_periods",
    "simulate_firings",
    "TrialStats",
    "trial_stats",
    "RoomSpec",
    "random_world",
    "monte_carlo",
    "SCHEDULES",
    "RATE_QUANTITIES",
    "RateSweep",
    "rate_sweep",
    "pooled_rate_sweep",
    "pool_rate_sweeps",
    "rate_table",
    "rate_metrics",
]
