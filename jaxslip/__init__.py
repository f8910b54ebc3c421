"""jaxslip: differentiable simulation and identification of wheeled vehicles on slipping ground.

jaxslip computes in float64 inside its entry points without changing JAX's global
default (see :mod:`jaxslip._precision`).
"""

from . import (
    analysis,
    control,
    diagnose,
    effects,
    fitting,
    identify,
    inputs,
    loader_opt,
    metrics,
    models,
    references,
    roads,
    slip,
    solvers,
    synthetic,
    tir,
    tirfit,
    traction,
    tuning,
)
from ._precision import float64_mode
from ._registry import Registry, UnknownNameError
from .control import CONTROLLERS, AbstractController, CartesianPID, ModelBased
from .effects import EFFECTS, AbstractEffect
from .fitting import CurveFit, IdentifiabilityWarning, fit_curve
from .identify import DynamicsFit, MultiStartFit, fit_dynamics, fit_multistart
from .inputs import SIGNALS, AbstractSignal, Constant, Sampled, Step, Trapezoid
from .models import (
    VEHICLE_MODELS,
    AbstractVehicleModel,
    AugmentedOmniRobot,
    AugmentedWheel,
    BackhoeLoader,
    ClosedLoop,
    IdealOmniRobot,
    IdealRollingWheel,
    OmniRobot,
    SingleWheel,
)
from .references import REFERENCES, AbstractReference, Circle, FigureEight, SplinePath, StraightLine
from .simulation import Solution, SolverConfig, simulate, simulate_batch, solver_names, stack_models
from .slip import lateral_slip, longitudinal_slip, wheel_slip
from .sweeps import Grid, MemberList, SweepResult, sweep
from .tirfit import TirFitResult, fit_tir
from .traction import (
    TRACTION_CURVES,
    AbstractTractionCurve,
    BiParametric,
    Burckhardt,
    Dugoff,
    MagicFormula,
    PiecewiseLinear,
    SmoothPiecewiseLinear,
)
from .tuning import TrackingLoss, TuneResult, tune_gains

__version__ = "0.1.0"

__all__ = [
    "BackhoeLoader",
    "loader_opt",
    "roads",
    "CurveFit",
    "IdentifiabilityWarning",
    "fit_curve",
    "fit_dynamics",
    "fit_multistart",
    "MultiStartFit",
    "DynamicsFit",
    "identify",
    "fitting",
    "tir",
    "tirfit",
    "fit_tir",
    "TirFitResult",
    "tuning",
    "tune_gains",
    "TuneResult",
    "TrackingLoss",
    "CONTROLLERS",
    "EFFECTS",
    "AbstractEffect",
    "AugmentedOmniRobot",
    "AugmentedWheel",
    "effects",
    "diagnose",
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
    "analysis",
    "control",
    "metrics",
    "references",
    "solvers",
    "synthetic",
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
    "inputs",
    "lateral_slip",
    "longitudinal_slip",
    "models",
    "simulate",
    "simulate_batch",
    "slip",
    "solver_names",
    "stack_models",
    "traction",
    "wheel_slip",
    "Grid",
    "MemberList",
    "SweepResult",
    "sweep",
]
