"""Planning a run: a whole config validated, its sweep expanded into members.

:func:`validate_config` validates a config (read from YAML) against its experiment kind's
schema (:mod:`jaxslip.cli.config`), expands its sweep into members, validates every member
and collects *all* problems into one :class:`~jaxslip.cli.errors.ConfigError`, and returns
a :class:`~jaxslip.cli.config.Plan`. It is the one module that looks the kinds up
(:data:`jaxslip.cli.experiments.EXPERIMENTS`), so the schema below it imports no kind.
"""

from __future__ import annotations

import contextlib
import copy
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from jaxslip.cli.config import (
    ExperimentConfig,
    Member,
    Plan,
    SweepConfig,
    TimeConfig,
    _describe_keys,
    _field_model,
    _short,
    coordinate_names,
    model_at,
    problems_from_validation_error,
)
from jaxslip.cli.data import DATA_OVERRIDE, DataFile
from jaxslip.cli.errors import ConfigError, Loc, Problem, UsageError
from jaxslip.cli.experiments import EXPERIMENTS
from jaxslip.cli.experiments.base import Experiment
from jaxslip.cli.fields import _got
from jaxslip.cli.specs import RegistryRef, SampledSpec
from jaxslip.io.limits import MEMBER_OVERHEAD_BYTES, limit

__all__ = ["validate_config"]


def _check_sweep_path(
    root: type[BaseModel], raw: Any, loc: Loc, path: str, sweepable: Sequence[str]
) -> Problem | None:
    parts = path.split(".")
    if not all(p.isidentifier() for p in parts):
        return Problem(loc, f"{path!r} is not a dotted path of config keys (e.g. model.mass)")
    if parts[0] not in sweepable:
        return Problem(
            loc,
            f"{parts[0]!r} cannot be swept: the members share one solve; sweepable "
            f"sections: {', '.join(sweepable)}",
        )
    cls: type[BaseModel] | None = root
    node = raw
    for i, part in enumerate(parts):
        if cls is None:
            where = ".".join(parts[:i])
            return Problem(loc, f"unknown sweep path {path!r}: {where} has no sub-keys")
        if part not in cls.model_fields:
            where = ".".join(parts[:i]) or "the config"
            return Problem(
                loc,
                f"unknown sweep path {path!r}: {where} has no key {part!r}; "
                f"allowed keys: {_describe_keys(cls)}",
            )
        node = node.get(part) if isinstance(node, Mapping) else None
        field = cls.model_fields[part]
        nxt = _field_model(field, node)
        if nxt is None and any(isinstance(m, RegistryRef) for m in field.metadata):
            return None  # unknown registry name: reported where it is written
        cls = nxt
    return None


def _set_path(data: dict[str, Any], parts: Sequence[str], value: Any) -> None:
    """Set ``data[a][b]... = value``, creating missing parents. A parent that is given but
    is no mapping (``model: 5``) is left as it is, for the validation to report."""
    node = data
    for part in parts[:-1]:
        if part not in node:
            node[part] = {}
        child = node[part]
        if not isinstance(child, dict):
            return
        node = child
    node[parts[-1]] = copy.deepcopy(value)


def _has_path(data: Mapping[str, Any], parts: Sequence[str]) -> bool:
    node: Any = data
    for part in parts:
        if not isinstance(node, Mapping) or part not in node:
            return False
        node = node[part]
    return True


def _member_problems(
    problems: list[Problem], where: dict[str, tuple[str, int]], label: str
) -> list[Problem]:
    """Relocate a member's problems: at a swept path -> at that sweep value."""
    out = []
    for p in problems:
        for path, (mode, i) in where.items():
            parts = tuple(path.split("."))
            if tuple(p.loc[: len(parts)]) == parts:
                out.append(Problem(("sweep", mode, path, i, *p.loc[len(parts) :]), p.message))
                break
        else:
            out.append(Problem(p.loc, f"{p.message} (in sweep member {label})"))
    return out


def _reads_data(root: type[BaseModel]) -> bool:
    """Whether a kind's config has a ``data:`` section that ``--data`` can replace."""
    field = root.model_fields.get("data")
    ann = field.annotation if field is not None else None
    return isinstance(ann, type) and issubclass(ann, DataFile)


def _memory_problem(
    experiment: Experiment, config: ExperimentConfig, n_members: int, swept: bool
) -> Problem | None:
    """A problem if the members' estimated memory is over ``JAXSLIP_MAX_MEMORY_MB``."""
    per_save = experiment.stored_values_per_save(config, n_members)
    n_save = int(getattr(getattr(config, "time", None), "n_save", 0) or 0)
    estimate = n_members * (MEMBER_OVERHEAD_BYTES + n_save * per_save * 8)
    lim = limit("memory_bytes")
    if estimate <= lim.value():
        return None
    mb = estimate / (1024 * 1024)
    return Problem(
        ("sweep",) if swept else ("time", "n_save"),
        f"the run needs an estimated {mb:,.0f} MB ({n_members} member"
        f"{'s' * (n_members != 1)} x (32 KiB + {n_save} saves x {per_save} values x 8 bytes)), "
        f"more than the {lim.shown()} allowed ({lim.hint()})",
    )


