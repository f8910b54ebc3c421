"""Simulation: :func:`~jaxslip.simulation.integrate.simulate` and its batch, the solver
settings (diffrax's implicit solvers), sweeps over adhesion and gains with their executors,
and synthetic measured runs. Imports the vehicle and tire layers (and control through the
models it is given), never identification or sensing."""

from . import executors, integrate, metrics, solvers, sweeps, synthetic

__all__ = ["executors", "integrate", "metrics", "solvers", "sweeps", "synthetic"]
