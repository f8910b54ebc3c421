"""Designing the run that settles a question, by gradient through the simulator.

When two models explain the runs a user has equally well (a diagnosis's ambiguity set:
"Coulomb friction, or rolling resistance as a wheel moment"), or a parameter is pinned
only loosely, :func:`design_input` finds the input profile of a new run, within the
limits of the test rig, that

* **separates** the candidate models (``criterion="discriminate"``): it maximises the
  smallest, over ordered pairs of candidates ``(a, b)``, chi-square that ``b`` leaves on
  ``a``'s predicted channels after ``b``'s free parameters are refitted to them (to first
  order: the residual's part that ``b``'s sensitivities cannot absorb, so an effect that
  can mimic another is not counted as separated); or
* **pins parameters** (``criterion="d_optimal"`` or ``"e_optimal"``): it maximises the
  log-determinant or the smallest eigenvalue of the Fisher information of the named
  parameters (relative: each sensitivity scaled by the parameter's value).

The candidates may come from a diagnosis (:func:`candidates_from_diagnosis`: an ambiguous
finding's named effect and its alternatives, each at its fitted size). The input is a
piecewise-linear torque through equally spaced knots
(:class:`InputLimits`), from zero at the start; every iterate is mapped into the limits
(amplitude and rate, by a sequential clip that keeps each knot within reach of the last),
so the result respects them by construction, and the checks are reported
(:attr:`DesignResult.limits_ok`). The criterion and its gradient come from forward-mode
sensitivities through the stiff solves (exact derivatives of the discrete solve), for
several starts at once (vmapped); optax's Adam takes the steps. The separation found is
checked by a nonlinear refit of each candidate to the others' predicted data
(:func:`check_separation`).

It may import every layer of the library below the CLI except :mod:`jaxslip.io` and
:mod:`jaxslip.plot`; the ``design`` kind of the CLI calls it.
"""

from jaxslip.design.candidates import (
    candidate_from_effect,
    candidates_from_diagnosis,
    candidates_from_findings,
    with_inputs,
)
from jaxslip.design.criteria import (
    INSEPARABLE_CHI2,
    Candidate,
    check_design,
    discrimination,
    fisher_information,
    predict,
)
from jaxslip.design.inputs import (
    InputLimits,
    chirp_input,
    knot_input,
    project_knots,
    steps_input,
)
from jaxslip.design.runs import (
    METRIC_DEFINITIONS,
    DesignResult,
    check_separation,
    design_input,
    fisher_from_fit,
    fisher_from_record,
)

__all__ = [
    "INSEPARABLE_CHI2",
    "METRIC_DEFINITIONS",
    "Candidate",
    "candidate_from_effect",
    "candidates_from_diagnosis",
    "candidates_from_findings",
    "check_design",
    "DesignResult",
    "InputLimits",
    "check_separation",
    "chirp_input",
    "design_input",
    "discrimination",
    "fisher_from_fit",
    "fisher_from_record",
    "fisher_information",
    "knot_input",
    "predict",
    "project_knots",
    "steps_input",
    "with_inputs",
]