def _sampled_signals(config: BaseModel) -> list[tuple[Loc, SampledSpec]]:
    """Every sampled signal in a validated config, with its location."""
    out: list[tuple[Loc, SampledSpec]] = []
    stack: list[tuple[Any, Loc]] = [(config, ())]
    while stack:
        obj, loc = stack.pop()
        if isinstance(obj, SampledSpec):
            out.append((loc, obj))
        elif isinstance(obj, BaseModel):
            for name in type(obj).model_fields:
                stack.append((getattr(obj, name, None), (*loc, name)))
        elif isinstance(obj, list | tuple):
            stack.extend((x, (*loc, i)) for i, x in enumerate(obj))
        elif isinstance(obj, Mapping):
            stack.extend((x, (*loc, k)) for k, x in obj.items() if isinstance(k, str))
    return sorted(out, key=lambda item: [str(x) for x in item[0]])


def _sampled_span_problems(config: ExperimentConfig) -> list[Problem]:
    """A problem for each sampled signal whose samples do not cover the run's
    ``[time.t0, time.t1]`` (outside its samples a signal is held at its end values, so a
    signal given on another span is almost certainly a mistake). Only for kinds whose
    ``time`` section sets the span of the run."""
    if "time" in type(config).unused_keys or not isinstance(config.time, TimeConfig):
        return []
    t0, t1 = config.time.t0, config.time.t1
    tol = 1e-9 * max(1.0, abs(t0), abs(t1))
    out = []
    for loc, spec in _sampled_signals(config):
        times = getattr(spec, "times", None)
        if not isinstance(times, list) or len(times) < 2:
            continue
        a, b = float(times[0]), float(times[-1])
        if a <= t0 + tol and b >= t1 - tol:
            continue
        where = (*loc, "file") if spec.file is not None else (*loc, "times")
        out.append(
            Problem(
                where,
                f"the samples span [{a:g}, {b:g}] s but the run spans [{t0:g}, {t1:g}] s "
                "(time.t0, time.t1); give samples over the whole run (outside its samples "
                "the signal is held at its end values)",
            )
        )
    return out


