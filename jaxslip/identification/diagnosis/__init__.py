"""Which physical effect is the model missing? The discrepancy workflow.

:func:`diagnose` takes measured runs of one vehicle (some for training, some held out),
calibrates the baseline model's free parameters on the training runs, and then looks for
the physics it misses:

1. **Where the disagreement lives** (:func:`residual_windows`): the normalised residuals
   ``(model - data) / sigma`` per channel, the time windows where their moving mean square
   exceeds the noise, and the conditions (speed, slip, acceleration, torque, load,
   direction of motion) that go with them.
2. **Which named effect explains it**: every candidate effect of :mod:`jaxslip.vehicles.effects`
   is added to the current model and fitted together with the baseline's parameters,
   through the ODE (:func:`jaxslip.identification.dynamics.fit_nested`). All candidates live in one
   *superset* model that carries every effect, each held where it is absent (its
   ``neutral`` value; torque saturation and limit at ``1e3`` times the largest command,
   actuator lag at ``T = 0``, which is exactly no lag), so the candidate fits are sub-models
   of one model and run one after another through one compiled program (the calibration's
   and the refits' as well; the step budget is traced). A score test at the current model
   (one forward-mode Jacobian w.r.t. every effect parameter) picks the most promising
   ``prescreen`` candidates for the full fit; a candidate that starts away from absent (a
   saturation, a limit, a lag) joins them if the Gauss-Newton optimum predicted from its
   start ranks among them. They are ranked by the Bayesian information
   criterion of the normalised residuals on the training runs::

       chi2 = sum_i ((h_i - d_i) / sigma_i)^2,     BIC = chi2 + k ln(n)

   and the best is added when it lowers the BIC by more than :data:`BIC_EVIDENCE` (strong
   evidence). A round's fits only rank, so they converge loosely (:data:`SCREENING_TOL`,
   :data:`SCREENING_STALL`: chi-squares within 1e-3 of converged fits, measured); the best
   is then refitted alone with a larger budget (:data:`DECIDE_STALL`), and an effect added
   earlier that the new one makes unnecessary is dropped (backward elimination). A refit
   is refused, and the next contender refitted, if it makes the held-out gap worse or
   if its fitted size is not physical (a parameter outside the effect's ``plausible``
   range by more than three standard errors: a friction that drives the wheel, a drag
   that pushes); implausible fits are no one's alternatives either. This
   repeats (greedy forward selection: two hidden effects are found one after the other)
   until the residuals are at the noise floor, which is tested by the chi-square statistic
   (``z = (chi2 - dof) / sqrt(2 dof) < 3``) and by the residuals' whiteness (Ljung-Box on
   the first :data:`WHITENESS_LAGS` lags per channel and run, Bonferroni-corrected at
   0.1 %). The final model must also beat the baseline on the held-out runs. With two or
   more effects named, each is then swapped for the best other candidates of its round
   with the rest kept: those that predict the runs alike are its alternatives, one that
   fits much better replaces it (a round judges its candidates while a later effect is
   still missing). The final model is refitted to convergence (:data:`REFIT_STALL`).
3. **When no named effect does**: the residual dynamics are regressed on a library of
   candidate terms (:class:`~jaxslip.vehicles.effects.DiscoveredTerms`: polynomial and smooth-sign
   terms of the speeds and torques, forces on the body and torques on the wheels) by
   sparse least squares *through the ODE* (SINDy-style, without differentiating noisy
   data; terms eliminated one at a time, least significant first, until every term left
   is significant at 3 standard errors, on the fit's linearisation and then through the
   ODE), and the discovered terms are reported in closed form as an *unnamed* effect
   instead of forcing a wrong name.
4. **Identifiability**: the candidates' sensitivities (Jacobian columns of their own
   parameter, the baseline's projected out) are correlated: two effects that look alike
   in these runs (|correlation| > :data:`ALIKE`) cannot be told apart, and the report says
   which run would excite them differently (each effect's ``excitation``).

The gap is the held-out RMS of the normalised residuals per channel (1 at the noise
floor); with no held-out run it is computed on the training runs (and says so).

In Python, a :class:`Diagnosis` gives its plain-number record (:meth:`Diagnosis.to_dict`:
``summary.json``'s entries; :meth:`Screening.to_dict`: a line of ``rounds.jsonl``), its
report (:func:`report`: ``report.md``) and its runs' data beside the baseline's and the
final model's predictions (:meth:`Diagnosis.to_xarray`), as the CLI writes them.

The package imports the layers below identification (simulation, vehicles) and
:mod:`jaxslip.identification.dynamics`, no other identification module, never the CLI.
Its private submodules, bottom up: ``_statistics`` (the criteria: BIC evidence, the
noise-floor and whiteness tests), ``_candidates`` (the effect library as candidates),
``_results`` (runs and results), ``_superset`` (the superset model and its fit programs'
slots), ``_fits`` (the calibration, candidate fits, refits, their records and gaps),
``_screening`` (a round: score test, finalists, ranking), ``_decisions`` (a round's
contenders: vetoes, restarts, pairs, pruning, alternatives, swaps), ``_windows``
(residual windows, conditions, trajectories), ``_verdict``, ``_sparse`` (unnamed
effects), ``_local`` (local changes), ``_checkpoint``, ``_driver`` (:func:`diagnose`) and
``_report``.
"""

