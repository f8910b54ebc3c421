"""The Magic Formula 5.2 / PAC2002 steady-state forces of a ``.tir`` file,
:class:`MagicFormula52` (equations, conventions and ranges: :mod:`jaxslip.tires.tir`)."""

from __future__ import annotations

import os
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxslip._compiled import compiled
from jaxslip._fields import ScalarLike, check_positive, concrete_value, param
from jaxslip._numerics import safe_div
from jaxslip._precision import float64_entry
from jaxslip.tires.tir._reader import (
    _RANGE_KEYS,
    BUILTIN_TIR_FILES,
    TirFile,
    TirFormatError,
    builtin_tir,
    read_tir,
)

# --------------------------------------------------------------------------------------
# Magic Formula 5.2 / PAC2002
# --------------------------------------------------------------------------------------

# Coefficients that must be in the file (pure-slip forces, nominal load, ranges).
_REQUIRED: tuple[str, ...] = (
    "FNOMIN",
    "KPUMIN", "KPUMAX", "ALPMIN", "ALPMAX", "CAMMIN", "CAMMAX", "FZMIN", "FZMAX",
    "PCX1", "PDX1", "PDX2", "PEX1", "PEX2", "PEX3", "PEX4", "PKX1", "PKX2", "PKX3",
    "PHX1", "PHX2", "PVX1", "PVX2",
    "PCY1", "PDY1", "PDY2", "PDY3", "PEY1", "PEY2", "PEY3", "PEY4", "PKY1", "PKY2", "PKY3",
    "PHY1", "PHY2", "PHY3", "PVY1", "PVY2", "PVY3", "PVY4",
)  # fmt: skip
# Optional coefficients and their MF-Tyre defaults: scale factors 1, the rest 0. A missing
# combined-slip set gives G = 1 (no combined-slip reduction).
_SCALES: tuple[str, ...] = (
    "LFZO", "LCX", "LMUX", "LEX", "LKX", "LHX", "LVX", "LGAX",
    "LCY", "LMUY", "LEY", "LKY", "LHY", "LVY", "LGAY", "LXAL", "LYKA", "LVYKA",
)  # fmt: skip
_OPTIONAL_ZERO: tuple[str, ...] = (
    "PDX3",
    "RBX1", "RBX2", "RBX3", "RCX1", "REX1", "REX2", "RHX1",
    "RBY1", "RBY2", "RBY3", "RBY4", "RCY1", "REY1", "REY2", "RHY1", "RHY2",
    "RVY1", "RVY2", "RVY3", "RVY4", "RVY5", "RVY6",
)  # fmt: skip
_SI_UNITS = {
    "LENGTH": ("meter", "metre", "m"),
    "FORCE": ("newton", "n"),
    "ANGLE": ("radian", "radians", "rad"),
}
# N; the "epsilon" of MF codes in B = K / (C D + eps): keeps B finite at zero load. At the
# smallest valid load of the shipped files eps / (C D) ~ 1e-10, far below fitting accuracy.
_EPS = 1e-6
_PEAK_GRID = 2001


def _clip(x, lo, hi):
    # Clip whose derivative on a bound is the one from inside (jnp.clip halves it there).
    return jnp.where(x > hi, hi, jnp.where(x < lo, lo, x))


def _mf_arg(B, C, E, x):
    """``C arctan(B x - E (B x - arctan(B x)))``: the Magic Formula's inner angle."""
    bx = B * x
    return C * jnp.arctan(bx - E * (bx - jnp.arctan(bx)))


def _div_eps(num, den):
    """``num / (den + eps sgn(den))``: the MF ``K / (C D + eps)``, safe for either sign of D."""
    return num / (den + jnp.where(den < 0, -_EPS, _EPS))