def validate_config(
    raw: Any,
    *,
    source: Path | str | None = None,
    lines: Mapping[tuple, int] | None = None,
    base_dir: Path | str | None = None,
    progress: Callable[[Sequence[Any]], Any] | None = None,
    data_override: Path | str | None = None,
) -> Plan:
    """Validate a config (as read from YAML), expand its sweep and validate every member.

    Arguments:
        raw: the config data.
        source: the file it came from (for messages).
        lines: key path -> line, from :func:`jaxslip.cli.yaml_loader.load_yaml`.
        base_dir: folder for relative file names (default: the source's folder).
        progress: wraps the loop over sweep members (e.g. a tqdm bar).
        data_override: a data file replacing the config's ``data.file`` (``jaxslip run
            --data``), resolved against the current folder; only for kinds whose ``data``
            section is a :class:`~jaxslip.cli.data.DataFile`.

    Returns:
        A :class:`Plan`.

    Raises:
        ConfigError: listing every problem found, each with its dotted path.
        UsageError: ``data_override`` for a kind that reads no data file.
    """
    source = Path(source) if source is not None else None
    base = Path(base_dir) if base_dir is not None else (source.parent if source else Path("."))
    lines = dict(lines or {})
    file = str(source) if source else None

    def fail(problems: list[Problem]) -> ConfigError:
        return ConfigError(problems, file).with_lines(lines, file)

    if not isinstance(raw, Mapping):
        # What the file holds is not shown: it may be any file (a config is named freely).
        if raw is None:
            got = "an empty file"
        elif isinstance(raw, list):
            got = "a list"
        elif isinstance(raw, str):
            got = "a string (is this a YAML file?)"
        else:  # a number or true/false: short, and no secret
            got = _got(raw)
        raise fail([Problem((), f"a config must be a mapping of sections, got {got}")])
    kinds = ", ".join(EXPERIMENTS.names())
    kind = raw.get("experiment")
    if kind is None:
        raise fail(
            [Problem(("experiment",), f"missing required key; the experiment kind: {kinds}")]
        )
    if not isinstance(kind, str) or kind not in EXPERIMENTS:
        raise fail(
            [Problem(("experiment",), f"unknown experiment kind {_got(kind)}; allowed: {kinds}")]
        )
    experiment = EXPERIMENTS[kind]()
    root = experiment.Config
    context: dict[str, Any] = {"base_dir": base}
    if data_override is not None:
        if not _reads_data(root):
            readers = ", ".join(n for n, e in EXPERIMENTS.items() if _reads_data(e.Config))
            raise UsageError(
                f"--data {data_override}: experiment kind {kind!r} reads no data file "
                f"(kinds with a `data:` section: {readers or 'none'})"
            )
        context[DATA_OVERRIDE] = Path(data_override).resolve()
        if not isinstance(raw.get("data"), Mapping):
            # The file comes from the command line; the section's other keys keep defaults.
            raw = {**raw, "data": {}}

    # The sweep section on its own first: its paths and values shape everything else.
    problems: list[Problem] = []
    sweep: SweepConfig | None = None
    if isinstance(raw.get("sweep"), Mapping):
        # The kind's own sweep section (a subclass of SweepConfig may add keys).
        sweep_cls = model_at(root, raw, ("sweep",)) or SweepConfig
        with contextlib.suppress(ValidationError):  # reported by the full validation below
            sweep = sweep_cls.model_validate(raw["sweep"])
        for mode in ("grid", "zip"):
            axes_raw = raw["sweep"].get(mode)
            for path in axes_raw if isinstance(axes_raw, Mapping) else ():
                if isinstance(path, str) and path:
                    loc = ("sweep", mode, path)
                    p = _check_sweep_path(root, raw, loc, path, experiment.sweepable)
                    if p is not None:
                        problems.append(p)
                        sweep = None
    axes = sweep.axes() if sweep is not None else []
    all_values = {**sweep.grid, **sweep.zip} if sweep is not None else {}
    n_members = sweep.n_members() if axes else 1
    if n_members > limit("members").value():
        sizes = " x ".join(str(len(v)) for v in sweep.grid.values())
        if sweep.zip:
            rows = f"{len(next(iter(sweep.zip.values())))} zip rows"
            sizes = f"{sizes} grid points x {rows}" if sizes else rows
        raise fail(
            [
                Problem(
                    ("sweep",),
                    f"{n_members} members ({sizes}), more than the {limit('members').shown()} "
                    f"allowed ({limit('members').hint()})",
                )
            ]
        )

    # The base config; a swept key it leaves out takes its first swept value.
    base_raw = copy.deepcopy(dict(raw))
    for _, path in axes:
        if not _has_path(base_raw, path.split(".")):
            _set_path(base_raw, path.split("."), all_values[path][0])
    config = None
    try:
        config = root.model_validate(base_raw, context=context)
    except ValidationError as e:
        problems += problems_from_validation_error(e, root, base_raw)
    if config is not None:
        estimate = _memory_problem(experiment, config, n_members, bool(axes))
        if estimate is not None:
            raise fail([estimate])
        problems += _sampled_span_problems(config)
    base_problems = {(tuple(p.loc), p.message) for p in problems}

    # Every member, validated on its own (also when the base config has problems, so
    # that the swept values are checked too); members' problems are located at the
    # swept value that caused them where possible.
    paths = [p for _, p in axes]
    reserved = experiment.reserved_names(config) if config is not None else set()
    coord_names = coordinate_names(paths, reserved)
    member_raw = {k: v for k, v in base_raw.items() if k != "sweep"}
    members: list[Member] = []
    if not axes and config is not None:
        members.append(Member(0, {}, config.model_copy(update={"sweep": None})))
    combos = sweep.combinations() if axes else []
    mode_of = {p: m for m, p in axes}
    # A swept value below a sampled signal: each member's samples are checked too.
    sampled_at = [loc for loc, _ in _sampled_signals(config)] if config is not None else []
    sampled_swept = any(tuple(p.split("."))[: len(loc)] == loc for p in paths for loc in sampled_at)

    def _label(values: Mapping[str, Any]) -> str:
        return ", ".join(f"{coord_names[p]}={_short(v)}" for p, v in values.items())

    for k, idx in enumerate(progress(combos) if progress else combos):
        values = {p: all_values[p][i] for p, i in idx.items()}
        data = copy.deepcopy(member_raw)
        for p, v in values.items():
            _set_path(data, p.split("."), v)
        try:
            member = Member(k, values, root.model_validate(data, context=context))
            members.append(member)
            if sampled_swept:
                spans = _sampled_span_problems(member.config)
                spans = [p for p in spans if (tuple(p.loc), p.message) not in base_problems]
                problems += [
                    Problem(p.loc, f"{p.message} (in sweep member {_label(values)})") for p in spans
                ]
        except ValidationError as e:
            label = _label(values)
            where = {p: (mode_of[p], i) for p, i in idx.items()}
            found = problems_from_validation_error(e, root, data)
            found = [p for p in found if (tuple(p.loc), p.message) not in base_problems]
            problems += _member_problems(found, where, label)
    if problems or config is None:
        raise fail(problems)
    return Plan(
        experiment=experiment,
        config=config,
        raw=dict(raw),
        members=members,
        sweep_paths=paths,
        coord_names=coord_names,
        source=source,
        base_dir=base,
        lines=lines,
    )
