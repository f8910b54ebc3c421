"""Control: tracking laws (PID, model-based), reference paths, the closed loop of a law and
a robot, tracking metrics, the error dynamics of the model-based law, and closed-loop runs
as data (``runs``: a Dataset with units, the gains a run used, a comparison with a paper).
Imports :mod:`jaxslip.vehicles` and :mod:`jaxslip.tires`, never the simulation or
identification layers."""

from . import analysis, closed_loop, laws, metrics, references, runs
from .closed_loop import ClosedLoop

__all__ = ["ClosedLoop", "analysis", "closed_loop", "laws", "metrics", "references", "runs"]