from jaxslip.identification.diagnosis._candidates import candidate_effects, candidate_label
from jaxslip.identification.diagnosis._checkpoint import diagnosis_fingerprint
from jaxslip.identification.diagnosis._decisions import (
    EQUIVALENT_CHI2,
    MAX_CONTENDERS,
    MAX_PAIRS,
    MAX_SWAPS,
)
from jaxslip.identification.diagnosis._driver import diagnose
from jaxslip.identification.diagnosis._fits import (
    DECIDE_STALL,
    POLISH_CHUNK,
    PUSHED_AWAY,
    REFIT_STALL,
    SCREENING_STALL,
    SCREENING_TOL,
)
from jaxslip.identification.diagnosis._local import LOCAL_SCREEN_STEPS, fit_local_change
from jaxslip.identification.diagnosis._report import report
from jaxslip.identification.diagnosis._results import (
    OK_STATUSES,
    CandidateFit,
    Diagnosis,
    LocalChange,
    MeasuredRun,
    Screening,
    channel_units,
)
from jaxslip.identification.diagnosis._screening import screen_effects
from jaxslip.identification.diagnosis._sparse import (
    SPARSE_CANCEL,
    SPARSE_REFITS,
    SPARSE_SINGLES,
    SPARSE_T,
)
from jaxslip.identification.diagnosis._statistics import (
    ALIKE,
    BIC_EVIDENCE,
    NOISE_FLOOR_Z,
    WHITENESS_ALPHA,
    WHITENESS_LAGS,
)
from jaxslip.identification.diagnosis._superset import DEFAULT_CONFIG
from jaxslip.identification.diagnosis._windows import (
    CONDITION_UNITS,
    conditions_along,
    residual_windows,
)

__all__ = [
    "diagnose",
    "screen_effects",
    "fit_local_change",
    "residual_windows",
    "conditions_along",
    "candidate_effects",
    "candidate_label",
    "channel_units",
    "diagnosis_fingerprint",
    "report",
    "Diagnosis",
    "MeasuredRun",
    "CandidateFit",
    "Screening",
    "LocalChange",
    "OK_STATUSES",
    "DEFAULT_CONFIG",
    "BIC_EVIDENCE",
    "NOISE_FLOOR_Z",
    "WHITENESS_LAGS",
    "WHITENESS_ALPHA",
    "ALIKE",
    "EQUIVALENT_CHI2",
    "SCREENING_TOL",
    "SCREENING_STALL",
    "REFIT_STALL",
    "DECIDE_STALL",
    "POLISH_CHUNK",
    "PUSHED_AWAY",
    "MAX_CONTENDERS",
    "MAX_PAIRS",
    "MAX_SWAPS",
    "SPARSE_T",
    "SPARSE_SINGLES",
    "SPARSE_REFITS",
    "SPARSE_CANCEL",
    "CONDITION_UNITS",
    "LOCAL_SCREEN_STEPS",
]