class MagicFormula52(eqx.Module):
    """Steady-state Magic Formula 5.2 / PAC2002 tyre forces (see :mod:`jaxslip.tires.tir`).

    Build it with :meth:`from_tir`. Fields carry the ``.tir`` names; all are array leaves
    (float64), so a model can be differentiated with respect to its coefficients,
    ``vmap``-ped over stacked coefficients or fitted.

    Fields:
        FNOMIN: nominal load ``Fz0``, N (> 0).
        KPUMIN, KPUMAX: valid longitudinal slip range, dimensionless.
        ALPMIN, ALPMAX: valid slip-angle range, rad.
        CAMMIN, CAMMAX: valid inclination (camber) range, rad.
        FZMIN, FZMAX: valid load range, N.
        PCX1 ... PVX2, PDX3: pure longitudinal coefficients (dimensionless; ``PKX1`` per
            unit slip), eq. (4.E9)-(4.E18).
        PCY1 ... PVY4: pure lateral coefficients (``PHY3`` and ``PVY3``, ``PVY4`` per rad,
            ``PDY3``, ``PKY3`` per rad^2 and per rad), eq. (4.E19)-(4.E28) in MF 5.2 form.
        RBX1 ... RHX1: combined-slip longitudinal coefficients, eq. (4.E50)-(4.E57).
        RBY1 ... RVY6: combined-slip lateral coefficients, eq. (4.E58)-(4.E67).
        LFZO ... LVYKA: scale factors ``lambda``, dimensionless (1 when not in the file).
        clip_to_range: clip inputs to the valid ranges (default ``True``, as MF-Tyre);
            below ``FZMIN`` the forces are those at ``FZMIN`` scaled by ``Fz / FZMIN``, so
            they fall linearly to zero at ``Fz = 0`` (see :mod:`jaxslip.tires.tir`).
        exact_angles: use ``alpha* = tan(alpha)``, ``gamma* = sin(gamma)`` (4.E3)-(4.E4)
            (default) or the angles themselves.

    The methods run in float64 (see :mod:`jaxslip._precision`). To ``jax.jit`` them pass
    the model as an argument (``jax.jit(lambda m, k: m.fx0(k, fz))(model, k)``) or use
    ``eqx.filter_jit(model.fx0)``: a bound method holding NumPy leaves is not hashable.
    """

    FNOMIN: ScalarLike = param()
    KPUMIN: ScalarLike = param()
    KPUMAX: ScalarLike = param()
    ALPMIN: ScalarLike = param()
    ALPMAX: ScalarLike = param()
    CAMMIN: ScalarLike = param()
    CAMMAX: ScalarLike = param()
    FZMIN: ScalarLike = param()
    FZMAX: ScalarLike = param()
    # pure longitudinal
    PCX1: ScalarLike = param()
    PDX1: ScalarLike = param()
    PDX2: ScalarLike = param()
    PEX1: ScalarLike = param()
    PEX2: ScalarLike = param()
    PEX3: ScalarLike = param()
    PEX4: ScalarLike = param()
    PKX1: ScalarLike = param()
    PKX2: ScalarLike = param()
    PKX3: ScalarLike = param()
    PHX1: ScalarLike = param()
    PHX2: ScalarLike = param()
    PVX1: ScalarLike = param()
    PVX2: ScalarLike = param()
    # pure lateral
    PCY1: ScalarLike = param()
    PDY1: ScalarLike = param()
    PDY2: ScalarLike = param()
    PDY3: ScalarLike = param()
    PEY1: ScalarLike = param()
    PEY2: ScalarLike = param()
    PEY3: ScalarLike = param()
    PEY4: ScalarLike = param()
    PKY1: ScalarLike = param()
    PKY2: ScalarLike = param()
    PKY3: ScalarLike = param()
    PHY1: ScalarLike = param()
    PHY2: ScalarLike = param()
    PHY3: ScalarLike = param()
    PVY1: ScalarLike = param()
    PVY2: ScalarLike = param()
    PVY3: ScalarLike = param()
    PVY4: ScalarLike = param()
    # optional: camber in Fx friction, combined slip
    PDX3: ScalarLike = param(0.0)
    RBX1: ScalarLike = param(0.0)
    RBX2: ScalarLike = param(0.0)
    RBX3: ScalarLike = param(0.0)
    RCX1: ScalarLike = param(0.0)
    REX1: ScalarLike = param(0.0)
    REX2: ScalarLike = param(0.0)
    RHX1: ScalarLike = param(0.0)
    RBY1: ScalarLike = param(0.0)
    RBY2: ScalarLike = param(0.0)
    RBY3: ScalarLike = param(0.0)
    RBY4: ScalarLike = param(0.0)
    RCY1: ScalarLike = param(0.0)
    REY1: ScalarLike = param(0.0)
    REY2: ScalarLike = param(0.0)
    RHY1: ScalarLike = param(0.0)
    RHY2: ScalarLike = param(0.0)
    RVY1: ScalarLike = param(0.0)
    RVY2: ScalarLike = param(0.0)
    RVY3: ScalarLike = param(0.0)
    RVY4: ScalarLike = param(0.0)
    RVY5: ScalarLike = param(0.0)
    RVY6: ScalarLike = param(0.0)
    # scale factors
    LFZO: ScalarLike = param(1.0)
    LCX: ScalarLike = param(1.0)
    LMUX: ScalarLike = param(1.0)
    LEX: ScalarLike = param(1.0)
    LKX: ScalarLike = param(1.0)
    LHX: ScalarLike = param(1.0)
    LVX: ScalarLike = param(1.0)
    LGAX: ScalarLike = param(1.0)
    LCY: ScalarLike = param(1.0)
    LMUY: ScalarLike = param(1.0)
    LEY: ScalarLike = param(1.0)
    LKY: ScalarLike = param(1.0)
    LHY: ScalarLike = param(1.0)
    LVY: ScalarLike = param(1.0)
    LGAY: ScalarLike = param(1.0)
    LXAL: ScalarLike = param(1.0)
    LYKA: ScalarLike = param(1.0)
    LVYKA: ScalarLike = param(1.0)
    clip_to_range: bool = eqx.field(static=True, default=True)
    exact_angles: bool = eqx.field(static=True, default=True)

    def __check_init__(self):
        name = type(self).__name__
        check_positive(name, FNOMIN=self.FNOMIN, LFZO=self.LFZO)
        for lo_name, hi_name in _RANGE_KEYS.values():
            lo, hi = concrete_value(getattr(self, lo_name)), concrete_value(getattr(self, hi_name))
            if lo is None or hi is None or lo.dtype == object or hi.dtype == object:
                continue
            if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo <= hi)):
                raise ValueError(
                    f"{name}.{lo_name} must be finite and <= {name}.{hi_name}, "
                    f"got {lo.tolist()} and {hi.tolist()}"
                )

    # ---------------------------------------------------------------- construction

    @classmethod
    def from_tir(
        cls,
        source: str | os.PathLike[str] | TirFile,
        *,
        clip_to_range: bool = True,
        exact_angles: bool = True,
    ) -> MagicFormula52:
        """The model of a ``.tir`` file (a path, a :class:`TirFile`, or a built-in name).

        Requires SI units in ``[UNITS]`` (meter, newton, radian) and an MF 5.x / PAC2002
        file; raises :class:`TirFormatError` naming the first missing required coefficient
        (pure-slip ``P*`` coefficients, ``FNOMIN`` and the eight range limits). Missing
        optional coefficients take MF-Tyre's defaults: scale factors 1, ``PDX3`` and the
        combined-slip ``R*`` coefficients 0.
        """
        if isinstance(source, TirFile):
            tir = source
        else:
            s = os.fspath(source)
            stem = s[:-4] if s.endswith(".tir") else s
            if stem in BUILTIN_TIR_FILES and not os.path.exists(s):
                s = builtin_tir(stem)
            tir = read_tir(s)
        where = tir._where()
        for quantity, allowed in _SI_UNITS.items():
            unit = tir.units.get(quantity)
            if unit is not None and unit not in allowed:
                raise TirFormatError(
                    f"{where}: [UNITS] {quantity} = {unit!r} is not supported; "
                    f"only SI ({allowed[0]}) files are"
                )
        fmt = (tir.file_format or "").upper()
        fittyp = tir.get("FITTYP")
        if fmt.startswith(("MF_6", "MF6")) or (isinstance(fittyp, int | float) and fittyp >= 61):
            raise TirFormatError(
                f"{where}: PROPERTY_FILE_FORMAT {tir.file_format!r} (FITTYP {fittyp}) is MF 6.x; "
                "MagicFormula52 evaluates MF 5.x / PAC2002 files only"
            )
        kwargs: dict[str, Any] = {k: tir.number(k) for k in _REQUIRED}
        for k in _SCALES:
            kwargs[k] = tir.number(k) if k in tir else 1.0
        for k in _OPTIONAL_ZERO:
            kwargs[k] = tir.number(k) if k in tir else 0.0
        return cls(**kwargs, clip_to_range=clip_to_range, exact_angles=exact_angles)

    # ---------------------------------------------------------------- ranges

    @property
    def ranges(self) -> dict[str, tuple[Array, Array]]:
        """``{"kappa": (KPUMIN, KPUMAX), "alpha": (...), "gamma": (...), "fz": (...)}``."""
        return {
            name: (jnp.asarray(getattr(self, lo)), jnp.asarray(getattr(self, hi)))
            for name, (lo, hi) in _RANGE_KEYS.items()
        }

    @float64_entry
    def in_range(
        self,
        *,
        kappa: ArrayLike | None = None,
        alpha: ArrayLike | None = None,
        gamma: ArrayLike | None = None,
        fz: ArrayLike | None = None,
    ) -> dict[str, Array]:
        """Elementwise ``lo <= x <= hi`` for each input given, keyed by input name.

        Works under ``jit``; the bounds are the file's ranges (inclusive).
        """
        given = {"kappa": kappa, "alpha": alpha, "gamma": gamma, "fz": fz}
        out = {}
        for name, x in given.items():
            if x is None:
                continue
            lo, hi = self.ranges[name]
            x = jnp.asarray(x)
            out[name] = (x >= lo) & (x <= hi)
        return out

    def check_range(
        self,
        *,
        kappa: ArrayLike | None = None,
        alpha: ArrayLike | None = None,
        gamma: ArrayLike | None = None,
        fz: ArrayLike | None = None,
    ) -> None:
        """Raise ``ValueError`` naming each (concrete) input that leaves its valid range."""
        inside = self.in_range(kappa=kappa, alpha=alpha, gamma=gamma, fz=fz)
        bad = []
        given = {"kappa": kappa, "alpha": alpha, "gamma": gamma, "fz": fz}
        for name, ok in inside.items():
            ok = np.asarray(ok)
            if not np.all(ok):
                lo, hi = (float(np.asarray(b)) for b in self.ranges[name])
                x = np.broadcast_to(np.asarray(given[name], dtype=np.float64), ok.shape)
                worst = x[~ok]
                bad.append(
                    f"{name} outside [{lo:g}, {hi:g}] at {int((~ok).sum())} point(s), "
                    f"e.g. {float(worst.flat[0]):g}"
                )
        if bad:
            raise ValueError(f"{type(self).__name__}: " + "; ".join(bad))

    # ---------------------------------------------------------------- internals

    def _inputs(self, kappa, alpha, fz, gamma):
        """Clipped inputs, ``alpha*``, ``gamma*``, ``dfz``, ``Fz0'`` and the load weight.

        The weight multiplies every force: ``0`` where ``Fz <= 0``, ``Fz / FZMIN`` where
        ``0 < Fz < FZMIN`` and ``clip_to_range`` (the forces are evaluated at ``FZMIN``), else
        ``1``. :meth:`_weighted` applies it.
        """
        kappa, alpha, fz, gamma = (jnp.asarray(x, dtype=float) for x in (kappa, alpha, fz, gamma))
        weight = jnp.where(fz > 0, 1.0, 0.0)
        if self.clip_to_range:
            kappa = _clip(kappa, self.KPUMIN, self.KPUMAX)
            alpha = _clip(alpha, self.ALPMIN, self.ALPMAX)
            gamma = _clip(gamma, self.CAMMIN, self.CAMMAX)
            fzmin = jnp.asarray(self.FZMIN, dtype=float)
            below = safe_div(jnp.maximum(fz, 0.0), fzmin)  # 0 at Fz <= 0, finite if FZMIN = 0
            weight = jnp.where(fz < fzmin, below, weight)
            fz = _clip(fz, self.FZMIN, self.FZMAX)
        if self.exact_angles:
            alpha_s, gamma_s = jnp.tan(alpha), jnp.sin(gamma)  # (4.E3), (4.E4)
        else:
            alpha_s, gamma_s = alpha, gamma
        fz0p = self.FNOMIN * self.LFZO  # (4.E1)
        dfz = (fz - fz0p) / fz0p  # (4.E2a)
        return kappa, alpha_s, fz, gamma_s, dfz, fz0p, weight

    @staticmethod
    def _weighted(weight, force):
        """``weight * force``, exactly ``+0.0`` where the wheel is off the ground."""
        return jnp.where(weight > 0, weight * force, 0.0)

    def _fx0(self, kappa, fz, gamma_s, dfz):
        """Pure longitudinal slip, (4.E9)-(4.E18), MF 5.2 camber form."""
        gamma_x = gamma_s * self.LGAX
        shx = (self.PHX1 + self.PHX2 * dfz) * self.LHX  # (4.E17)
        kappa_x = kappa + shx  # (4.E10)
        cx = self.PCX1 * self.LCX  # (4.E11)
        mu_x = (self.PDX1 + self.PDX2 * dfz) * (1.0 - self.PDX3 * gamma_x**2) * self.LMUX  # (4.E13)
        dx = mu_x * fz  # (4.E12)
        ex = (
            (self.PEX1 + self.PEX2 * dfz + self.PEX3 * dfz**2)
            * (1.0 - self.PEX4 * jnp.sign(kappa_x))
            * self.LEX
        )  # (4.E14)
        ex = jnp.minimum(ex, 1.0)
        kx = fz * (self.PKX1 + self.PKX2 * dfz) * jnp.exp(self.PKX3 * dfz) * self.LKX  # (4.E15)
        bx = _div_eps(kx, cx * dx)  # (4.E16)
        svx = fz * (self.PVX1 + self.PVX2 * dfz) * self.LVX * self.LMUX  # (4.E18)
        return dx * jnp.sin(_mf_arg(bx, cx, ex, kappa_x)) + svx  # (4.E9)

    def _fy0(self, alpha_s, fz, gamma_s, dfz, fz0p):
        """Pure lateral slip, (4.E19)-(4.E28), MF 5.2 camber form. Returns ``(Fy0, mu_y)``."""
        gamma_y = gamma_s * self.LGAY
        shy = (self.PHY1 + self.PHY2 * dfz) * self.LHY + self.PHY3 * gamma_y  # (4.E27), MF 5.2
        alpha_y = alpha_s + shy  # (4.E20)
        cy = self.PCY1 * self.LCY  # (4.E21)
        mu_y = (self.PDY1 + self.PDY2 * dfz) * (1.0 - self.PDY3 * gamma_y**2) * self.LMUY  # (4.E23)
        dy = mu_y * fz  # (4.E22)
        ey = (
            (self.PEY1 + self.PEY2 * dfz)
            * (1.0 - (self.PEY3 + self.PEY4 * gamma_y) * jnp.sign(alpha_y))
            * self.LEY
        )  # (4.E24), MF 5.2
        ey = jnp.minimum(ey, 1.0)
        ky = (
            self.PKY1
            * fz0p
            * jnp.sin(2.0 * jnp.arctan(fz / (self.PKY2 * fz0p)))
            * (1.0 - self.PKY3 * jnp.abs(gamma_y))
            * self.LKY
        )  # (4.E25), MF 5.2 (PKY4 = 2, PKY5 = 0)
        by = _div_eps(ky, cy * dy)  # (4.E26)
        svy = (
            fz
            * ((self.PVY1 + self.PVY2 * dfz) * self.LVY + (self.PVY3 + self.PVY4 * dfz) * gamma_y)
            * self.LMUY
        )  # (4.E28), MF 5.2
        return dy * jnp.sin(_mf_arg(by, cy, ey, alpha_y)) + svy, mu_y  # (4.E19)

    def _gxa(self, kappa, alpha_s, gamma_s, dfz):
        """Combined-slip weighting of ``Fx``, ``G_xa``, (4.E51)-(4.E57)."""
        shxa = self.RHX1  # (4.E57)
        alpha_S = alpha_s + shxa  # (4.E53)
        bxa = (self.RBX1 + self.RBX3 * gamma_s**2) * jnp.cos(jnp.arctan(self.RBX2 * kappa))
        bxa = bxa * self.LXAL  # (4.E54)
        cxa = self.RCX1  # (4.E55)
        exa = jnp.minimum(self.REX1 + self.REX2 * dfz, 1.0)  # (4.E56)
        g0 = jnp.cos(_mf_arg(bxa, cxa, exa, shxa))  # (4.E52)
        return jnp.cos(_mf_arg(bxa, cxa, exa, alpha_S)) / g0  # (4.E51)

    def _gyk_svyk(self, kappa, alpha_s, fz, gamma_s, dfz, mu_y):
        """Combined-slip weighting ``G_yk`` and ``kappa``-induced ``S_Vyk`` of ``Fy``."""
        dvyk = (
            mu_y
            * fz
            * (self.RVY1 + self.RVY2 * dfz + self.RVY3 * gamma_s)
            * jnp.cos(jnp.arctan(self.RVY4 * alpha_s))
        )  # (4.E67)
        svyk = dvyk * jnp.sin(self.RVY5 * jnp.arctan(self.RVY6 * kappa)) * self.LVYKA  # (4.E66)
        shyk = self.RHY1 + self.RHY2 * dfz  # (4.E65)
        kappa_S = kappa + shyk  # (4.E61)
        byk = (self.RBY1 + self.RBY4 * gamma_s**2) * jnp.cos(
            jnp.arctan(self.RBY2 * (alpha_s - self.RBY3))
        )
        byk = byk * self.LYKA  # (4.E62)
        cyk = self.RCY1  # (4.E63)
        eyk = jnp.minimum(self.REY1 + self.REY2 * dfz, 1.0)  # (4.E64)
        g0 = jnp.cos(_mf_arg(byk, cyk, eyk, shyk))  # (4.E60)
        return jnp.cos(_mf_arg(byk, cyk, eyk, kappa_S)) / g0, svyk  # (4.E59)

    # ---------------------------------------------------------------- public forces

    @float64_entry
    @compiled
    def fx0(self, kappa: ArrayLike, fz: ArrayLike, gamma: ArrayLike = 0.0) -> Float[Array, ...]:
        """Pure longitudinal force ``Fx0``, N, eq. (4.E9)-(4.E18).

        Args:
            kappa: longitudinal slip, dimensionless (< 0 braking).
            fz: vertical load, N.
            gamma: inclination angle, rad.

        Broadcasts its arguments. Below ``FZMIN`` (with ``clip_to_range``) the force at
        ``FZMIN`` scaled by ``fz / FZMIN``; zero where ``fz <= 0``.
        """
        k, _, f, g, dfz, _, w = self._inputs(kappa, 0.0, fz, gamma)
        return self._weighted(w, self._fx0(k, f, g, dfz))

    @float64_entry
    @compiled
    def fy0(self, alpha: ArrayLike, fz: ArrayLike, gamma: ArrayLike = 0.0) -> Float[Array, ...]:
        """Pure lateral force ``Fy0``, N, eq. (4.E19)-(4.E28) (MF 5.2 camber terms).

        Args:
            alpha: slip angle, rad (ISO: > 0 gives ``Fy < 0`` with these files).
            fz: vertical load, N.
            gamma: inclination angle, rad.

        Load rule as :meth:`fx0`: scaled by ``fz / FZMIN`` below ``FZMIN``, zero at ``fz <= 0``.
        """
        _, a, f, g, dfz, fz0p, w = self._inputs(0.0, alpha, fz, gamma)
        return self._weighted(w, self._fy0(a, f, g, dfz, fz0p)[0])

    @float64_entry
    @compiled
    def fx(
        self, kappa: ArrayLike, alpha: ArrayLike, fz: ArrayLike, gamma: ArrayLike = 0.0
    ) -> Float[Array, ...]:
        """Combined-slip longitudinal force ``Fx = G_xa Fx0``, N, eq. (4.E50)-(4.E57).

        ``G_xa = cos(C_xa atan(B_xa alpha_S - ...)) / G_xa0``. With ``RHX1 = 0`` (as in the
        shipped files) ``G_xa0 = 1``, ``G_xa = 1`` at ``alpha = 0`` and ``0 < G_xa <= 1`` for
        ``C_xa`` in ``[0, 1]`` (the cosine of an angle below ``C_xa pi / 2``), so a slip angle
        reduces ``|Fx|``. ``G_xa0`` vanishes only for coefficients far outside fitted values
        (``C_xa >= 1`` and a large ``B_xa RHX1``), so it is divided without a guard.
        """
        k, a, f, g, dfz, _, w = self._inputs(kappa, alpha, fz, gamma)
        return self._weighted(w, self._gxa(k, a, g, dfz) * self._fx0(k, f, g, dfz))  # (4.E50)

    @float64_entry
    @compiled
    def fy(
        self, kappa: ArrayLike, alpha: ArrayLike, fz: ArrayLike, gamma: ArrayLike = 0.0
    ) -> Float[Array, ...]:
        """Combined-slip lateral force ``Fy = G_yk Fy0 + S_Vyk``, N, eq. (4.E58)-(4.E67).

        With the shipped files all ``RBY*``, ``RCY1``, ``RHY*`` and ``RVY*`` are zero, so
        ``G_yk = 1``, ``S_Vyk = 0`` and ``Fy = Fy0``: their ``Fy`` is not reduced by slip.
        """
        k, a, f, g, dfz, fz0p, w = self._inputs(kappa, alpha, fz, gamma)
        fy0, mu_y = self._fy0(a, f, g, dfz, fz0p)
        gyk, svyk = self._gyk_svyk(k, a, f, g, dfz, mu_y)
        return self._weighted(w, gyk * fy0 + svyk)  # (4.E58)

    @float64_entry
    @compiled
    def forces(
        self, kappa: ArrayLike, alpha: ArrayLike, fz: ArrayLike, gamma: ArrayLike = 0.0
    ) -> tuple[Float[Array, ...], Float[Array, ...]]:
        """``(fx(...), fy(...))`` in one call, N."""
        return self.fx(kappa, alpha, fz, gamma), self.fy(kappa, alpha, fz, gamma)

    @float64_entry
    @compiled
    def mu_x(self, kappa: ArrayLike, fz: ArrayLike, gamma: ArrayLike = 0.0) -> Float[Array, ...]:
        """Longitudinal adhesion coefficient ``Fx0 / Fz``, dimensionless.

        Divides by the load the force was evaluated at (``Fz`` clipped to
        ``[FZMIN, FZMAX]`` when ``clip_to_range``), so ``mu_x`` stays that of the nearest
        valid load outside the range, comparable with
        :class:`jaxslip.tires.traction.AbstractTractionCurve` (``F = mu N``). Below ``FZMIN`` this
        is also ``fx0 / Fz`` (the force is scaled by ``Fz / FZMIN`` there); above ``FZMAX``
        it is not (the force is held). Zero at ``Fz <= 0``.
        """
        k, _, f, g, dfz, _, w = self._inputs(kappa, 0.0, fz, gamma)
        return jnp.where(w > 0, safe_div(self._fx0(k, f, g, dfz), f), 0.0)

    @float64_entry
    def longitudinal_peak(
        self, fz: ArrayLike, gamma: ArrayLike = 0.0
    ) -> tuple[Float[Array, ...], Float[Array, ...]]:
        """``(kappa_peak, mu_peak)``: slip of the largest ``|Fx0|`` on ``[KPUMIN, KPUMAX]``, and
        ``Fx0 / Fz`` there (signed: negative on the braking side).

        A grid of 2001 slips over the valid range, then a parabolic refinement and three
        Newton steps on ``dFx0/dkappa = 0`` kept within the bracketing grid cells (accurate
        to ~1e-12 in slip for a smooth interior peak); a peak on a bound of the range is
        returned as the bound. Broadcasts over ``fz`` and ``gamma``.
        """
        fz, gamma = jnp.broadcast_arrays(jnp.asarray(fz, float), jnp.asarray(gamma, float))
        return _longitudinal_peak(self, fz, gamma)


