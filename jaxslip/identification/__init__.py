"""Identification: traction-curve fits, dynamics fits through the ODE, ``.tir`` fits,
gradient tuning of controller gains, the loader's parametric optimisation and the
discrepancy diagnosis. Imports every layer below it (simulation, control, vehicles,
tires), never :mod:`jaxslip.sensing` or the CLI."""

from . import curves, diagnosis, dynamics, loader_opt, tire_fit, tuning

__all__ = ["curves", "diagnosis", "dynamics", "loader_opt", "tire_fit", "tuning"]
