"""Rides of the backhoe loader and its parametric optimisation.

* :func:`ride_models` builds a batch of :class:`~jaxslip.vehicles.loader.BackhoeLoader` rides
  (speeds x bucket loads x road realisations, each beside its smooth-road twin), stacked for
  one :func:`jaxslip.simulate_batch`;
* :func:`ride_metrics` reduces the solves to the paper's figures: the fraction of time with
  a wheel off the ground per axle, the mean speed and its loss against the smooth road, and
  the vibration intensity at the seat;
* :func:`speed_table` averages them per speed and bucket load over the road realisations
  (:func:`speed_table_metrics`: as flat key figures), :func:`ride_status` gives a batch's
  one status;
* :func:`optimise_loader` chooses design and operating parameters by gradient (optax) to
  reduce vibration and lift-off averaged over road realisations, and returns a
  :class:`LoaderOptResult` with a status; :func:`compare_rides` rides the machine at its
  initial and chosen parameters (a :class:`RideComparison`: the dataset, the figures
  before and after, a status).

**Speed.** A ride "at 20 km/h" sets the total gear ratio with
:func:`~jaxslip.vehicles.loader.gear_ratio_for_speed` and starts at that speed; the speed the
machine then keeps is the drive train's, measured on the smooth road.

**Lift-off.** A wheel counts as off the ground where ``N_i < liftoff_fraction * N_i,static``
(default 1 %: the smoothed normal force is exactly zero only a little beyond contact). Times
before the road has faded in (``x`` of the rear axle below ``start + fade_in``) are left out.
The optimisation uses a smooth stand-in, the mean over time of
``sigmoid((0.05 - N_i / N_i,static) / 0.02)``.

The package's modules: ``_rides`` (the batches of rides and their figures), ``_objective``
(the optimisation's objective), ``_optimise`` (the optimisation, the rides before and
after); each imports only those before it. Everything public is here. It imports the
simulation, vehicle and tire layers and :mod:`jaxslip.identification.tuning` (the
optimisers), never :mod:`jaxslip.sensing` or the CLI.
"""

from jaxslip.identification.loader_opt._objective import (
    OPT_PARAMETERS,
    WEIGHTS,
    LoaderObjective,
    loader_objective,
)
from jaxslip.identification.loader_opt._optimise import (
    LoaderOptResult,
    RideComparison,
    compare_rides,
    optimise_loader,
)
from jaxslip.identification.loader_opt._rides import (
    RIDE_METRICS,
    SPEED_TABLE,
    RideBatch,
    ride_metrics,
    ride_models,
    ride_status,
    ride_too_short,
    speed_table,
    speed_table_metrics,
)

__all__ = [
    "OPT_PARAMETERS",
    "WEIGHTS",
    "RIDE_METRICS",
    "SPEED_TABLE",
    "RideBatch",
    "ride_models",
    "ride_metrics",
    "ride_too_short",
    "ride_status",
    "speed_table",
    "speed_table_metrics",
    "LoaderObjective",
    "loader_objective",
    "LoaderOptResult",
    "optimise_loader",
    "RideComparison",
    "compare_rides",
]
