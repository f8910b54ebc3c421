"""Validating configs into library modules.

A config is a YAML mapping validated by pydantic models (``extra="forbid"`` everywhere)
*and* turned into jaxslip modules during validation, so that the module's own checks
(``__check_init__``) run before anything is solved and their errors land on the right
dotted path too. The pieces:

* scalar field types with one clear message per problem: :mod:`jaxslip.cli.fields`;
* library modules built from sections, derived generically from the modules' dataclass
  fields: :mod:`jaxslip.cli.specs`;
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
import itertools
import math
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, ClassVar

import numpy as np
from pydantic import (
    BaseModel,
    Field,
    PlainValidator,
    ValidationError,
    create_model,
    field_validator,
    model_validator,
)

import jaxslip
from jaxslip.cli.errors import ConfigError, Problem
from jaxslip.cli.fields import (
    Allowed,
    Finite,
    Integer,
    StrictModel,
    Text,
    _fail,
    _fail_at,
    _got,
)
from jaxslip.cli.specs import (
    ModuleSpec,
    RegistryRef,
    _field_docs,
    _field_type,
)

if TYPE_CHECKING:
    from jaxslip.cli.experiments.base import Experiment

__all__ = [
    "ExperimentConfig",
    "Member",
    "OutputConfig",
    "Plan",
    "SolverSection",
    "StateSpec",
    "SweepConfig",
    "TimeConfig",
    "problems_from_validation_error",
    "state_spec",
]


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


PLOT_FORMATS = ("png", "svg", "pdf")
"""The file formats of plots (``output.format``)."""


class OutputConfig(StrictModel):
    """What the run writes besides the data.

    Attributes:
        plots: names of the experiment kind's plots to draw (null: its defaults;
            ``[]``: none). Each is written as ``NAME.FORMAT``.
        dpi: resolution of raster plots (PNG), dots per inch.
        format: ``png`` (default), ``svg`` or ``pdf`` (vector, for papers).
    """

    plots: list[Text()] | None = None
    dpi: Integer(ge=20, le=1200) = 150
    format: Text(choices=PLOT_FORMATS) = "png"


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
        experiment: the experiment kind (``jaxslip list kinds``).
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

    def sweep_coords(self) -> dict[str, Any]:
        """The swept values as dataset coordinates along ``member``: ``{coordinate name:
        ("member", values, {"config_path": path})}``; numbers as floats, anything else as
        text."""
        out: dict[str, Any] = {}
        for path in self.sweep_paths:
            values = [m.values[path] for m in self.members]
            if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
                arr = np.asarray(values, dtype=np.float64)
            else:
                arr = np.asarray([str(v) for v in values])
            out[self.coord_names[path]] = ("member", arr, {"config_path": path})
        return out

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
            (``workers`` local processes, :class:`jaxslip.simulation.executors.ProcessExecutor`) or
            ``dask`` (tasks of a ``dask.distributed`` cluster, whose workers write a
            sweep's chunks into the store themselves,
            :class:`jaxslip.simulation.executors.DaskExecutor`; needs
            ``pip install "jaxslip[dask]"``).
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

    def make(self) -> jaxslip.simulation.executors.AbstractExecutor | None:
        """The executor (``None``: the sweep's in-process default)."""
        if self.kind == "processes":
            return jaxslip.simulation.executors.ProcessExecutor(self.workers)
        if self.kind == "dask":
            return jaxslip.simulation.executors.DaskExecutor(
                self.address or "local", n_workers=self.workers
            )
        return None
