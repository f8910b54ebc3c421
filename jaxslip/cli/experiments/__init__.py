"""Experiment kinds of the command-line layer, registered by name in :data:`EXPERIMENTS`.

To add a kind, subclass :class:`Experiment` with its own config model and register it::

    @EXPERIMENTS.register("three_wheel")
    class ThreeWheelExperiment(Experiment): ...

and import its module here.
"""

from . import loader as loader  # kinds loader_ride, loader_speed_sweep, loader_optimise
from .base import EXPERIMENTS, Experiment, MemberStatus, RunResult
from .diagnose import DiagnoseExperiment
from .fitting import FitCurveExperiment, FitDynamicsExperiment, FitTirExperiment
from .robot import RobotExperiment
from .single_wheel import SingleWheelExperiment
from .sonar import SonarCourseExperiment, SonarRatesExperiment
from .tuning import TuneGainsExperiment

__all__ = [
    "DiagnoseExperiment",
    "EXPERIMENTS",
    "Experiment",
    "FitCurveExperiment",
    "FitDynamicsExperiment",
    "FitTirExperiment",
    "MemberStatus",
    "RobotExperiment",
    "RunResult",
    "SingleWheelExperiment",
    "SonarCourseExperiment",
    "SonarRatesExperiment",
    "TuneGainsExperiment",
]
