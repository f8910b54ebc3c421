"""Pacejka ``.tir`` property files and the Magic Formula 5.2 / PAC2002 steady-state forces.

Two parts:

* :func:`read_tir` parses a ``.tir`` file (TNO / ADAMS "Tiem Orbit" format) into a
  :class:`TirFile`: its ``[SECTION]``\\ s of ``KEY = value $comment`` lines, its numeric
  tables (``[SHAPE]``, ``[DEFLECTION_LOAD_CURVE]``, ...), its units and valid ranges.
* :class:`MagicFormula52` evaluates the steady-state Magic Formula forces of such a file in
  JAX: pure longitudinal ``Fx0``, pure lateral ``Fy0`` and the combined-slip ``Fx``, ``Fy``.
  Its coefficients are array leaves, so it can be ``jit``-ed, ``vmap``-ped, differentiated
  and fitted like every other jaxslip model.

Equations
---------
Pacejka, *Tire and Vehicle Dynamics*, 2nd ed. (2006), Sec. 4.3.2, in the MF 5.2 / PAC2002
form that the files' coefficients belong to (``PHY3``, ``PVY3``/``PVY4`` camber terms,
``PKY1``-``PKY3`` cornering stiffness; no MF 6.x camber stiffness ``PKY4``-``PKY7``):

* normalised load (4.E1)-(4.E2): ``Fz0' = FNOMIN LFZO``, ``dfz = (Fz - Fz0') / Fz0'``;
* slip angle and camber (4.E3)-(4.E4): ``alpha* = tan(alpha)``, ``gamma* = sin(gamma)``
  (forward rolling, ``sgn(Vcx) = 1``); ``exact_angles=False`` uses ``alpha`` and ``gamma``
  themselves, as some PAC2002 codes do (the two differ by 1.3 % at 0.2 rad);
* pure longitudinal slip (4.E9)-(4.E18), pure lateral slip (4.E19)-(4.E28),
  combined longitudinal (4.E50)-(4.E57) and combined lateral (4.E58)-(4.E67);
  each method's docstring lists the equations it evaluates.

Left out: turn slip (all ``zeta_i = 1``), inflation-pressure terms (``PPX*``, ``PPY*``; not
in MF 5.2), speed-dependent friction (``LMUV``; ``lambda*_mu = lambda_mu``), the MF 6.x
friction "digressive" scaling ``lambda'_mu`` (MF 5.2 uses ``lambda_mu`` in ``SVx``,
``SVy``), moments, relaxation and the ADAMS friction-ellipse option ``FE_METHOD``.

Sign conventions
----------------
The files state the TYDEX/ISO W-axis system (``x`` forward in the wheel plane, ``y`` to the
left, ``z`` up). The equations are evaluated literally with the file's coefficients: ``Fz``
is the (positive) vertical load, ``kappa = -Vsx / |Vx|`` is positive when driving and
negative when braking, ``alpha`` is the ISO slip angle (positive with the contact point
moving to the left), so that with these files (``PKY1 < 0``) a positive slip angle gives a
negative ``Fy``, and ``gamma`` is the ISO inclination angle. Nothing is mirrored
(``TYRESIDE`` is not used).

Valid ranges
------------
Every file gives the ranges its coefficients were fitted on: ``[KPUMIN, KPUMAX]`` for
``kappa``, ``[ALPMIN, ALPMAX]`` for ``alpha``, ``[CAMMIN, CAMMAX]`` for ``gamma`` and
``[FZMIN, FZMAX]`` for ``Fz``. As MF-Tyre does, :class:`MagicFormula52` clips its inputs to
them by default (``clip_to_range=True``), so outside a range the force stays at its value on
the bound and its derivative with respect to that input is zero; on the bound itself the
derivative is the one from inside. For the Goodyear truck-tyre files shipped in
``jaxslip/data/tir`` the slip range is ``[-0.8, 0]``: braking only, so with clipping any
driving slip gives ``Fx0(0)``. :meth:`MagicFormula52.in_range` and
:meth:`MagicFormula52.check_range` report inputs outside the ranges.

The load is the exception below ``FZMIN``: a lifting wheel must lose its force (in the
published equations the peak factor ``D = mu Fz`` vanishes with the load), so the forces are
*not* held at their ``FZMIN`` value there but evaluated at ``FZMIN`` and scaled linearly,
``F(Fz) = (Fz / FZMIN) F(FZMIN)`` for ``0 < Fz < FZMIN``, as the TU Eindhoven MF 5.2 code
``MF5ss_eval`` (I. Besselink) does ("if Fz is below Fzmin, use Fzmin and scale MF results").
The ratios ``F / Fz`` (friction, slip stiffness per load, curve shape) keep their ``FZMIN``
values, and the peak slip stays put. The alternative, the equations at the actual load, is
well defined down to ``Fz = 0`` but extrapolates the load polynomials beyond the data they
were fitted on: with the shipped 60 psi file ``E_x = PEX1 + PEX2 dfz + PEX3 dfz^2`` goes from
-2.41 at ``FZMIN`` to +0.91 at ``Fz -> 0`` (70 psi: to 2.57, cut at 1) and the braking peak
slides from -0.21 to the range bound -0.8. The scaled force is continuous, linear in ``Fz``
on ``[0, FZMIN]`` and exactly zero at ``Fz = 0``; its derivative with respect to ``Fz`` is
``F(FZMIN) / FZMIN`` below ``FZMIN`` and the one from inside on ``FZMIN`` itself (a kink
there, as at ``FZMAX``, where the load is clipped). A load ``Fz <= 0`` (wheel off the ground)
always gives zero forces, with finite (zero) gradients, also with ``clip_to_range=False``,
which evaluates the equations at the actual load everywhere.

The package imports nothing of jaxslip but its private helpers. Its private submodules:
``_reader`` (the files) and ``_mf52`` (the forces, built on the reader's :class:`TirFile`).
"""

from jaxslip.tires.tir._mf52 import MagicFormula52
from jaxslip.tires.tir._reader import (
    BUILTIN_TIR_FILES,
    TirFile,
    TirFormatError,
    builtin_tir,
    parse_tir,
    read_tir,
)

__all__ = [
    "TirFormatError",
    "TirFile",
    "read_tir",
    "parse_tir",
    "builtin_tir",
    "BUILTIN_TIR_FILES",
    "MagicFormula52",
]
