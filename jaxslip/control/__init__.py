"""Control: tracking laws (PID, model-based), reference paths, the closed loop of a law and
a robot, and tracking metrics. Imports :mod:`jaxslip.vehicles` and :mod:`jaxslip.tires`,
never the simulation or identification layers."""

from . import analysis, closed_loop, laws, metrics, references
from .closed_loop import ClosedLoop

__all__ = ["ClosedLoop", "analysis", "closed_loop", "laws", "metrics", "references"]
