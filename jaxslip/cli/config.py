"""Validating configs into library modules.

A config is a YAML mapping validated by pydantic models (``extra="forbid"`` everywhere)
*and* turned into jaxslip modules during validation, so that the module's own checks
(``__check_init__``) run before anything is solved and their errors land on the right
dotted path too. The pieces:

* scalar field types (:func:`Finite`, :func:`Integer`, :func:`Text`, :func:`Flag`) with one
  clear message per problem, saying what is allowed;
* :class:`ModuleSpec`, a pydantic model that builds a library module once its fields are
  valid, and :func:`module_spec`, which derives a spec *generically* from any module's
  dataclass fields, so every curve in ``jaxslip.TRACTION_CURVES`` and every signal in
  ``jaxslip.SIGNALS`` is configurable by name (``registry_field``) without touching this
  layer;
* the sections common to every experiment kind: :class:`TimeConfig`,
  :class:`SolverSection` (-> ``jaxslip.SolverConfig``), :class:`SweepConfig`,
  :class:`OutputConfig`, gathered in :class:`ExperimentConfig`;
* :class:`Plan` and :class:`Member`, what :func:`jaxslip.cli.plan.validate_config` makes
  of a whole config and its sweep.

It imports no experiment kind: the kinds build their schemas from it.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import itertools
import math
import re
import typing
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, ClassVar, Literal

import numpy as np
from jaxtyping import AbstractArray
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PlainValidator,
    PrivateAttr,
    SerializeAsAny,
    ValidationError,
    ValidationInfo,
    create_model,
    field_validator,
    model_serializer,
    model_validator,
)
from pydantic_core import InitErrorDetails, PydanticCustomError

import jaxslip
from jaxslip.cli.errors import ConfigError, Loc, Problem

if TYPE_CHECKING:
    from jaxslip.cli.experiments.base import Experiment

__all__ = [
    "Allowed",
    "ExperimentConfig",
    "Finite",
    "FiniteList",
    "Flag",
    "Integer",
    "Member",
    "ModuleSpec",
    "OutputConfig",
    "Plan",
    "RegistryRef",
    "SolverSection",
    "StateSpec",
    "StrictModel",
    "SweepConfig",
    "Text",
    "TimeConfig",
    "module_spec",
    "problems_from_validation_error",
    "read_csv_columns",
    "registry_field",
    "state_spec",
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


def Integer(*, ge: int | None = None, le: int | None = None, unit: str = "") -> Any:
    """An integer field (``bool`` and floats such as ``601.0`` are refused)."""
    bounds = _bounds_text(None, ge, None, le, unit)
    desc = "an integer" + (f" {bounds}" if bounds else "")

    def check(v: Any) -> int:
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


class StrictModel(BaseModel):
    """Base of every config section: unknown keys are errors."""

    model_config = ConfigDict(extra="forbid", strict=True, validate_default=False)


# --------------------------------------------------------------------------------------
# Library modules built from config sections

_FIELD_PREFIX = re.compile(r"^(?:[A-Za-z_]\w*\.)?([A-Za-z_]\w*)\b\s*(.*)$", re.S)


class ModuleSpec(StrictModel):
    """A config section that builds a library object once its fields are valid.

    Class attributes:
        target: the library class (a module, or a dataclass such as ``SolverConfig``).
        name_key: the key naming the class in a registry (``"model"``, ``"signal"``), if
            any; it is not passed to ``target``.
        rename: library argument name -> config key, where they differ.

    After validation, :attr:`module` is the built object. A ``ValueError`` from the
    constructor (such as a module's ``__check_init__``) becomes a validation error on the
    field its message names (``"PiecewiseLinear.lambda_peak must ..."`` ->
    ``lambda_peak``), or on the section itself.
    """

    target: ClassVar[Callable[..., Any] | None] = None
    name_key: ClassVar[str | None] = None
    rename: ClassVar[Mapping[str, str]] = {}
    _module: Any = PrivateAttr(None)

    def library_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for :attr:`target`: built sub-modules, arrays for lists."""
        to_lib = {v: k for k, v in self.rename.items()}
        return {to_lib.get(k, k): _library_value(getattr(self, k)) for k in self.library_fields()}

    @classmethod
    def library_fields(cls) -> Sequence[str]:
        """Config keys that are passed to :attr:`target` (default: all but the name)."""
        return [k for k in cls.model_fields if k != cls.name_key]

    @model_validator(mode="after")
    def _build_module(self) -> ModuleSpec:
        if self.target is None:
            return self
        try:
            self._module = self.target(**self.library_kwargs())
        except ValueError as e:
            raise self._located(str(e)) from None
        return self

    @classmethod
    def _located(cls, message: str) -> ValidationError:
        m = _FIELD_PREFIX.match(message)
        if m:
            key = cls.rename.get(m.group(1), m.group(1))  # library name -> config key
            if key in cls.library_fields():
                # "Cls.field must ..." -> "must ..." at the field; otherwise keep it whole.
                text = m.group(2) if m.group(2).startswith("must") else message
                return _fail_at(cls.__name__, [((key,), text, None)])
        return _fail_at(cls.__name__, [((), message, None)])

    @property
    def module(self) -> Any:
        """The library object this section describes."""
        return self._module


def _library_value(v: Any) -> Any:
    if isinstance(v, ModuleSpec):
        return v.module
    if isinstance(v, list) and all(isinstance(x, float | int) for x in v):
        return np.asarray(v, dtype=np.float64)
    return v


@dataclasses.dataclass(frozen=True)
class RegistryRef:
    """Annotation metadata of a field chosen by name from a :class:`jaxslip.Registry`."""

    registry: jaxslip.Registry
    key: str

    @property
    def kind(self) -> str:
        return self.registry.kind

    def spec_for(self, value: Any) -> type[ModuleSpec] | None:
        """The spec of the entry that ``value[key]`` names, or ``None``."""
        if isinstance(value, Mapping) and isinstance(value.get(self.key), str):
            name = value[self.key]
            if name in self.registry:
                return module_spec(self.registry[name], self.key, name)
        return None

    def validate(self, value: Any, info: ValidationInfo) -> ModuleSpec:
        if isinstance(value, ModuleSpec):
            return value
        allowed = ", ".join(self.registry.names())
        if not isinstance(value, Mapping):
            raise _fail(
                f"must be a mapping whose key {self.key!r} names a {self.kind} "
                f"({allowed}), got {_got(value)}"
            )
        name = value.get(self.key)
        if name is None:
            raise _fail_at(
                self.kind,
                [((self.key,), f"missing: name the {self.kind}; allowed: {allowed}", None)],
            )
        if not isinstance(name, str) or name not in self.registry:
            raise _fail_at(
                self.kind,
                [((self.key,), f"unknown {self.kind} {_got(name)}; allowed: {allowed}", name)],
            )
        spec = module_spec(self.registry[name], self.key, name)
        return spec.model_validate(value, context=info.context)


def registry_field(registry: jaxslip.Registry, key: str) -> Any:
    """A field holding any entry of ``registry``, chosen by the value of ``key``.

    ``{model: piecewise_linear, mu_peak: 0.3}`` with ``key="model"`` validates against the
    spec that :func:`module_spec` derives from ``registry["piecewise_linear"]``.
    """
    ref = RegistryRef(registry, key)
    desc = f"a mapping with {key!r}: one of {', '.join(registry.names())}"
    return Annotated[
        SerializeAsAny[ModuleSpec],
        PlainValidator(ref.validate, json_schema_input_type=dict),
        ref,
        Allowed(desc),
    ]


def _registries() -> dict[type, tuple[jaxslip.Registry, str]]:
    """Abstract library base class -> (registry, name key) of nested module fields."""
    return {
        jaxslip.AbstractTractionCurve: (jaxslip.TRACTION_CURVES, "model"),
        jaxslip.AbstractSignal: (jaxslip.SIGNALS, "signal"),
    }


def _array_rank(hint: Any) -> int | None:
    """Rank of a jaxtyping annotation (``0`` also for ``...``), or ``None`` if not one."""
    ranks = set()
    stack = [hint]
    while stack:
        h = stack.pop()
        if isinstance(h, type) and issubclass(h, AbstractArray):
            dims = h.dim_str.split()
            variadic = any(d.startswith(("*", "#*")) or d == "..." for d in dims)
            ranks.add(0 if variadic else len(dims))
        else:
            stack.extend(typing.get_args(h))
    if not ranks:
        return None
    return max(ranks)


def _fixed_length(hint: Any) -> int | None:
    """The size of a rank-1 jaxtyping annotation with a literal size (``Float[x, "2"]``)."""
    sizes = set()
    stack = [hint]
    while stack:
        h = stack.pop()
        if isinstance(h, type) and issubclass(h, AbstractArray):
            sizes.add(h.dim_str.strip())
        else:
            stack.extend(typing.get_args(h))
    if len(sizes) == 1 and (size := sizes.pop()).isdigit():
        return int(size)
    return None


def _field_docs(cls: type) -> dict[str, str]:
    """Descriptions from a ``Fields:`` / ``Attributes:`` docstring section."""
    out: dict[str, str] = {}
    section = False
    current: list[str] = []
    for line in (inspect.getdoc(cls) or "").splitlines():
        text = line.strip()
        indent = len(line) - len(line.lstrip())
        if text in ("Fields:", "Attributes:"):
            section, current = True, []
        elif not section:
            continue
        elif not text or indent == 0:
            section = False
        elif (m := re.match(r"^([\w, ]+):\s*(.*)$", text)) and indent <= 4:
            current = [n.strip() for n in m.group(1).split(",")]
            out.update({n: m.group(2) for n in current})
        elif current:
            out.update({n: f"{out[n]} {text}" for n in current})
    return out


def _field_type(hint: Any) -> Any:
    """The config type of a library field from its (resolved) annotation."""
    origin = typing.get_origin(hint)
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    optional = type(None) in typing.get_args(hint)
    if origin is Literal:
        return Text(choices=[str(a) for a in typing.get_args(hint)])
    base = args[0] if optional and len(args) == 1 else hint
    if isinstance(base, type):
        for abstract, (registry, key) in _registries().items():
            if issubclass(base, abstract):
                return registry_field(registry, key)
        if base is bool:
            return Flag()
        if base is int:
            return Integer()
        if base is str:
            return Text(optional=optional)
        if base is float:
            return Finite(optional=optional)
    rank = _array_rank(hint)
    if rank == 0:
        return Finite(optional=optional)
    if rank == 1:
        return FiniteList(length=_fixed_length(hint))
    return Any


def _plain_default(v: Any) -> Any:
    if isinstance(v, np.ndarray | np.generic):
        return v.tolist()
    if isinstance(v, tuple):  # e.g. a reference's (x, y) default: a list, as YAML writes it
        return [_plain_default(x) for x in v]
    return v


SPEC_BASES: dict[type, type[ModuleSpec]] = {}
"""Library class -> spec base class adding config-only keys (e.g. ``file`` of ``sampled``)."""


@functools.cache
def module_spec(cls: type, name_key: str | None = None, name: str | None = None) -> type:
    """The pydantic spec of a library module class, derived from its dataclass fields.

    Each init field becomes a key with the field's default (none: required); its type
    follows the annotation: scalar array parameters (``ScalarLike``) -> finite float,
    rank-1 arrays -> list of finite floats, nested traction curves / signals -> a
    :func:`registry_field`, ``str``/``bool``/``int``/``float`` static fields -> the same.
    The registry key ``name_key`` (``model`` or ``signal``) comes first, fixed to ``name``.
    """
    try:
        hints = typing.get_type_hints(cls)
    except Exception:  # unresolvable annotations: fall back to the raw ones
        hints = {}
    docs = _field_docs(cls)
    fields: dict[str, Any] = {}
    if name_key is not None:
        fields[name_key] = (Literal[name], Field(name, description=f"the {cls.__name__} name"))
    for f in dataclasses.fields(cls):
        if not f.init or f.name.startswith("_"):
            continue
        ftype = _field_type(hints.get(f.name, Any))
        if f.default is not dataclasses.MISSING:
            default = _plain_default(f.default)
        elif f.default_factory is not dataclasses.MISSING:
            default = _plain_default(f.default_factory())
        else:
            default = ...
        fields[f.name] = (ftype, Field(default, description=docs.get(f.name)))
    spec = create_model(
        f"{cls.__name__}Config",
        __base__=SPEC_BASES.get(cls, ModuleSpec),
        __doc__=f"Config of :class:`{cls.__module__}.{cls.__qualname__}`.",
        **fields,
    )
    spec.target = cls
    spec.name_key = name_key
    return spec


# --------------------------------------------------------------------------------------
# Sampled signals from CSV files


def read_csv_columns(
    path: Path, time_column: str, value_column: str
) -> tuple[list[float], list[float]]:
    """Read two numeric columns of a CSV file with a header row.

    Blank lines and lines starting with ``#`` are skipped. Raises ``ValueError`` (a
    :class:`~jaxslip.io.DataFileError`) with the file, line, data row and column of
    the first problem: a missing column, a value that is not a finite number, a time that
    does not increase strictly, or fewer than 2 rows. The error's ``key`` attribute names
    the config key at fault (``file``, ``time_column`` or ``value_column``).
    """
    from jaxslip.io.tables import read_table

    keys = {value_column: "value_column", time_column: "time_column"}
    table = read_table(
        path, [time_column, value_column], time_column=time_column, min_rows=2, keys=keys
    )
    return table[time_column].tolist(), table[value_column].tolist()


class SampledSpec(ModuleSpec):
    """Config of ``jaxslip.Sampled``: ``times``/``values`` lists, or a CSV ``file``.

    ``file`` is relative to the config's folder; ``time_column`` and ``value_column``
    name the CSV columns. The resolved config embeds the samples (and drops ``file``), so
    it is self-contained.
    """

    file: Text(optional=True) = None
    time_column: Text() = "time"
    value_column: Text() = "value"

    @classmethod
    def library_fields(cls) -> Sequence[str]:
        return [
            k
            for k in cls.model_fields
            if k not in (cls.name_key, "file", "time_column", "value_column")
        ]

    @model_validator(mode="before")
    @classmethod
    def _read_file(cls, data: Any, info: ValidationInfo) -> Any:
        if not isinstance(data, Mapping) or data.get("file") is None:
            return data
        data = dict(data)
        clash = [k for k in ("times", "values") if k in data]
        if clash:
            raise _fail_at(
                "sampled",
                [
                    ((k,), "give either 'file' or 'times' and 'values', not both", None)
                    for k in clash
                ],
            )
        file = data["file"]
        if not isinstance(file, str):
            return data  # reported by the field's own check
        cols = {
            k: data.get(k, cls.model_fields[k].default) for k in ("time_column", "value_column")
        }
        if not all(isinstance(c, str) for c in cols.values()):
            return data
        base = Path((info.context or {}).get("base_dir", "."))
        path = (base / file).resolve() if not Path(file).is_absolute() else Path(file)
        try:
            data["times"], data["values"] = read_csv_columns(path, **cols)
        except ValueError as e:
            key = getattr(e, "key", "file")
            raise _fail_at("sampled", [((key,), str(e), data.get(key))]) from None
        return data

    @model_serializer(mode="wrap")
    def _drop_file_keys(self, handler: Any) -> dict[str, Any]:
        out = handler(self)
        for k in ("file", "time_column", "value_column"):
            out.pop(k, None)
        return out


SPEC_BASES[jaxslip.Sampled] = SampledSpec


# --------------------------------------------------------------------------------------
# Common sections


class TimeConfig(StrictModel):
    """Time span and save grid.

    Attributes:
        t0: start time, s (>= 0).
        t1: end time, s (> t0).
        n_save: number of equally spaced save times on ``[t0, t1]`` (>= 2).
    """

    t0: Finite(ge=0, unit="s") = 0.0
    t1: Finite(gt=0, unit="s")
    n_save: Integer(ge=2, le=10_000_000) = 201

    @model_validator(mode="after")
    def _ordered(self) -> TimeConfig:
        if not self.t1 > self.t0:
            raise _fail_at(
                "time", [(("t1",), f"must be > t0 = {self.t0:g} s, got {self.t1:g}", self.t1)]
            )
        return self

    @property
    def dt(self) -> float:
        """Save-grid spacing, s."""
        return (self.t1 - self.t0) / (self.n_save - 1)


class _SolverBase(ModuleSpec):
    target: ClassVar = jaxslip.SolverConfig
    rename: ClassVar = {"solver": "name"}

    @model_validator(mode="after")
    def _needs_dt0(self) -> _SolverBase:
        if self.module is not None and not self.module.adaptive and self.dt0 is None:
            msg = f"required (a constant step, s) for the non-adaptive solver {self.name}"
            raise _fail_at("solver", [(("dt0",), msg, None)])
        return self

    @property
    def config(self) -> jaxslip.SolverConfig:
        """The :class:`jaxslip.SolverConfig` this section describes."""
        return self.module


# Tighter checks than the annotations give (SolverConfig checks them too, one at a time).
_SOLVER_TYPES = {
    "rtol": Finite(gt=0),
    "atol": Finite(gt=0),
    "max_steps": Integer(ge=1),
    "dt0": Finite(gt=0, unit="s", optional=True),
}


def _solver_section() -> type[_SolverBase]:
    """The ``solver`` section, derived from the fields of :class:`jaxslip.SolverConfig`.

    Every field of ``SolverConfig`` is a key with its default (``solver`` is spelled
    ``name``), so options added to the library appear here without a change.
    """
    cls = jaxslip.SolverConfig
    hints = typing.get_type_hints(cls)
    docs = _field_docs(cls)
    fields: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        key = _SolverBase.rename.get(f.name, f.name)
        ftype = _SOLVER_TYPES.get(f.name) or _field_type(hints.get(f.name, Any))
        fields[key] = (ftype, Field(f.default, description=docs.get(f.name)))
    return create_model(
        "SolverSection",
        __base__=_SolverBase,
        __doc__="The solver; builds a :class:`jaxslip.SolverConfig` (``name`` is its "
        "``solver``: a diffrax solver name such as ``Kvaerno5`` or ``Tsit5``, see "
        "``jaxslip.solver_names()``). Every other key is the ``SolverConfig`` field of the "
        "same name.",
        **fields,
    )


SolverSection = _solver_section()


class KindSolverSection(SolverSection):
    """Base of an experiment kind's ``solver`` section with the kind's own defaults
    (``defaults``, e.g. ``{"name": "Rodas5", "rtol": 1e-8}``); any key may be overridden."""

    defaults: ClassVar[dict[str, Any]] = {}

    @model_validator(mode="before")
    @classmethod
    def _kind_defaults(cls, data: Any) -> Any:
        if isinstance(data, Mapping):
            return {**cls.defaults, **data}
        return data


def _sweep_axes(v: Any) -> dict[str, list[Any]]:
    if not isinstance(v, Mapping):
        raise _fail(f"must be a mapping from dotted config paths to lists of values, got {_got(v)}")
    bad = []
    for k, vals in v.items():
        if not isinstance(k, str) or not k:
            bad.append(((str(k),), "a sweep path must be a dotted string such as model.mass", k))
        elif not isinstance(vals, list) or not vals:
            bad.append(((k,), f"must be a non-empty list of values, got {_got(vals)}", vals))
    if bad:
        raise _fail_at("sweep", bad)
    return {k: list(vals) for k, vals in v.items()}


SweepAxes = Annotated[
    dict[str, list[Any]],
    PlainValidator(_sweep_axes),
    Allowed("a mapping from dotted config paths to lists of values"),
]


def unequal_lengths(
    lengths: Mapping[str, int], prefix: tuple[str, ...], what: str
) -> list[tuple[tuple[str, ...], str, None]]:
    """Problems for the lists whose length differs from the first's (keys under ``prefix``;
    ``what`` names the lists in the message)."""
    if len(set(lengths.values())) <= 1:
        return []
    first = next(iter(lengths))
    return [
        (
            (*prefix, k),
            f"has {n} values but {first} has {lengths[first]}; {what} lists must "
            "have equal lengths",
            None,
        )
        for k, n in lengths.items()
        if n != lengths[first]
    ]


class SweepConfig(StrictModel):
    """Members of a run, solved together in one vmapped call.

    Attributes:
        grid: ``{dotted.path: [values]}``; the members are the Cartesian product.
        zip: ``{dotted.path: [values]}`` with lists of equal length, varied together.
            With both, every zip row is combined with every grid point.
    """

    grid: SweepAxes = Field(default_factory=dict)
    zip: SweepAxes = Field(default_factory=dict)

    @model_validator(mode="after")
    def _consistent(self) -> SweepConfig:
        problems = []
        for p in sorted(set(self.grid) & set(self.zip)):
            problems.append((("zip", p), "is also in grid; sweep each path once", None))
        problems += unequal_lengths({p: len(v) for p, v in self.zip.items()}, ("zip",), "zip")
        if problems:
            raise _fail_at("sweep", problems)
        return self

    def axes(self) -> list[tuple[str, str]]:
        """``(mode, path)`` of every swept path, grid first."""
        return [("grid", p) for p in self.grid] + [("zip", p) for p in self.zip]

    def n_members(self) -> int:
        """The number of members (grid points x zip rows), without building them."""
        n = math.prod(len(v) for v in self.grid.values())
        if self.zip:
            n *= len(next(iter(self.zip.values())))
        return n

    def combinations(self) -> list[dict[str, int]]:
        """Per member, the index into each path's value list."""
        grid = list(itertools.product(*(range(len(v)) for v in self.grid.values())))
        n_zip = len(next(iter(self.zip.values()))) if self.zip else 1
        out = []
        for g in grid:
            for j in range(n_zip):
                idx = dict(zip(self.grid, g, strict=True))
                idx.update({p: j for p in self.zip})
                out.append(idx)
        return out


class OutputConfig(StrictModel):
    """What the run writes besides the data.

    Attributes:
        plots: names of the experiment kind's plots to draw (null: its defaults;
            ``[]``: none). Each is written as ``NAME.png``.
        dpi: resolution of the PNG plots.
    """

    plots: list[Text()] | None = None
    dpi: Integer(ge=20, le=1200) = 150


class StateSpec(StrictModel):
    """Base of initial-state sections: one finite number per state entry."""

    def vector(self) -> np.ndarray:
        """The state as a float64 vector, in the model's state order."""
        return np.array([getattr(self, k) for k in type(self).model_fields], dtype=np.float64)


@functools.cache
def state_spec(vehicle: type) -> type[StateSpec]:
    """Initial-state section of a vehicle model: ``{state_name: value}``, default 0."""
    units = getattr(vehicle, "state_units", ("",) * len(vehicle.state_names))
    fields = {
        name: (Finite(unit=unit), Field(0.0, description=f"initial {name}, {unit}"))
        for name, unit in zip(vehicle.state_names, units, strict=True)
    }
    return create_model(f"{vehicle.__name__}State", __base__=StateSpec, **fields)


class ExperimentConfig(StrictModel):
    """Keys common to every experiment kind; each kind subclasses it with its own sections.

    Attributes:
        name: the run's name (used in summaries and plot titles).
        description: free text.
        experiment: the experiment kind (see ``jaxslip validate --help``).
        time: :class:`TimeConfig`.
        solver: :class:`SolverSection`.
        sweep: :class:`SweepConfig`, or null for a single member.
        output: :class:`OutputConfig`.
    """

    plot_names: ClassVar[tuple[str, ...]] = ()
    default_plots: ClassVar[tuple[str, ...]] = ()
    unused_keys: ClassVar[dict[str, str]] = {}
    """Common keys a kind does not use, with why: given, they are refused (null is the same
    as leaving them out)."""

    name: Text()
    description: Text() = ""
    experiment: Text()
    time: TimeConfig
    solver: SolverSection = Field(default_factory=SolverSection)
    sweep: SweepConfig | None = None
    output: OutputConfig = Field(default_factory=OutputConfig, validate_default=True)

    @model_validator(mode="before")
    @classmethod
    def _refuse_unused(cls, data: Any) -> Any:
        if isinstance(data, Mapping) and cls.unused_keys:
            kind = data.get("experiment")
            bad = [
                ((k,), f"not used by experiment {kind}: {why}; remove it", data[k])
                for k, why in cls.unused_keys.items()
                if data.get(k) is not None
            ]
            if bad:
                raise _fail_at(cls.__name__, bad)
            data = {k: v for k, v in data.items() if not (k in cls.unused_keys and v is None)}
        return data

    @field_validator("output", mode="after")
    @classmethod
    def _known_plots(cls, v: OutputConfig) -> OutputConfig:
        if v.plots is None:
            return v.model_copy(update={"plots": list(cls.default_plots)})
        allowed = ", ".join(cls.plot_names) or "(none)"
        bad = [
            (("plots", i), f"unknown plot {p!r}; allowed: {allowed}", p)
            for i, p in enumerate(v.plots)
            if p not in cls.plot_names
        ]
        if bad:
            raise _fail_at("output", bad)
        return v


# --------------------------------------------------------------------------------------
# From pydantic errors to problems


def _field_model(field: Any, raw: Any) -> type[BaseModel] | None:
    for meta in field.metadata:
        if isinstance(meta, RegistryRef):
            return meta.spec_for(raw)
    ann = field.annotation
    for cand in (ann, *typing.get_args(ann)):
        if isinstance(cand, type) and issubclass(cand, BaseModel):
            return cand
    return None


def model_at(root: type[BaseModel], raw: Any, loc: Sequence[str | int]) -> type[BaseModel] | None:
    """The config model class at ``loc`` (``None`` if ``loc`` is not a section)."""
    cls: type[BaseModel] | None = root
    node = raw
    for part in loc:
        if cls is None or not isinstance(part, str) or part not in cls.model_fields:
            return None
        node = node.get(part) if isinstance(node, Mapping) else None
        cls = _field_model(cls.model_fields[part], node)
    return cls


def _allowed_of(field: Any) -> str | None:
    for meta in field.metadata:
        if isinstance(meta, Allowed):
            return meta.text
    return None


def _describe_keys(cls: type[BaseModel]) -> str:
    return ", ".join(cls.model_fields)


def problems_from_validation_error(
    err: ValidationError, root: type[BaseModel], raw: Any
) -> list[Problem]:
    """One :class:`Problem` per pydantic error, with the allowed keys or values."""
    problems = []
    for e in err.errors(include_url=False):
        loc = tuple(e["loc"])
        kind = e["type"]
        if kind == "extra_forbidden":
            parent = model_at(root, raw, loc[:-1])
            allowed = _describe_keys(parent) if parent else "?"
            msg = f"unknown key {loc[-1]!r}; allowed keys: {allowed}"
        elif kind == "missing":
            parent = model_at(root, raw, loc[:-1])
            field = parent.model_fields.get(loc[-1]) if parent else None
            what = _allowed_of(field) if field is not None else None
            desc = field.description if field is not None else None
            msg = "missing required key" + "".join(
                f"; {x}" for x in (f"expected {what}" if what else None, desc) if x
            )
        elif kind in ("model_type", "model_attributes_type", "dict_type"):
            cls = model_at(root, raw, loc)
            keys = f" with keys: {_describe_keys(cls)}" if cls is not None else ""
            msg = f"must be a mapping{keys}, got {_got(e.get('input'))}"
        elif kind == "literal_error":
            expected = (e.get("ctx") or {}).get("expected", "")
            msg = f"must be {expected}, got {_got(e.get('input'))}"
        elif kind == "list_type":
            msg = f"must be a list, got {_got(e.get('input'))}"
        elif kind == "config":
            msg = e["msg"]
        else:
            msg = f"{e['msg']}, got {_got(e.get('input'))}"
        problems.append(Problem(loc, msg))
    return problems


# --------------------------------------------------------------------------------------
# Whole configs and their sweeps


@dataclasses.dataclass
class Member:
    """One member of a run: a fully validated config with its swept values.

    Attributes:
        index: position along the ``member`` axis.
        values: swept path -> value for this member (empty without a sweep).
        config: the member's validated config (its ``sweep`` is ``None``).
    """

    index: int
    values: dict[str, Any]
    config: ExperimentConfig


@dataclasses.dataclass
class Plan:
    """A validated config, ready to run.

    Attributes:
        experiment: the experiment kind.
        config: the validated base config (defaults filled in, sweep included).
        raw: the config as read from YAML.
        members: one per sweep point (one if there is no sweep).
        sweep_paths: the swept dotted paths, in member-axis order.
        coord_names: swept path -> coordinate name in the data (its shortest unique
            suffix, e.g. ``mu_peak``).
        source: the config file (``None`` for an in-memory config).
        base_dir: folder that relative file names in the config refer to.
        lines: key path -> line in the config file.
    """

    experiment: Experiment
    config: ExperimentConfig
    raw: dict[str, Any]
    members: list[Member]
    sweep_paths: list[str]
    coord_names: dict[str, str]
    source: Path | None = None
    base_dir: Path = Path(".")
    lines: dict[tuple, int] = dataclasses.field(default_factory=dict)

    def label(self, member: Member) -> str:
        """Legend label of a member, e.g. ``"mu_peak = 0.3"``."""
        if not member.values:
            return self.config.name
        return ", ".join(f"{self.coord_names[p]} = {_short(v)}" for p, v in member.values.items())

    def resolved(self) -> dict[str, Any]:
        """The fully defaulted config, as plain data."""
        data = self.config.model_dump(mode="python")
        common = list(ExperimentConfig.model_fields)
        own = [k for k in data if k not in common]
        order = [*common[:3], *own, *common[3:]]  # name, description, experiment first
        return {k: data[k] for k in order if k in data}

    def error(self, problems: Sequence[Problem]) -> ConfigError:
        """A :class:`ConfigError` located in this plan's file (for checks after validation)."""
        file = str(self.source) if self.source else None
        return ConfigError(problems, file).with_lines(self.lines, file)


def _short(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def coordinate_names(paths: Sequence[str], reserved: set[str]) -> dict[str, str]:
    """Shortest dotted suffix of each path that is unique and not in ``reserved``."""
    out: dict[str, str] = {}
    for p in paths:
        parts = p.split(".")
        for k in range(1, len(parts) + 1):
            name = ".".join(parts[-k:])
            others = [q for q in paths if q != p and (q == name or q.endswith("." + name))]
            if not others and name not in reserved:
                break
        out[p] = name
    return out


class ExecutorConfig(StrictModel):
    """How an experiment's fan-out runs: a sweep's chunks, a diagnosis's candidate fits.
    It does not change the numbers, so it is not part of a sweep store's identity: a run
    may be resumed with another executor.

    Attributes:
        kind: ``in_process`` (one chunk after another in this process), ``processes``
            (``workers`` local processes, :class:`jaxslip.simulation.sweeps.ProcessExecutor`) or
            ``dask`` (tasks of a ``dask.distributed`` cluster, whose workers write a
            sweep's chunks into the store themselves,
            :class:`jaxslip.simulation.sweeps.DaskExecutor`; needs ``pip install "jaxslip[dask]"``).
        address: ``dask`` only: ``local`` (start a local cluster of ``workers`` worker
            processes; the default) or a scheduler address such as ``tcp://10.0.0.5:8786``
            (its workers must see the output directory).
        workers: worker processes of ``processes`` and of a local ``dask`` cluster.
    """

    kind: Text(choices=("in_process", "processes", "dask")) = "in_process"
    address: Text(optional=True) = None
    workers: Integer(ge=1, le=4096) = 2

    @model_validator(mode="after")
    def _address(self) -> ExecutorConfig:
        a = self.address
        if a is None:
            return self
        if self.kind != "dask":
            why = f"is only for kind: dask (kind is {self.kind}); remove it"
        elif a != "local" and "://" not in a:
            why = f"must be local or a scheduler address such as tcp://host:8786, got {a!r}"
        else:
            return self
        raise _fail_at("executor", [(("address",), why, a)])

    def make(self) -> jaxslip.simulation.sweeps.AbstractExecutor | None:
        """The executor (``None``: the sweep's in-process default)."""
        if self.kind == "processes":
            return jaxslip.simulation.sweeps.ProcessExecutor(self.workers)
        if self.kind == "dask":
            return jaxslip.simulation.sweeps.DaskExecutor(
                self.address or "local", n_workers=self.workers
            )
        return None