@eqx.filter_jit
def _longitudinal_peak(model: MagicFormula52, fz, gamma):
    """Compiled body of :meth:`MagicFormula52.longitudinal_peak` (once per shape)."""
    lo, hi = jnp.asarray(model.KPUMIN), jnp.asarray(model.KPUMAX)

    def absf(k, f, g):
        kk, _, ff, gg, dfz, _, _ = model._inputs(k, 0.0, f, g)
        return jnp.abs(model._fx0(kk, ff, gg, dfz))

    def one(f, g):
        s = lo + (hi - lo) * jnp.linspace(0.0, 1.0, _PEAK_GRID)
        a = absf(s, f, g)
        i0 = jnp.argmax(a)
        i = jnp.clip(i0, 1, _PEAK_GRID - 2)
        h = s[1] - s[0]
        a0, a1, a2 = a[i - 1], a[i], a[i + 1]
        shift = jnp.clip(safe_div(0.5 * (a0 - a2), a0 - 2.0 * a1 + a2), -1.0, 1.0)
        k = s[i] + shift * h
        d1 = jax.grad(absf)
        d2 = jax.grad(d1)
        for _ in range(3):
            step = safe_div(d1(k, f, g), d2(k, f, g))
            k = jnp.clip(k - step, s[i] - h, s[i] + h)
        interior = (i0 > 0) & (i0 < _PEAK_GRID - 1)
        k = jnp.where(interior, k, s[i0])
        k = jnp.clip(k, lo, hi)
        kk, _, ff, gg, dfz, _, _ = model._inputs(k, 0.0, f, g)
        return k, safe_div(model._fx0(kk, ff, gg, dfz), ff)

    k, mu = jnp.vectorize(one)(fz, gamma)
    return k, mu
