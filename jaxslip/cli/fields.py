"""Scalar field types of the config schema, each with one clear message per problem that
says what is allowed (:func:`Finite`, :func:`Integer`, :func:`Text`, :func:`Flag`,
:func:`FiniteList`), the strict base model every section derives from, and the helpers
that raise located errors from validators."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    PlainValidator,
    ValidationError,
    ValidationInfo,
)
from pydantic_core import InitErrorDetails, PydanticCustomError

from jaxslip.cli.errors import Loc

__all__ = [
    "Allowed",
    "ConfigFile",
    "Finite",
    "FiniteList",
    "Flag",
    "Integer",
    "StrictModel",
    "Text",
    "config_differences",
]


# --------------------------------------------------------------------------------------
# Errors raised from validators


def config_differences(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Dotted paths where two plain config trees (mappings of values) differ."""
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        out = []
        for k in [*a, *(k for k in b if k not in a)]:
            out += config_differences(a.get(k), b.get(k), f"{prefix}.{k}" if prefix else str(k))
        return out
    return [] if a == b else [prefix or "<top level>"]


def _fail(message: str) -> PydanticCustomError:
    # The message goes through the context so that braces in it are never parsed.
    return PydanticCustomError("config", "{message}", {"message": message})


def _fail_at(title: str, problems: Sequence[tuple[Loc, str, Any]]) -> ValidationError:
    """A ValidationError with errors at sub-locations; pydantic prefixes the outer path."""
    return ValidationError.from_exception_data(
        title,
        [
            InitErrorDetails(type=_fail(msg), loc=tuple(loc), input=inp)
            for loc, msg, inp in problems
        ],
    )


def _got(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    if isinstance(v, Mapping):
        return "a mapping"
    if isinstance(v, list | tuple):
        return "a list" if v else "an empty list"
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


# --------------------------------------------------------------------------------------
# Scalar field types


@dataclasses.dataclass(frozen=True)
class Allowed:
    """Annotation metadata: a human description of the values a field accepts."""

    text: str


def _bounds_text(gt, ge, lt, le, unit) -> str:
    parts = [
        f"{op} {b}" if isinstance(b, int) else f"{op} {b:g}"
        for op, b in ((">", gt), (">=", ge), ("<", lt), ("<=", le))
        if b is not None
    ]
    text = " and ".join(parts)
    if unit:
        text = f"{text} {unit}" if text else f"in {unit}"
    return text


def _finite_number(v: Any, gt=None, ge=None, lt=None, le=None) -> float | None:
    """``float(v)`` if ``v`` is a finite real in the bounds, else ``None``."""
    if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
        return None
    try:
        x = float(v)
    except OverflowError:  # an integer beyond the float range
        return None
    if not math.isfinite(x):
        return None
    if (gt is not None and not x > gt) or (ge is not None and not x >= ge):
        return None
    if (lt is not None and not x < lt) or (le is not None and not x <= le):
        return None
    return x


def Finite(
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    unit: str = "",
    optional: bool = False,
) -> Any:
    """A finite float field (``int`` accepted; ``bool``, strings, NaN and inf are not).

    Arguments:
        gt, ge, lt, le: bounds.
        unit: unit shown in the error message (e.g. ``"s"``).
        optional: also accept ``null`` (-> ``None``).
    """
    bounds = _bounds_text(gt, ge, lt, le, unit)
    desc = "a finite number" + (f" {bounds}" if bounds else "")
    if optional:
        desc = f"null or {desc}"

    def check(v: Any) -> float | None:
        if v is None and optional:
            return None
        x = _finite_number(v, gt, ge, lt, le)
        if x is None:
            raise _fail(f"must be {desc}, got {_got(v)}")
        return x

    return Annotated[float | None if optional else float, PlainValidator(check), Allowed(desc)]


def FiniteList(*, min_length: int = 1, length: int | None = None) -> Any:
    """A list of finite floats (of exactly ``length``, if given); each bad element is
    reported at its index."""
    if length is not None:
        min_length = length
        desc = f"a list of {length} finite number{'s' * (length != 1)}"
    else:
        desc = f"a list of at least {min_length} finite number{'s' * (min_length != 1)}"

    def check(v: Any) -> list[float]:
        if not isinstance(v, list):
            raise _fail(f"must be {desc}, got {_got(v)}")
        bad = [
            ((i,), f"must be a finite number, got {_got(x)}", x)
            for i, x in enumerate(v)
            if _finite_number(x) is None
        ]
        if bad:
            raise _fail_at("list", bad)
        if len(v) < min_length or (length is not None and len(v) != length):
            raise _fail(f"must be {desc}, got {len(v)} element{'s' * (len(v) != 1)}")
        return [float(x) for x in v]

    return Annotated[list[float], PlainValidator(check), Allowed(desc)]


def Integer(
    *, ge: int | None = None, le: int | None = None, unit: str = "", optional: bool = False
) -> Any:
    """An integer field (``bool`` and floats such as ``601.0`` are refused), or ``null``
    with ``optional``."""
    bounds = _bounds_text(None, ge, None, le, unit)
    desc = "an integer" + (f" {bounds}" if bounds else "")
    if optional:
        desc = f"null or {desc}"

    def check(v: Any) -> int | None:
        if v is None and optional:
            return None
        ok = isinstance(v, int | np.integer) and not isinstance(v, bool)
        if not ok or (ge is not None and v < ge) or (le is not None and v > le):
            raise _fail(f"must be {desc}, got {_got(v)}")
        return int(v)

    return Annotated[int, PlainValidator(check), Allowed(desc)]


def Text(*, choices: Sequence[str] | None = None, optional: bool = False) -> Any:
    """A string field, optionally restricted to ``choices``."""
    desc = "a string" if choices is None else "one of: " + ", ".join(choices)
    if optional:
        desc = f"null or {desc}"

    def check(v: Any) -> str | None:
        if v is None and optional:
            return None
        if not isinstance(v, str):
            raise _fail(f"must be {desc}, got {_got(v)}")
        if choices is not None and v not in choices:
            raise _fail(f"unknown value {v!r}; allowed: {', '.join(choices)}")
        return v

    return Annotated[str | None if optional else str, PlainValidator(check), Allowed(desc)]


def Flag() -> Any:
    """A boolean field (``true``/``false`` only)."""

    def check(v: Any) -> bool:
        if not isinstance(v, bool):
            raise _fail(f"must be true or false, got {_got(v)}")
        return v

    return Annotated[bool, PlainValidator(check), Allowed("true or false")]


def ConfigFile(what: str) -> Any:
    """An optional path of an existing file, relative to the config's folder (made
    absolute); ``what`` says in the message what the file should be."""

    def check(v: Any, info: ValidationInfo) -> str | None:
        if v is None:
            return None
        if not isinstance(v, str) or not v:
            raise _fail(f"must be a file path ({what}), got {_got(v)}")
        p = Path(v)
        p = p if p.is_absolute() else Path((info.context or {}).get("base_dir", ".")) / p
        if not p.is_file():
            raise _fail(f"{p.resolve()}: file not found ({what})")
        return str(p.resolve())

    return Annotated[str | None, PlainValidator(check), Allowed(f"a file path: {what}")]


class StrictModel(BaseModel):
    """Base of every config section: unknown keys are errors."""

    model_config = ConfigDict(extra="forbid", strict=True, validate_default=False)
