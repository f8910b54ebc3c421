"""The names of :mod:`jaxslip`, each imported on first use (see ``__init__.py``).

Type checkers and documentation tools read this file; at run time
:func:`lazy_loader.attach_stub` turns it into the package's lazy ``__getattr__``.
"""

from . import control, design, identification, io, plot, sensing, simulation, tires, vehicles
from ._cpu import use_cpu_cores
from ._precision import float64_mode
from ._registry import Registry, UnknownNameError
from .control import ClosedLoop
from .control.laws import CONTROLLERS, AbstractController, CartesianPID, ModelBased
from .control.references import (
    REFERENCES,
    AbstractReference,
    Circle,
    FigureEight,
    SplinePath,
    StraightLine,
)
from .identification.curves import CurveFit, IdentifiabilityWarning, fit_curve
from .identification.diagnosis import Diagnosis, MeasuredRun, diagnose
from .identification.dynamics import DynamicsFit, MultiStartFit, fit_dynamics, fit_multistart
from .identification.tire_fit import TirFitResult, fit_tir
from .identification.tuning import TrackingLoss, TuneResult, tune_gains
from .simulation.integrate import (
    Solution,
    SolverConfig,
    simulate,
    simulate_batch,
    solver_names,
    stack_models,
)
from .simulation.sweeps import Grid, MemberList, SweepResult, sweep
from .tires.slip import lateral_slip, longitudinal_slip, wheel_slip
from .tires.traction import (
    TRACTION_CURVES,
    AbstractTractionCurve,
    BiParametric,
    Burckhardt,
    Dugoff,
    MagicFormula,
    PiecewiseLinear,
    SmoothPiecewiseLinear,
)
from .vehicles import (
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
from .vehicles.effects import EFFECTS, AbstractEffect
from .vehicles.inputs import SIGNALS, AbstractSignal, Constant, Sampled, Step, Trapezoid

__version__: str

__all__ = [
    "AbstractController",
    "AbstractEffect",
    "AbstractReference",
    "AbstractSignal",
    "AbstractTractionCurve",
    "AbstractVehicleModel",
    "AugmentedOmniRobot",
    "AugmentedWheel",
    "BackhoeLoader",
    "BiParametric",
    "Burckhardt",
    "CartesianPID",
    "Circle",
    "ClosedLoop",
    "Constant",
    "control",
    "CONTROLLERS",
    "CurveFit",
    "design",
    "diagnose",
    "Diagnosis",
    "Dugoff",
    "DynamicsFit",
    "EFFECTS",
    "FigureEight",
    "fit_curve",
    "fit_dynamics",
    "fit_multistart",
    "fit_tir",
    "float64_mode",
    "Grid",
    "IdealOmniRobot",
    "IdealRollingWheel",
    "IdentifiabilityWarning",
    "identification",
    "io",
    "lateral_slip",
    "longitudinal_slip",
    "MagicFormula",
    "MeasuredRun",
    "MemberList",
    "ModelBased",
    "MultiStartFit",
    "OmniRobot",
    "PiecewiseLinear",
    "plot",
    "REFERENCES",
    "Registry",
    "Sampled",
    "sensing",
    "SIGNALS",
    "simulate",
    "simulate_batch",
    "simulation",
    "SingleWheel",
    "SmoothPiecewiseLinear",
    "Solution",
    "solver_names",
    "SolverConfig",
    "SplinePath",
    "stack_models",
    "Step",
    "StraightLine",
    "sweep",
    "SweepResult",
    "tires",
    "TirFitResult",
    "TrackingLoss",
    "TRACTION_CURVES",
    "Trapezoid",
    "tune_gains",
    "TuneResult",
    "UnknownNameError",
    "use_cpu_cores",
    "VEHICLE_MODELS",
    "vehicles",
    "wheel_slip",
]
