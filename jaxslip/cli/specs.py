"""Library modules built from config sections: :class:`ModuleSpec`, a pydantic model that
builds a library module once its fields are valid; :func:`module_spec`, which derives a
spec *generically* from any module's dataclass fields, so every curve in
``jaxslip.TRACTION_CURVES`` and every signal in ``jaxslip.SIGNALS`` is configurable by
name (:func:`registry_field`) without touching this layer; and ``Sampled`` signals read
from CSV files (:class:`SampledSpec`)."""

from __future__ import annotations

import dataclasses
import functools
import inspect
import re
import typing
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from jaxtyping import AbstractArray
from pydantic import (
    Field,
    PlainValidator,
    PrivateAttr,
    SerializeAsAny,
    ValidationError,
    ValidationInfo,
    create_model,
    model_serializer,
    model_validator,
)

import jaxslip
from jaxslip.cli.fields import (
    Allowed,
    Finite,
    FiniteList,
    Flag,
    Integer,
    StrictModel,
    Text,
    _fail,
    _fail_at,
    _got,
)

__all__ = [
    "ModuleSpec",
    "RegistryRef",
    "SPEC_BASES",
    "SampledSpec",
    "module_spec",
    "read_csv_columns",
    "registry_field",
]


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
            return Integer(optional=optional)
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
