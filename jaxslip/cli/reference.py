"""What a config may say, read from the pydantic schemas themselves.

:func:`keys_of` describes one section (every key: allowed values with units, default,
description); :func:`catalogue` lists the names a config can pick (experiment kinds,
traction curves, signals, controllers, references, vehicles, effects, solvers) for
``jaxslip list``; :func:`config_reference` writes the whole config reference as Markdown
for the documentation. Nothing here is written by hand twice: the schemas that validate
a config are the ones described.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Callable
from typing import Any

from pydantic import BaseModel

__all__ = ["Key", "LISTS", "catalogue", "config_reference", "format_catalogue", "keys_of"]


@dataclasses.dataclass(frozen=True)
class Key:
    """One key of a config section."""

    name: str
    allowed: str
    default: str
    description: str
    section: type[BaseModel] | None = None  # the nested section's schema, if any


def _plain(v: Any) -> str:
    if isinstance(v, BaseModel):
        return "{...}"
    if isinstance(v, dict | list) and not v:
        return repr(v)
    if isinstance(v, float):
        return f"{v:g}"
    if v is None:
        return "null"
    if isinstance(v, bool):
        return str(v).lower()
    return repr(v) if isinstance(v, str) else str(v)


def _type_text(annotation: Any) -> str:
    from jaxslip.cli.fields import Allowed

    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is typing.Annotated:
        for meta in annotation.__metadata__:
            if isinstance(meta, Allowed):
                return meta.text
        return _type_text(args[0])
    if origin is typing.Literal:
        return "one of: " + ", ".join(str(a) for a in args)
    if origin in (list, tuple):
        return f"a list of {_type_text(args[0])}" if args else "a list"
    if origin is dict:
        return (
            f"a mapping of {_type_text(args[0])} to {_type_text(args[1])}" if args else "a mapping"
        )
    if args:  # a union
        parts = ["null" if a is type(None) else _type_text(a) for a in args]
        return " or ".join(dict.fromkeys(parts))
    if isinstance(annotation, type):
        if issubclass(annotation, BaseModel):
            return "a mapping (section)"
        names = {str: "a string", bool: "true or false", int: "an integer", float: "a number"}
        return names.get(annotation, annotation.__name__)
    return str(annotation)


def _paragraph(obj: Any) -> str:
    """The first paragraph of a docstring, on one line."""
    text = (obj.__doc__ or "").strip().split("\n\n")[0]
    return " ".join(text.split())


def keys_of(cls: type[BaseModel]) -> list[Key]:
    """Every key of the config section ``cls``: allowed values, default, description."""
    from jaxslip.cli.config import _allowed_of, _field_model
    from jaxslip.cli.specs import _field_docs

    docs: dict[str, str] = {}  # the sections' docstrings, where a field has no description
    for base in reversed(cls.__mro__):
        if isinstance(base, type) and issubclass(base, BaseModel) and "__doc__" in vars(base):
            docs.update(_field_docs(base))
    out = []
    for name, f in cls.model_fields.items():
        if f.exclude:
            continue
        allowed = _allowed_of(f) or _type_text(f.annotation)
        if f.is_required():
            default = "required"
        else:
            default = _plain(f.get_default(call_default_factory=True))
        section = _field_model(f, {})
        text = " ".join((f.description or docs.get(name, "")).split())
        out.append(Key(name, allowed, default, text, section))
    return out


def _doc(obj: Any) -> str:
    return ((obj.__doc__ or "").strip().splitlines() or [""])[0]


def _registry_entries(registry: Any, key: str) -> list[dict[str, Any]]:
    from jaxslip.cli.specs import module_spec

    return [
        {
            "name": name,
            "summary": _doc(cls),
            "keys": keys_of(module_spec(cls, key, name))[1:],  # the name key itself first
        }
        for name, cls in registry.items()
    ]


def _kinds() -> list[dict[str, Any]]:
    from jaxslip.cli.experiments import EXPERIMENTS

    return [
        {"name": name, "summary": _doc(exp), "plots": list(exp.plots)}
        for name, exp in EXPERIMENTS.items()
    ]


def _curves() -> list[dict[str, Any]]:
    import jaxslip

    return _registry_entries(jaxslip.TRACTION_CURVES, "model")


def _signals() -> list[dict[str, Any]]:
    import jaxslip

    return _registry_entries(jaxslip.SIGNALS, "signal")


def _references() -> list[dict[str, Any]]:
    import jaxslip

    return _registry_entries(jaxslip.REFERENCES, "path")


def _controllers() -> list[dict[str, Any]]:
    from jaxslip.cli.experiments.closed_loop import ControllerConfig

    return [
        {
            "name": "controller",
            "summary": _doc(ControllerConfig) + " (the `controller` section of robot, tune_gains)",
            "keys": keys_of(ControllerConfig),
        }
    ]


def _vehicles() -> list[dict[str, Any]]:
    from jaxslip.cli.experiments.closed_loop import RobotModelConfig
    from jaxslip.cli.experiments.loader import LoaderMachineConfig
    from jaxslip.cli.experiments.single_wheel import SingleWheelModelConfig

    sections = [
        ("single_wheel", SingleWheelModelConfig, "`model` of single_wheel, fit_dynamics"),
        ("omni_robot", RobotModelConfig, "`model` of robot, tune_gains, fit_dynamics"),
        ("backhoe_loader", LoaderMachineConfig, "`machine` of the loader kinds"),
    ]
    return [
        {"name": name, "summary": f"{_doc(cls)} ({where})", "keys": keys_of(cls)}
        for name, cls, where in sections
    ]


def _effects() -> list[dict[str, Any]]:
    from jaxslip.vehicles.effects import list_effects

    return [
        {
            "name": e["id"],
            "summary": f"{e['description']} ({e['kind']})",
            "keys": [Key(p, "", "", what) for p, what in e["parameters"].items()],
        }
        for e in list_effects()
    ]


def _solvers() -> list[dict[str, Any]]:
    import jaxslip
    from jaxslip.cli.config import SolverSection

    keys = [k for k in keys_of(SolverSection) if k.name != "name"]
    section = {"name": "(every solver)", "summary": "the keys of the solver section", "keys": keys}
    return [section] + [{"name": n, "summary": f"diffrax.{n}"} for n in jaxslip.solver_names()]


LISTS: dict[str, tuple[str, Callable[[], list[dict[str, Any]]]]] = {
    "kinds": ("experiment kinds (experiment: NAME)", _kinds),
    "curves": ("traction curves ({model: NAME, KEY: VALUE, ...})", _curves),
    "signals": ("input signals ({signal: NAME, KEY: VALUE, ...})", _signals),
    "controllers": ("control laws (controller: {law: pid | model_based, ...})", _controllers),
    "references": ("reference paths ({path: NAME, KEY: VALUE, ...})", _references),
    "vehicles": ("vehicle model sections and their keys", _vehicles),
    "effects": ("physical effects (diagnose: candidates)", _effects),
    "solvers": ("ODE solvers (solver: {name: NAME, ...}; the keys of every solver)", _solvers),
}
"""What ``jaxslip list`` lists: name -> (title, the function that lists it)."""


def catalogue(what: str) -> list[dict[str, Any]]:
    """The entries of one list of :data:`LISTS` (``name``, ``summary``, ``keys``, ...)."""
    return LISTS[what][1]()


def format_catalogue(what: str, entries: list[dict[str, Any]], width: int = 96) -> str:
    """Plain text of :func:`catalogue`: one block per entry, one line per key."""
    import textwrap

    lines = [LISTS[what][0] + ":"]
    for e in entries:
        head = f"{e['name']:<24} {e['summary']}"
        if e.get("plots") is not None:
            head += f" (plots: {', '.join(e['plots']) or 'none'})"
        lines += textwrap.wrap(head, width, initial_indent="  ", subsequent_indent=" " * 27)
        for k in e.get("keys", []):
            default = {"": "", "required": "required"}.get(k.default, f"default {k.default}")
            bits = [b for b in (k.allowed, default) if b]
            text = f"{k.name}: {k.description}" + (f" [{'; '.join(bits)}]" if bits else "")
            lines += textwrap.wrap(text, width, initial_indent="      ", subsequent_indent=" " * 8)
    return "\n".join(lines) + "\n"


def _md(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _section_md(cls: type[BaseModel], path: str, seen: dict[type, str], out: list[str]) -> None:
    out += [
        f"#### `{path}`",
        "",
        _md(_paragraph(cls)),
        "",
        "| key | allowed | default | description |",
        "|---|---|---|---|",
    ]
    nested = []
    for k in keys_of(cls):
        desc = k.description
        if k.section is not None:
            sub = f"{path}.{k.name}"
            if k.section in seen:
                desc += f" (the keys of `{seen[k.section]}`)"
            else:
                seen[k.section] = sub
                nested.append((k.section, sub))
                desc += f" (see `{sub}` below)"
        out.append(f"| `{k.name}` | {_md(k.allowed)} | `{_md(k.default)}` | {_md(desc)} |")
    out.append("")
    for section, sub in nested:
        _section_md(section, sub, seen, out)


def config_reference() -> str:
    """The config reference as Markdown: every experiment kind's sections and keys (type
    and allowed values with units, default, description), then the names each registry
    offers (traction curves, signals, references, effects, solvers) with their keys."""
    from jaxslip.cli.experiments import EXPERIMENTS

    out = [
        "# Config reference",
        "",
        "Generated from the schemas that validate configs (`jaxslip validate`); every key,",
        "what it allows (with its unit), its default and what it means. Unknown keys are",
        "errors. `jaxslip list WHAT` prints the same lists on the command line.",
        "",
    ]
    seen: dict[type, str] = {}
    for name, exp in EXPERIMENTS.items():
        out += [f"## `experiment: {name}`", "", _md(_doc(exp)), ""]
        _section_md(exp.Config, name, seen, out)
    for what in ("curves", "signals", "references", "effects", "solvers"):
        out += [f"## {LISTS[what][0]}", ""]
        for e in catalogue(what):
            out += [f"- **`{e['name']}`**: {_md(e['summary'])}"]
            out += [
                f"    - `{k.name}`: {_md(k.description)}"
                + (f" ({_md(k.allowed)}; default `{_md(k.default)}`)" if k.allowed else "")
                for k in e.get("keys", [])
            ]
        out.append("")
    return "\n".join(out) + "\n"
