"""Vehicle models: each gives a diffrax vector field ``f(t, y, args)``."""

from .augmented import AugmentedOmniRobot, AugmentedWheel
from .base import VEHICLE_MODELS, AbstractVehicleModel
from .closed_loop import ClosedLoop
from .loader import BackhoeLoader
from .omni_robot import AbstractOmniPlant, IdealOmniRobot, OmniRobot, omni_jacobian
from .single_wheel import STANDARD_GRAVITY, IdealRollingWheel, SingleWheel

__all__ = [
    "AbstractOmniPlant",
    "AbstractVehicleModel",
    "AugmentedOmniRobot",
    "AugmentedWheel",
    "BackhoeLoader",
    "ClosedLoop",
    "IdealOmniRobot",
    "IdealRollingWheel",
    "OmniRobot",
    "STANDARD_GRAVITY",
    "SingleWheel",
    "VEHICLE_MODELS",
    "omni_jacobian",
]
