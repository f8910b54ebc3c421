"""The unnamed effect: a sparse sum of library terms (found by sparse regression)."""

from __future__ import annotations

from typing import Any, ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxslip._fields import concrete_value
from jaxslip.vehicles.effects._base import (
    STANDARD_GRAVITY,
    V_SMOOTH,
    W_SMOOTH,
    AbstractEffect,
)

_WHEEL_TERMS = (
    "F: 1",
    "F: v",
    "F: v|v|",
    "F: sign(v)",
    "T: 1",
    "T: w",
    "T: w|w|",
    "T: sign(w)",
    "T: tau",
)
_ROBOT_TERMS = (
    "F1: V1",
    "F1: V1|V|",
    "F1: sign(V1)",
    "F2: V2",
    "F2: V2|V|",
    "F2: sign(V2)",
    "Mz: psidot",
    "Mz: sign(psidot)",
    "T: w",
    "T: w|w|",
    "T: sign(w)",
    "T: tau",
)


class DiscoveredTerms(AbstractEffect):
    """An *unnamed* effect: a sparse sum of library terms added to the body force and the
    wheel torque, found by sparse regression when no named effect explains a residual
    (:func:`jaxslip.identification.diagnosis.diagnose`). Not in :data:`EFFECTS`.

    Each term is ``"<target>: <function>"``: ``F`` (N, along the wheel's motion; the
    robot's ``F1``, ``F2`` body-frame forces and ``Mz`` moment, N m) or ``T`` (N m on each
    wheel's axle, added to the applied torque), of the speed ``v`` / body velocity ``V``
    (m/s, rad/s), the wheel rate ``w`` (rad/s) or the command ``tau`` (N m); ``|x|`` and
    ``sign`` are smooth (``sqrt(x^2 + eps^2)``, ``tanh``) as for the named effects.

    Fields:
        terms: the term names (static; see :meth:`library`).
        coefficients: one per term, shape ``(len(terms),)``, in the target's unit per
            unit of the function.
    """

    terms: tuple[str, ...] = eqx.field(static=True, default=_WHEEL_TERMS)
    coefficients: Float[Array, " k"] = eqx.field(converter=jnp.asarray, default=())

    description: ClassVar[str] = "unnamed: sparse library terms on the body force and wheel torque"
    parameters: ClassVar[dict[str, str]] = {"coefficients": "per term: see terms"}
    body_level: ClassVar[bool] = True

    def __check_init__(self):
        known = set(_WHEEL_TERMS) | set(_ROBOT_TERMS)
        bad = [t for t in self.terms if t not in known]
        if bad:
            raise ValueError(f"DiscoveredTerms.terms: unknown terms {bad}; allowed: "
                             f"{', '.join(sorted(known))}")  # fmt: skip
        c = concrete_value(self.coefficients)
        if c is not None and c.dtype != object and c.shape != (len(self.terms),):
            raise ValueError(
                f"DiscoveredTerms.coefficients must have shape ({len(self.terms)},) (one per "
                f"term), got {c.shape}"
            )

    @staticmethod
    def library(robot: bool) -> tuple[str, ...]:
        return _ROBOT_TERMS if robot else _WHEEL_TERMS

    @staticmethod
    def term_scales(model, data, terms) -> np.ndarray:
        """Coefficient magnitudes at which each term is about 1 % of the vehicle's force
        (``M g``) or torque scale (conditions the regression)."""
        m = float(np.asarray(model.mass))
        force = 0.01 * m * STANDARD_GRAVITY
        torque = force * float(np.asarray(model.radius))
        v = max((float(np.max(np.abs(np.asarray(x)))) for c, x in data.items()
                 if c in ("v", "V1", "V2")), default=1.0)  # fmt: skip
        w = max((float(np.max(np.abs(np.asarray(x)))) for c, x in data.items()
                 if c.startswith("thetadot")), default=1.0)  # fmt: skip
        out = []
        for t in terms:
            target, fn = t.split(": ")
            x = w if "w" in fn else v
            mag = {"1": 1.0, "tau": torque * 100}.get(fn, None)
            if mag is None:
                mag = 1.0 if "sign" in fn else (x**2 if "|" in fn else x)
            out.append((torque if target == "T" else force) / max(mag, 1e-6))
        return np.asarray(out)

    @staticmethod
    def formula(terms: list[dict[str, Any]]) -> str:
        by: dict[str, list[str]] = {}
        for t in terms:
            target, fn = t["term"].split(": ")
            c = t["coefficient"]
            by.setdefault(target, []).append(f"{c:+.4g}" + ("" if fn == "1" else f" {fn}"))
        return "; ".join(f"{k} += {' '.join(v)}" for k, v in by.items())

    def _sum(self, target, values):
        out = 0.0
        for k, t in enumerate(self.terms):
            tgt, fn = t.split(": ")
            if tgt == target:
                out = out + self.coefficients[k] * values[fn]
        return out

    @staticmethod
    def _fns(x, name, eps):
        return {name: x, f"{name}|{name}|": x * jnp.sqrt(x**2 + eps**2),
                f"sign({name})": jnp.tanh(x / eps)}  # fmt: skip

    def resistance(self, v, N):
        f = self._sum("F", {"1": 1.0, **self._fns(v, "v", V_SMOOTH)})
        return -f + 0.0 * v, 0.0

    def body_force(self, V, psi):
        speed = jnp.sqrt(V[0] ** 2 + V[1] ** 2 + V_SMOOTH**2)
        vals = {"V1": V[0], "V2": V[1], "psidot": V[2], "V1|V|": V[0] * speed,
                "V2|V|": V[1] * speed, "sign(V1)": jnp.tanh(V[0] / V_SMOOTH),
                "sign(V2)": jnp.tanh(V[1] / V_SMOOTH),
                "sign(psidot)": jnp.tanh(V[2] / W_SMOOTH)}  # fmt: skip
        return jnp.stack([self._sum(k, vals) + 0.0 * V[0] for k in ("F1", "F2", "Mz")])

    def drive(self, tau, w, z):
        vals = {"1": 1.0, "tau": tau, **self._fns(w, "w", W_SMOOTH)}
        return tau + self._sum("T", vals)
