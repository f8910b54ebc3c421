"""Field helpers shared by every model."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import equinox as eqx
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxslip._precision import float_array

__all__ = [
    "json_ready",
    "path_text",
    "param",
    "ScalarLike",
    "concrete_value",
    "check_positive",
    "check_in_range",
    "check_in_closed_range",
]

ScalarLike = Float[ArrayLike, "..."]
"""A physical parameter: a float, NumPy or JAX array (batched leading axes allowed)."""

ScalarArray = Float[Array, "..."]


def param(default: Any = dataclasses.MISSING, **kwargs: Any) -> Any:
    """A physical-parameter field: an array leaf, stored as float64 (see ``_precision``)."""
    if default is dataclasses.MISSING:
        return eqx.field(converter=float_array, **kwargs)
    return eqx.field(default=default, converter=float_array, **kwargs)


def concrete_value(x: Any) -> np.ndarray | None:
    """The NumPy value of ``x`` if it is concrete (not a tracer), else ``None``."""
    if isinstance(x, np.ndarray | np.generic | float | int):
        return np.asarray(x)
    try:
        return np.asarray(x)
    except Exception:  # tracers and abstract values
        return None


def check_positive(owner: str, **values: Any) -> None:
    """Raise ``ValueError`` naming the field if a concrete value is not finite and > 0."""
    for name, v in values.items():
        a = concrete_value(v)
        if a is None or a.dtype == object:
            continue
        if not np.all(np.isfinite(a)) or not np.all(a > 0):
            raise ValueError(f"{owner}.{name} must be finite and > 0, got {a.tolist()}")


def check_in_range(owner: str, name: str, v: Any, lo: float, hi: float) -> None:
    """Raise ``ValueError`` naming the field if a concrete value is outside ``(lo, hi)``."""
    a = concrete_value(v)
    if a is None or a.dtype == object:
        return
    if not np.all(np.isfinite(a)) or not (np.all(a > lo) and np.all(a < hi)):
        raise ValueError(f"{owner}.{name} must lie in ({lo}, {hi}), got {a.tolist()}")


def check_in_closed_range(owner: str, name: str, v: Any, lo: Any, hi: Any) -> None:
    """Raise ``ValueError`` naming the field if a concrete value is outside ``[lo, hi]``.

    ``lo`` and ``hi`` may be arrays broadcasting against ``v`` (bounds that depend on
    another field).
    """
    a = concrete_value(v)
    if a is None or a.dtype == object:
        return
    lo, hi = np.asarray(lo), np.asarray(hi)
    if not np.all(np.isfinite(a)) or not (np.all(a >= lo) and np.all(a <= hi)):
        raise ValueError(
            f"{owner}.{name} must lie in [{lo.tolist()}, {hi.tolist()}], got {a.tolist()}"
        )


def path_text(path: Sequence[Any]) -> str:
    """Dotted text of a ``jax.tree_util`` key path (``curve.mu_peak``, ``torques.0``)."""
    import jax.tree_util as jtu

    parts = []
    for key in path:
        if isinstance(key, jtu.GetAttrKey):
            parts.append(key.name)
        elif isinstance(key, jtu.SequenceKey):
            parts.append(str(key.idx))
        else:
            parts.append(str(getattr(key, "key", key)))
    return ".".join(parts)


def json_ready(v: Any) -> Any:
    """A JSON-ready value: arrays to floats or (nested) lists, NaN and inf to ``None``."""
    if hasattr(v, "dtype") and hasattr(v, "shape"):
        a = np.asarray(v, dtype=np.float64)
        if a.ndim:
            return [json_ready(x) for x in a]
        v = float(a)
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v
