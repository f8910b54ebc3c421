"""Slip definitions, differentiable at standstill.

Three definitions are implemented:

* :func:`wheel_slip` – the symmetric wheel slip of Balakrishna & Ghosal, eq. (1);
* :func:`longitudinal_slip` – the loader paper's ``S = 1 - V / (r thetadot)``, eq. (16);
* :func:`lateral_slip` – the loader paper's ``S_z = (1 - S_x) tan(alpha)``, eq. (19).

**Regularisation.** All three divide by a speed that vanishes at standstill. The
denominator ``d`` is replaced by ``sqrt(d**2 + eps**2)`` (``eps`` in rad/s, the
*slip regularisation*, default ``0.01 rad/s``). This changes the slip by a relative
``O((eps/d)**2)`` once the wheel moves (below 1e-4 relative for ``|d| > 1 rad/s``),
makes the slip exactly ``0`` at rest and keeps every gradient finite there (it is at
most ``1/eps`` per unit of speed).

What it does to a closed loop depends on how near the run comes to losing traction.
Measured on Table I (the max radial error of each case, ``eps = 0.01`` against ``0.001``;
Rodas5 at rtol 1e-9 and 1e-11 agree to two digits, Rodas4 gives the same 1.6e-3 m): with
the fitted unknowns of ``configs/wmr_table1.yaml`` the three figures move by 2.4e-9 m
(mu_peak 0.8), 2.4e-5 m (0.2) and 1.6e-6 m (0.08), all below 1e-4 m and second order in
``eps`` (going on to ``eps = 0.03`` moves them 8 times as far again). With the plain
defaults of ``configs/wmr_table1_defaults.yaml`` they move by 1.2e-8 m, 9.4e-6 m and
**1.6e-3 m**: that mu_peak 0.08 run leaves the circle (5.30 m), and there the change is
closer to first order in ``eps`` (4.6e-4 m already at ``eps = 0.003``). At the configs'
own tolerance (rtol 1e-6) the solver error of a figure (up to 5e-5 m) is larger than the
``eps`` effect on the fitted setup. ``tests/test_omni_robot.py`` checks these figures (the
fitted ones under ``-m slow``).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxslip._compiled import compiled
from jaxslip._numerics import smooth_abs

__all__ = ["DEFAULT_SLIP_EPS", "wheel_slip", "longitudinal_slip", "lateral_slip"]

DEFAULT_SLIP_EPS = 0.01
"""Default slip regularisation, rad/s (see the module docstring)."""


@compiled
def wheel_slip(
    omega_ground: ArrayLike, omega_wheel: ArrayLike, eps: ArrayLike = DEFAULT_SLIP_EPS
) -> Float[Array, ...]:
    """Symmetric wheel slip, eq. (1) of Balakrishna & Ghosal: ``lambda = (thetadot - w*) / y``.

    Arguments:
        omega_ground: ``w* = v / r``, the ground speed expressed as a wheel rate, rad/s.
        omega_wheel: ``thetadot``, the wheel's angular velocity, rad/s.
        eps: slip regularisation, rad/s (> 0).

    Returns:
        ``lambda``, dimensionless, in ``[-1, 1]``; any broadcast shape of the inputs.

    The paper defines ``y = max(w*, thetadot)`` for forward motion. This uses
    ``y = max(|w*|, |thetadot|, |thetadot - w*|)``, which equals the paper's ``y`` when
    ``w*`` and ``thetadot`` are positive, mirrors it for reverse motion, and gives
    ``lambda = +-1`` when the wheel turns against its direction of travel (``y`` is then
    ``|thetadot - w*|``), so ``-1 <= lambda <= 1`` in every quadrant. ``lambda = 1`` is
    spinning in place, ``-1`` a locked wheel. ``y`` is then regularised as
    ``sqrt(y**2 + eps**2)``. At ideal rolling (``thetadot = w*``) the kink of the max
    meets a zero numerator, so ``lambda`` is C1 there.
    """
    wg = jnp.asarray(omega_ground)
    ww = jnp.asarray(omega_wheel)
    diff = ww - wg
    y = jnp.maximum(jnp.maximum(jnp.abs(wg), jnp.abs(ww)), jnp.abs(diff))
    return diff / smooth_abs(y, eps)  # eq. (1)


@compiled
def longitudinal_slip(
    v_x: ArrayLike, omega: ArrayLike, radius: ArrayLike, eps: ArrayLike = DEFAULT_SLIP_EPS
) -> Float[Array, ...]:
    """Longitudinal slip of the loader paper, eq. (16): ``S = 1 - V_x / (r thetadot)``.

    Arguments:
        v_x: longitudinal speed of the wheel centre, m/s.
        omega: wheel angular velocity ``thetadot``, rad/s.
        radius: dynamic rolling radius ``r_D``, m.
        eps: slip regularisation, rad/s (applied to ``thetadot``).

    Returns:
        ``S``, dimensionless: ``0`` rolling, ``1`` spinning in place, negative when braking
        (unbounded below as the wheel locks, as eq. (16) is; use :func:`wheel_slip` for a
        bounded braking slip).

    Written as ``(r thetadot - V_x) / (r sqrt(thetadot**2 + eps**2))``, which is eq. (16)
    for ``thetadot >> eps``. For ``thetadot < 0`` (reverse) the denominator is ``|thetadot|``
    so that ``S`` keeps the sign of the slip velocity ``r thetadot - V_x``, i.e. of the
    traction force, and reverse driving mirrors forward driving.
    """
    v_x = jnp.asarray(v_x)
    omega = jnp.asarray(omega)
    r = jnp.asarray(radius)
    rolling = r * omega
    return (rolling - v_x) / (r * smooth_abs(omega, eps))  # eq. (16)


@compiled
def lateral_slip(
    v_z: ArrayLike, omega: ArrayLike, radius: ArrayLike, eps: ArrayLike = DEFAULT_SLIP_EPS
) -> Float[Array, ...]:
    """Lateral slip of the loader paper, eq. (19): ``S_z = (1 - S_x) tan(alpha)``.

    Arguments:
        v_z: lateral speed of the wheel centre in the wheel frame, m/s.
        omega: wheel angular velocity, rad/s.
        radius: dynamic rolling radius, m.
        eps: slip regularisation, rad/s.

    Returns:
        ``S_z``, dimensionless.

    With ``tan(alpha) = -V_z / V_x`` and ``1 - S_x = V_x / (r thetadot)`` from eq. (16),
    ``V_x`` cancels: ``S_z = -V_z / (r thetadot)``. The cancelled form is used, which removes
    the singularity of eq. (19) as printed at ``V_x = 0`` (a wheel sliding sideways from
    rest), with the same regularised denominator as :func:`longitudinal_slip`.
    """
    v_z = jnp.asarray(v_z)
    omega = jnp.asarray(omega)
    r = jnp.asarray(radius)
    return -v_z / (r * smooth_abs(omega, eps))  # eq. (19), V_x cancelled
