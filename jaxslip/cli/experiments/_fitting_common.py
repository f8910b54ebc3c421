"""Field types and helpers the fitting kinds share (``fit_curve``, ``fit_dynamics``,
``fit_tir``): parameter names and bounds, noise levels, the fit configs' base, figures'
titles and labels."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Annotated, Any

from pydantic import (
    Field,
    PlainValidator,
)

import jaxslip
from jaxslip.cli.config import ExperimentConfig, Plan, TimeConfig
from jaxslip.cli.experiments.base import MemberStatus
from jaxslip.cli.fields import Allowed, _fail, _fail_at, _finite_number, _got

# --------------------------------------------------------------------------------------
# Field types


def _bounds(v: Any) -> dict[str, list[float | None]]:
    desc = "a mapping from parameter names to [lo, hi] (either may be null)"
    if not isinstance(v, Mapping):
        raise _fail(f"must be {desc}, got {_got(v)}")
    out: dict[str, list[float | None]] = {}
    bad = []
    for k, b in v.items():
        if not isinstance(k, str) or not k:
            bad.append(((str(k),), "a parameter name must be a non-empty string", k))
            continue
        if not isinstance(b, list) or len(b) != 2:
            bad.append(((k,), f"must be [lo, hi] (either may be null), got {_got(b)}", b))
            continue
        ok = True
        for j, x in enumerate(b):
            if x is not None and _finite_number(x) is None:
                bad.append(((k, j), f"must be a finite number or null, got {_got(x)}", x))
                ok = False
        if ok and b[0] is not None and b[1] is not None and not float(b[0]) < float(b[1]):
            bad.append(((k,), f"needs lo < hi, got [{b[0]:g}, {b[1]:g}]", b))
        out[k] = [None if x is None else float(x) for x in b]
    if bad:
        raise _fail_at("bounds", bad)
    return out


Bounds = Annotated[
    dict[str, list[float | None]],
    PlainValidator(_bounds),
    Allowed("a mapping from parameter names to [lo, hi] (either may be null)"),
]


def _names(v: Any) -> list[str]:
    desc = "a non-empty list of names"
    if not isinstance(v, list) or not v:
        raise _fail(f"must be {desc}, got {_got(v)}")
    bad = [
        ((i,), f"must be a non-empty string, got {_got(x)}", x)
        for i, x in enumerate(v)
        if not isinstance(x, str) or not x
    ]
    for i, x in enumerate(v):
        if isinstance(x, str) and x in v[:i]:
            bad.append(((i,), f"{x!r} is listed more than once", x))
    if bad:
        raise _fail_at("names", bad)
    return list(v)


Names = Annotated[list[str], PlainValidator(_names), Allowed("a non-empty list of names")]


def _name_map(v: Any) -> dict[str, str]:
    desc = "a mapping from names to column names"
    if not isinstance(v, Mapping):
        raise _fail(f"must be {desc}, got {_got(v)}")
    bad = [
        ((str(k),), f"must be a column name (a string), got {_got(c)}", c)
        for k, c in v.items()
        if not isinstance(k, str) or not isinstance(c, str) or not c
    ]
    if bad:
        raise _fail_at("columns", bad)
    return dict(v)


NameMap = Annotated[dict[str, str], PlainValidator(_name_map), Allowed("a mapping to column names")]


def _solver_names() -> list[str]:
    return list(jaxslip.identification.curves.LEAST_SQUARES_SOLVERS)


def _check_method(v: Any) -> str:
    """A least-squares solver name, or an optax optimiser taking a learning rate."""
    import optax

    allowed = ", ".join(_solver_names())
    msg = f"must be one of {allowed}, or an optax optimiser name (adam, sgd, ...)"
    if not isinstance(v, str):
        raise _fail(f"{msg}, got {_got(v)}")
    if v in jaxslip.identification.curves.LEAST_SQUARES_SOLVERS:
        return v
    factory = getattr(optax, v, None) if not v.startswith("_") else None
    if callable(factory):
        try:
            if isinstance(factory(0.05), optax.GradientTransformation):
                return v
        except TypeError:
            pass
    raise _fail(f"unknown method {v!r}; {msg}")


Method = Annotated[
    str,
    PlainValidator(_check_method),
    Allowed("levenberg_marquardt, gauss_newton, dogleg or an optax optimiser name"),
]


def _sigma(v: Any) -> float | dict[str, float] | None:
    desc = "null, a number > 0, or a mapping from channels to numbers > 0"
    if v is None:
        return None
    if isinstance(v, Mapping):
        bad = [
            ((str(k),), f"must be a finite number > 0, got {_got(x)}", x)
            for k, x in v.items()
            if _finite_number(x, gt=0) is None
        ]
        if bad:
            raise _fail_at("sigma", bad)
        return {str(k): float(x) for k, x in v.items()}
    x = _finite_number(v, gt=0)
    if x is None:
        raise _fail(f"must be {desc}, got {_got(v)}")
    return x


Sigma = Annotated[
    float | dict[str, float] | None,
    PlainValidator(_sigma),
    Allowed("null, a number > 0, or a mapping from channels to numbers > 0"),
]


def _positive_list(v: Any) -> list[float]:
    desc = "a non-empty list of numbers > 0"
    if not isinstance(v, list) or not v:
        raise _fail(f"must be {desc}, got {_got(v)}")
    bad = [
        ((i,), f"must be a finite number > 0, got {_got(x)}", x)
        for i, x in enumerate(v)
        if _finite_number(x, gt=0) is None
    ]
    if bad:
        raise _fail_at("list", bad)
    return [float(x) for x in v]


PositiveList = Annotated[list[float], PlainValidator(_positive_list), Allowed("numbers > 0")]


# --------------------------------------------------------------------------------------
# Common config pieces


def _placeholder_time() -> TimeConfig:
    # ExperimentConfig (and the runner's summary) expect a time section; kinds that
    # simulate nothing get this one, never written to the resolved config.
    return TimeConfig.model_construct(t0=0.0, t1=1.0, n_save=2)


class _FitConfig(ExperimentConfig):
    """Base of the fitting kinds' configs: no time section (the data give the time)."""

    time: TimeConfig = Field(default_factory=_placeholder_time, exclude=True)


def _summary_solver(cfg: Any, keys: Sequence[str]) -> dict[str, Any]:
    return {k: getattr(cfg, k) for k in keys}


def _title(plan: Plan, what: str) -> str:
    desc = plan.config.description.strip().splitlines()
    second = f"\n{desc[0]}" if desc and len(desc[0]) <= 100 else ""
    return f"{plan.config.name}: {what}{second}"


def _label(plan: Plan, k: int) -> str:
    """Legend label of member ``k``: its swept values, or "" without a sweep."""
    return plan.label(plan.members[k]) + ": " if plan.sweep_paths else ""


def _status_of(success: bool, status: str, message: str = "") -> MemberStatus:
    return MemberStatus(ok=success, result=status, message="" if success else message or status)
