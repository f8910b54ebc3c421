"""Experiment kinds of the command-line layer, registered by name in :data:`EXPERIMENTS`.

To add a kind, subclass :class:`Experiment` with its own config model and register it::

    @EXPERIMENTS.register("three_wheel")
    class ThreeWheelExperiment(Experiment): ...

and import its module here.
"""

from jaxslip.cli.experiments import (
    loader as loader,  # kinds loader_ride, loader_speed_sweep, loader_optimise
)
from jaxslip.cli.experiments.base import EXPERIMENTS, Experiment, MemberStatus, RunResult
from jaxslip.cli.experiments.design import DesignExperiment
from jaxslip.cli.experiments.diagnose import DiagnoseExperiment
from jaxslip.cli.experiments.fit_curve import FitCurveExperiment
from jaxslip.cli.experiments.fit_dynamics import FitDynamicsExperiment
from jaxslip.cli.experiments.fit_tir import FitTirExperiment
from jaxslip.cli.experiments.robot import RobotExperiment
from jaxslip.cli.experiments.single_wheel import SingleWheelExperiment
from jaxslip.cli.experiments.sonar_course import SonarCourseExperiment
from jaxslip.cli.experiments.sonar_rates import SonarRatesExperiment
from jaxslip.cli.experiments.tuning import TuneGainsExperiment

__all__ = [
    "DesignExperiment",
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
