"""The candidates of a design from a diagnosis's ambiguity set."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from jaxslip.design.criteria import Candidate
from jaxslip.identification.diagnosis import Diagnosis, candidate_effects
from jaxslip.identification.dynamics import _place
from jaxslip.vehicles import effects as fx
from jaxslip.vehicles.augmented import AugmentedOmniRobot, AugmentedWheel
from jaxslip.vehicles.omni_robot import OmniRobot
from jaxslip.vehicles.single_wheel import SingleWheel

__all__ = [
    "candidate_from_effect",
    "candidates_from_diagnosis",
    "candidates_from_findings",
    "with_inputs",
]


def candidates_from_diagnosis(
    diagnosis: Diagnosis,
    model: SingleWheel | OmniRobot,
    params: Sequence[str] = (),
    *,
    channels: Sequence[str] = ("v", "thetadot"),
    finding: int | None = None,
) -> list[Candidate]:
    """One candidate per explanation of an ambiguous finding of ``diagnosis``: the named
    effect and each of its alternatives (``named_effects[i]["alternatives"]``), each at its
    fitted size, beside the other named effects at theirs, on the baseline with its
    calibrated values.

    Arguments:
        diagnosis: of :func:`jaxslip.diagnose` on single-wheel runs.
        model: the baseline wheel (one of the runs' models; its torque is replaced).
        params: the baseline parameters the diagnosis calibrated (its ``params``,
            ``"curve.mu_peak"``): refitted with each candidate, as the diagnosis did.
        channels: the measured channels (for sensor effects).
        finding: index into ``named_effects`` of the ambiguous finding (default: the
            first with alternatives).

    Returns:
        The candidates, named by their effects' labels, each with ``free``: its effect's
        fitted parameters and ``params``.
    """
    if not isinstance(model, SingleWheel):
        raise ValueError(f"candidates_from_diagnosis builds single-wheel candidates; got "
                         f"{type(model).__name__}")  # fmt: skip
    base = model
    for k, v in diagnosis.final.values.items():
        if k.startswith("base."):
            try:
                base = _place(base, [k[len("base.") :]], [np.asarray(v, np.float64)])
            except (AttributeError, IndexError, TypeError, ValueError):
                continue
    return candidates_from_findings(diagnosis.named_effects, base, params, channels=channels,
                                    finding=finding, status=diagnosis.status)  # fmt: skip


def candidates_from_findings(
    named: Sequence[dict[str, Any]],
    model: SingleWheel | OmniRobot,
    params: Sequence[str] = (),
    *,
    channels: Sequence[str] = ("v", "thetadot"),
    finding: int | None = None,
    status: str = "",
) -> list[Candidate]:
    """:func:`candidates_from_diagnosis` from the diagnosis's ``named_effects`` records
    (as in its ``summary.json``), on ``model`` as given (its values are the candidates'
    baseline values)."""
    if not isinstance(model, SingleWheel):
        raise ValueError(f"candidates_from_findings builds single-wheel candidates; got "
                         f"{type(model).__name__}")  # fmt: skip
    ambiguous = [i for i, n in enumerate(named) if n.get("alternatives")]
    if finding is None:
        if not ambiguous:
            raise ValueError(
                f"the diagnosis{f' ({status})' if status else ''} reports no ambiguous "
                "finding: no named "
                "effect has alternatives, so there is nothing to separate (to pin a loosely "
                "determined size instead, design with criterion 'd_optimal')"
            )
        finding = ambiguous[0]
    if not 0 <= finding < len(named) or not named[finding].get("alternatives"):
        raise ValueError(f"finding {finding}: named_effects[{finding}] has no alternatives; "
                         f"ambiguous findings: {ambiguous}")  # fmt: skip
    base = model
    others = [_effect(n["id"], n["label"], {p: d["value"] for p, d in n["parameters"].items()},
                      base, channels) for i, n in enumerate(named) if i != finding]  # fmt: skip
    options = [named[finding], *named[finding]["alternatives"]]
    return [candidate_from_effect(o, base, params, channels=channels, beside=others)
            for o in options]  # fmt: skip


def candidate_from_effect(
    record: dict[str, Any],
    model: SingleWheel | OmniRobot,
    params: Sequence[str] = (),
    *,
    channels: Sequence[str] = ("v", "thetadot"),
    beside: Sequence[fx.AbstractEffect] = (),
) -> Candidate:
    """The candidate of one library effect at a size, on ``model``.

    Arguments:
        record: ``{"id", "label", "parameters": {name: value or {"value": value}}}`` (a
            diagnosis's named effect or alternative, or written by hand; the label of a
            sensor effect names its channel, ``"sensor_bias:v"``).
        model: the baseline wheel or omni robot (open loop), with its values.
        params: baseline parameters refitted with the candidate.
        beside: effects the model has besides this one (other named findings).
    """
    values = {
        p: (d["value"] if isinstance(d, dict) else d) for p, d in record["parameters"].items()
    }
    e = _effect(record["id"], record["label"], values, model, channels)
    k = len(beside)
    free = tuple(f"effects.{k}.{p}" for p in type(e).fitted_parameters())
    free += tuple(f"base.{p}" for p in params)
    wrap = AugmentedOmniRobot if isinstance(model, OmniRobot) else AugmentedWheel
    return Candidate(record["label"], wrap(model, (*beside, e)), free,
                     effect=record["id"])  # fmt: skip


def _effect(id_: str, label: str, values: dict[str, Any], base, channels) -> fx.AbstractEffect:
    """The library's instance of effect ``id_`` (sensor effects: the channel in ``label``)
    at ``values``."""
    for e in candidate_effects(base, list(channels)):
        if fx.effect_id(e) != id_:
            continue
        if getattr(e, "channel", None) is not None and not label.endswith(f":{e.channel}"):
            continue
        return _place(e, list(values), [np.asarray(values[n], np.float64) for n in values])
    raise ValueError(f"no effect {label!r} ({id_}) in the library for {type(base).__name__}")


def with_inputs(candidates: Sequence[Candidate], inputs: Sequence[str]) -> list[Candidate]:
    """The candidates with the run's designed inputs named on the baseline model
    (``["torque", "load_change"]``: the wheel's torque and its normal load; a candidate
    with effects reaches them through its ``base``)."""
    out = []
    for c in candidates:
        prefix = "base." if isinstance(c.model, AugmentedWheel | AugmentedOmniRobot) else ""
        paths = tuple(prefix + p for p in inputs)
        out.append(Candidate(c.name, c.model, c.free, input_paths=paths, effect=c.effect))
    return out
