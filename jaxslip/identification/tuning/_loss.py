"""The loss of one closed-loop run, scenario points of a distribution, and the risk
measures that combine the members' losses (see :mod:`jaxslip.identification.tuning`)."""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from jaxslip._compiled import compiled
from jaxslip._fields import concrete_value, param
from jaxslip.control.closed_loop import ClosedLoop
from jaxslip.control.references import Circle

__all__ = ["RISKS", "TrackingLoss", "risk_weights", "scenario_points"]

RISKS = ("mean", "cvar", "max")

# --------------------------------------------------------------------------------------
# Loss of one run
# --------------------------------------------------------------------------------------


class TrackingLoss(eqx.Module):
    """Loss of one closed-loop run (see :mod:`jaxslip.identification.tuning`).

    Fields (array leaves, so changing them never recompiles):
        mse_weight: weight of the mean squared tracking error, 1/m^2.
        max_weight: weight of the smooth maximum of the radial error, 1/m.
        effort_weight: weight of the mean squared wheel torque, 1/(N m)^2.
        power: exponent ``p`` of the power mean that stands in for the maximum (> 1).
    """

    mse_weight: Float[Array, ""] = param(1.0)
    max_weight: Float[Array, ""] = param(1.0)
    effort_weight: Float[Array, ""] = param(0.0)
    power: Float[Array, ""] = param(8.0)

    def __check_init__(self):
        for name in ("mse_weight", "max_weight", "effort_weight"):
            v = concrete_value(getattr(self, name))
            if v is not None and not (np.all(np.isfinite(v)) and np.all(v >= 0)):
                raise ValueError(f"TrackingLoss.{name} must be finite and >= 0, got {v.tolist()}")
        p = concrete_value(self.power)
        if p is not None and not (np.all(np.isfinite(p)) and np.all(p > 1)):
            raise ValueError(f"TrackingLoss.power must be finite and > 1, got {p.tolist()}")

    def parts(self, model: ClosedLoop, ts: Float[Array, " n"], ys: Float[Array, "n s"]):
        """The three terms: ``mse`` (m^2), ``max`` (m), ``effort`` ((N m)^2)."""
        out = model.evaluate_outputs(ts, ys)
        e = out["tracking_error"]
        r = out["radial_error"] if isinstance(model.reference, Circle) else e
        # r >= 0; the tiny floor keeps the 1/p power differentiable when every r is zero.
        smooth_max = (jnp.mean(r**self.power) + 1e-300) ** (1.0 / self.power)
        tau = jnp.stack([out["tau1"], out["tau2"], out["tau3"]])
        return {
            "mse": jnp.mean(e**2),
            "max": smooth_max,
            "effort": jnp.mean(jnp.sum(tau**2, axis=0)),
        }

    @compiled
    def __call__(self, model: ClosedLoop, ts, ys) -> tuple[Float[Array, ""], dict]:
        p = self.parts(model, ts, ys)
        total = (
            self.mse_weight * p["mse"]
            + self.max_weight * p["max"]
            + self.effort_weight * p["effort"]
        )
        return total, p


# --------------------------------------------------------------------------------------
# Scenarios
# --------------------------------------------------------------------------------------


def _std_normal_cdf(x: float) -> float:
    return 0.5 * math.erfc(-x / math.sqrt(2.0)) if math.isfinite(x) else float(x > 0)


def _std_normal_ppf(p: np.ndarray) -> np.ndarray:
    from jaxslip._precision import float64_mode

    with float64_mode():
        return np.asarray(_ndtri(jnp.asarray(p, dtype=jnp.float64)))


_ndtri = jax.jit(jax.scipy.special.ndtri)  # one program per shape, not one per operation


def scenario_points(distribution: str, n: int, **kw: float) -> np.ndarray:
    """``n`` equally weighted points representing a distribution of a scalar parameter.

    Stratified (midpoint-quantile) points ``F^-1((i + 1/2) / n)``, deterministic, so the
    robust loss is the same function at every iteration (sample-average approximation) and
    its gradient is exact for it.

    Arguments:
        distribution: ``"uniform"`` (``low``, ``high``), ``"normal"`` (``mean``, ``std``;
            truncated to ``(low, high)`` if given) or ``"lognormal"`` (``median``, ``sigma``
            of the log).
        n: number of points (>= 1).
    """
    if not (isinstance(n, int) and n >= 1):
        raise ValueError(f"n must be a positive integer, got {n!r}")
    q = (np.arange(n) + 0.5) / n

    def need(*names):
        missing = [k for k in names if k not in kw]
        if missing:
            raise ValueError(f"{distribution} distribution needs {', '.join(missing)}")
        extra = sorted(set(kw) - set(names) - {"low", "high"})
        if extra:
            raise ValueError(f"unknown {distribution} distribution fields: {', '.join(extra)}")
        return [float(kw[k]) for k in names]

    if distribution == "uniform":
        lo, hi = need("low", "high")
        if not lo < hi:
            raise ValueError(f"uniform distribution needs low < high, got {lo}, {hi}")
        return lo + q * (hi - lo)
    if distribution == "normal":
        m, s = need("mean", "std")
        if not s > 0:
            raise ValueError(f"normal distribution needs std > 0, got {s}")
        lo, hi = float(kw.get("low", -np.inf)), float(kw.get("high", np.inf))
        # Truncation: map the quantiles into [Phi(a), Phi(b)] before inverting Phi.
        pa, pb = (_std_normal_cdf((x - m) / s) for x in (lo, hi))
        return m + s * _std_normal_ppf(pa + q * (pb - pa))
    if distribution == "lognormal":
        med, s = need("median", "sigma")
        if not (med > 0 and s > 0):
            raise ValueError(f"lognormal distribution needs median > 0, sigma > 0, got {med}, {s}")
        return med * np.exp(s * _std_normal_ppf(q))
    raise ValueError(f"unknown distribution {distribution!r}; allowed: uniform, normal, lognormal")


# --------------------------------------------------------------------------------------
# Risk over the members
# --------------------------------------------------------------------------------------


def risk_weights(
    losses: Float[Array, " m"], ok: Bool[Array, " m"], risk: str, alpha: float | Float[Array, ""]
) -> Float[Array, " m"]:
    """Weights ``w`` of the members, summing to 1 over the successful ones, with
    ``risk = sum_i w_i L_i``; failed members weigh 0.

    Arguments:
        losses: the members' losses, shape ``(m,)`` (a failed member's value is ignored).
        ok: which members' solves succeeded, shape ``(m,)``.
        risk: ``"mean"``, ``"cvar"`` (the worst ``alpha`` fraction, the boundary member
            weighted by its fractional part) or ``"max"``.
        alpha: the CVaR fraction, in ``(0, 1]`` (unused by the others).

    Returns:
        The weights, shape ``(m,)``, held constant under differentiation (the usual
        subgradient of CVaR and of the maximum).
    """
    okf = ok.astype(losses.dtype)
    n_ok = jnp.sum(okf)
    if risk == "mean":
        return okf / jnp.maximum(n_ok, 1.0)
    # Failed members sort last; the k = alpha * n_ok worst successful ones carry the weight,
    # the boundary member its fractional part.
    k = 1.0 if risk == "max" else jnp.maximum(alpha * n_ok, 1.0)
    key = jnp.where(ok, losses, -jnp.inf)
    order = jnp.argsort(-key)
    rank = jnp.empty_like(order).at[order].set(jnp.arange(order.shape[0]))
    w = jnp.clip(k - rank, 0.0, 1.0) / k
    return jax.lax.stop_gradient(w * okf)
