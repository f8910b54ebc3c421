"""Vehicle models: each gives a diffrax vector field ``f(t, y, args)``.

The single wheel and the three-omni-wheel robot of Balakrishna & Ghosal, the unsprung
backhoe loader, their inputs (torque signals, road profiles), and the physical effects
(:mod:`jaxslip.vehicles.effects`) that augment them. Imports :mod:`jaxslip.tires` and the
private helpers only."""

from . import augmented, base, effects, inputs, loader, omni_robot, roads, single_wheel
from .augmented import AugmentedOmniRobot, AugmentedWheel
from .base import VEHICLE_MODELS, AbstractVehicleModel
from .loader import BackhoeLoader
from .omni_robot import AbstractOmniPlant, IdealOmniRobot, OmniRobot, omni_jacobian
from .single_wheel import STANDARD_GRAVITY, IdealRollingWheel, SingleWheel

__all__ = [
    "augmented",
    "base",
    "effects",
    "inputs",
    "loader",
    "omni_robot",
    "roads",
    "single_wheel",
    "AbstractOmniPlant",
    "AbstractVehicleModel",
    "AugmentedOmniRobot",
    "AugmentedWheel",
    "BackhoeLoader",
    "IdealOmniRobot",
    "IdealRollingWheel",
    "OmniRobot",
    "STANDARD_GRAVITY",
    "SingleWheel",
    "VEHICLE_MODELS",
    "omni_jacobian",
]
