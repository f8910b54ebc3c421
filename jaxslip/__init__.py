"""jaxslip: differentiable simulation and identification of wheeled vehicles on slipping ground.

jaxslip computes in float64 inside its entry points without changing JAX's global
default (see :mod:`jaxslip._precision`).
"""

from jaxslip import control, identification, io, sensing, simulation, tires, vehicles
from jaxslip._precision import float64_mode
from jaxslip._registry import Registry, UnknownNameError
from jaxslip.control import ClosedLoop
from jaxslip.control.laws import CONTROLLERS, AbstractController, CartesianPID, ModelBased
from jaxslip.control.references import (
    REFERENCES,
    AbstractReference,
    Circle,
    FigureEight,
    SplinePath,
    StraightLine,
)
from jaxslip.identification.curves import CurveFit, IdentifiabilityWarning, fit_curve
from jaxslip.identification.diagnosis import Diagnosis, MeasuredRun, diagnose
from jaxslip.identification.dynamics import DynamicsFit, MultiStartFit, fit_dynamics, fit_multistart
from jaxslip.identification.tire_fit import TirFitResult, fit_tir
from jaxslip.identification.tuning import TrackingLoss, TuneResult, tune_gains
from jaxslip.simulation.integrate import (
    Solution,
    SolverConfig,
    simulate,
    simulate_batch,
    solver_names,
    stack_models,
)
from jaxslip.simulation.sweeps import Grid, MemberList, SweepResult, sweep
from jaxslip.tires.slip import lateral_slip, longitudinal_slip, wheel_slip
from jaxslip.tires.traction import (
    TRACTION_CURVES,
    AbstractTractionCurve,
    BiParametric,
    Burckhardt,
    Dugoff,
    MagicFormula,
    PiecewiseLinear,
    SmoothPiecewiseLinear,
)
from jaxslip.vehicles import (
    VEHICLE_MODELS,
    AbstractVehicleModel,
    AugmentedOmniRobot,
    AugmentedWheel,
    BackhoeLoader,
    IdealOmniRobot,
    IdealRollingWheel,
    OmniRobot,
    SingleWheel,
)
from jaxslip.vehicles.effects import EFFECTS, AbstractEffect
from jaxslip.vehicles.inputs import SIGNALS, AbstractSignal, Constant, Sampled, Step, Trapezoid

__version__ = "0.1.0"

__all__ = [
    "BackhoeLoader",
    "CurveFit",
    "IdentifiabilityWarning",
    "fit_curve",
    "fit_dynamics",
    "fit_multistart",
    "MultiStartFit",
    "DynamicsFit",
    "fit_tir",
    "TirFitResult",
    "tune_gains",
    "TuneResult",
    "TrackingLoss",
    "CONTROLLERS",
    "EFFECTS",
    "AbstractEffect",
    "AugmentedOmniRobot",
    "AugmentedWheel",
    "diagnose",
    "Diagnosis",
    "MeasuredRun",
    "tires",
    "vehicles",
    "simulation",
    "identification",
    "io",
    "sensing",
    "REFERENCES",
    "AbstractController",
    "AbstractReference",
    "CartesianPID",
    "Circle",
    "ClosedLoop",
    "FigureEight",
    "IdealOmniRobot",
    "ModelBased",
    "OmniRobot",
    "SplinePath",
    "StraightLine",
    "control",
    "AbstractSignal",
    "AbstractTractionCurve",
    "AbstractVehicleModel",
    "BiParametric",
    "Burckhardt",
    "Constant",
    "Dugoff",
    "IdealRollingWheel",
    "MagicFormula",
    "PiecewiseLinear",
    "Registry",
    "SIGNALS",
    "Sampled",
    "SingleWheel",
    "SmoothPiecewiseLinear",
    "Solution",
    "SolverConfig",
    "Step",
    "TRACTION_CURVES",
    "Trapezoid",
    "UnknownNameError",
    "VEHICLE_MODELS",
    "float64_mode",
    "lateral_slip",
    "longitudinal_slip",
    "simulate",
    "simulate_batch",
    "solver_names",
    "stack_models",
    "wheel_slip",
    "Grid",
    "MemberList",
    "SweepResult",
    "sweep",
]
