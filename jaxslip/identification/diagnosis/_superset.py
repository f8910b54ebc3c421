"""The superset model of a diagnosis (:class:`_Setup`: every candidate effect, each held
absent) and the free slots of its fit programs."""

from __future__ import annotations

import dataclasses
from typing import Any

import equinox as eqx
import numpy as np

from jaxslip.identification.diagnosis._candidates import (
    _absent,
    _max_command,
    _typical,
    candidate_effects,
    candidate_label,
)
from jaxslip.identification.diagnosis._results import MeasuredRun
from jaxslip.simulation.executors import InProcessExecutor
from jaxslip.simulation.integrate import SolverConfig
from jaxslip.vehicles import effects as fx
from jaxslip.vehicles.augmented import AugmentedOmniRobot, AugmentedWheel
from jaxslip.vehicles.inputs import Constant, Sampled
from jaxslip.vehicles.omni_robot import OmniRobot
from jaxslip.vehicles.single_wheel import SingleWheel

DEFAULT_CONFIG = SolverConfig(
    solver="Rodas4",
    rtol=1e-6,
    atol=1e-8,
    max_steps=16384,
    adjoint="forward",
    differentiate_jacobian=False,
)
"""The diagnosis' solve: at rtol 1e-6 the solver's error is far below 1 % noise and a 20 s
robot run takes 3x fewer steps than at 1e-8 (408 vs 1344, measured). The fits' Jacobians
hold each step's Jacobian constant (:class:`jaxslip.simulation.solvers.AbstractRosenbrock`): within
0.3 % of the exact ones and 1.6x (wheel) to 3x (robot) cheaper; the residuals, and so
the fitted optimum to a fraction of its standard error, are unchanged."""


@dataclasses.dataclass
class _Setup:
    wrap: type
    effects: tuple[fx.AbstractEffect, ...]
    labels: list[str]
    absent: list[dict[str, float]]
    start: list[dict[str, float]]
    base_paths: list[str]
    train: list[MeasuredRun]
    valid: list[MeasuredRun]
    typical: dict[str, float]
    config: SolverConfig
    max_steps: int
    executor: Any = None
    group_size: int | None = None
    # Effects in every model that are never candidates: the sparse regression's library
    # terms (all zero until it runs), so that it fits through the rounds' compiled program
    # instead of compiling one of its own for a model with one more effect.
    extra: tuple[fx.AbstractEffect, ...] = ()
    # The free-slot counts of the fit programs used so far (each compiled once).
    programs: set[int] = dataclasses.field(default_factory=set)
    progress: Any = None  # called with a one-line message at each stage (see `diagnose`)

    def say(self, message: str) -> None:
        if self.progress is not None:
            self.progress(message)

    @property
    def model_effects(self) -> tuple[fx.AbstractEffect, ...]:
        return (*self.effects, *self.extra)

    def cand_paths(self, i: int) -> list[str]:
        e = self.model_effects[i]
        return [f"effects.{i}.{p}" for p in type(e).fitted_parameters()]

    @property
    def all_paths(self) -> list[str]:
        n = len(self.model_effects)
        return self.base_paths + [p for i in range(n) for p in self.cand_paths(i)]

    def models(self, runs, effects=None):
        eff = self.model_effects if effects is None else effects
        return [self.wrap(r.model, eff) for r in runs]

    def y0(self, run, model):
        full = np.asarray(model.default_initial_state())
        if run.y0 is None:
            return full
        base = np.asarray(run.y0, dtype=np.float64)
        return np.concatenate([base, full[base.shape[0] :]])

    @property
    def sizes(self) -> dict[str, int]:
        from jaxslip.identification.dynamics import _get, _parts

        out = {
            p: int(np.size(_get(self.train[0].model, _parts(p[len("base.") :]))))
            for p in self.base_paths
        }
        out.update({p: 1 for i in range(len(self.effects)) for p in self.cand_paths(i)})
        for j, e in enumerate(self.extra, start=len(self.effects)):
            out.update(
                {q: int(np.size(getattr(e, q.rsplit(".", 1)[1]))) for q in self.cand_paths(j)}
            )
        return out

    def start_differs(self, i: int) -> bool:
        return any(self.start[i][p] != v for p, v in self.absent[i].items())

    def absent_values(self) -> dict[str, float]:
        out = {}
        for i in range(len(self.effects)):
            out.update({f"effects.{i}.{p}": v for p, v in self.absent[i].items()})
        sizes = self.sizes if self.extra else {}
        for j in range(len(self.effects), len(self.model_effects)):  # absent: zero terms
            out.update({q: np.zeros(sizes[q]) for q in self.cand_paths(j)})
        return out


def _measured(data, sigma):
    return (
        {f"{c}_measured": np.asarray(v) for c, v in data.items()},
        {f"{c}_measured": v for c, v in sigma.items()},
    )


def _setup(
    runs, params, candidates, config, max_steps, executor=None, group_size=None, terms=False
) -> _Setup:
    runs = list(runs)
    if not runs:
        raise ValueError("runs: give at least one measured run")
    train = [r for r in runs if r.role == "train"]
    valid = [r for r in runs if r.role == "validate"]
    if not train:
        raise ValueError("runs: at least one run must have role 'train'")
    kinds = {type(r.model) for r in runs}
    if len(kinds) > 1:
        raise ValueError(f"runs: every run must be of one vehicle, got {sorted(map(str, kinds))}")
    chans = list(train[0].data)
    for r in runs:
        if list(r.data) != chans:
            raise ValueError(f"run {r.name!r} has channels {list(r.data)}; expected {chans}")
    runs = _padded_inputs(runs)
    train = [r for r in runs if r.role == "train"]
    valid = [r for r in runs if r.role == "validate"]
    model0 = train[0].model
    wrap = AugmentedWheel if isinstance(model0, SingleWheel) else AugmentedOmniRobot
    effects = tuple(candidate_effects(model0, chans) if candidates is None else candidates)
    tau = max(_max_command(r.model) for r in runs)
    absent = [_absent(e, tau) for e in effects]
    start = [
        {p: float(np.asarray(getattr(e, p))) for p in type(e).fitted_parameters()} for e in effects
    ]
    typical = {}
    for i, e in enumerate(effects):
        t = _typical(e, model0, train[0].data)
        typical.update({f"effects.{i}.{p}": t[p] for p in type(e).fitted_parameters() if p in t})
    # The superset's effects keep their start values: they set each parameter's transform
    # (log about the start for a positive one, so a lag's T stays positive and T = 0, held
    # at exp(-inf), is exactly absent). Every fit passes the values it holds.
    if isinstance(params, str):
        params = [params]
    if executor is None:
        # The candidate fits one after another, each through the program of the
        # calibration and the refits (a batch of one; the step budget is traced), rather
        # than one vmapped program per round: on 3 runs of 2000 samples with a hidden lag
        # this saved a 16 s compilation and ran the round as fast (134 s against 160 s),
        # since a vmapped Levenberg-Marquardt runs every member to the slowest one's steps.
        executor, group_size = InProcessExecutor(), (group_size or 1)
    extra = ()
    if terms:
        lib = fx.DiscoveredTerms.library(wrap is AugmentedOmniRobot)
        extra = (fx.DiscoveredTerms(terms=lib, coefficients=np.zeros(len(lib))),)
        scales = fx.DiscoveredTerms.term_scales(model0, train[0].data, lib)
        typical[f"effects.{len(effects)}.coefficients"] = scales
    return _Setup(
        wrap,
        effects,
        [candidate_label(e) for e in effects],
        absent,
        start,
        [f"base.{p}" for p in params],
        train,
        valid,
        typical,
        config or DEFAULT_CONFIG,
        max_steps,
        executor,
        group_size,
        extra,
    )


def _input_signals(model):
    if isinstance(model, OmniRobot):
        return lambda m: m.torques
    return lambda m: (m.torque, m.load_change)


def _padded_inputs(runs: list[MeasuredRun]) -> list[MeasuredRun]:
    """Runs whose sampled inputs are padded to the longest run's (one structure). A wheel's
    constant load change beside a run with a sampled one becomes sampled too (constant, on
    its torque's times)."""
    sigs = [list(_input_signals(r.model)(r.model)) for r in runs]
    slots = [k for k in range(len(sigs[0])) if any(isinstance(ss[k], Sampled) for ss in sigs)]
    for k in slots[1:] if slots[:1] == [0] else ():
        for ss in sigs:
            if isinstance(ss[k], Constant) and isinstance(ss[0], Sampled):
                times = np.asarray(ss[0].times, np.float64)
                ss[k] = Sampled(times=times, values=np.full(times.shape, float(ss[k].value)))
    if not slots or not all(isinstance(ss[k], Sampled) for ss in sigs for k in slots):
        return runs
    n = max(np.shape(ss[k].times)[0] for ss in sigs for k in slots)
    out = []
    for r, ss in zip(runs, sigs, strict=True):
        new = tuple(s.padded(n) if k in slots else s for k, s in enumerate(ss))
        get = _input_signals(r.model)
        m = eqx.tree_at(get, r.model, new)
        out.append(dataclasses.replace(r, model=m))
    return out


def _base_size(setup: _Setup) -> int:
    """Elements of the baseline's free parameters (an array parameter counts its size)."""
    from jaxslip.identification.dynamics import _get, _parts

    return sum(
        int(np.size(_get(setup.train[0].model, _parts(p[len("base.") :]))))
        for p in setup.base_paths
    )


def _num_free(setup: _Setup, max_effects: int) -> int:
    """Free slots of the fit program: the baseline's and those of ``max_effects`` effects.
    Each slot is a tangent of every forward-mode Jacobian, used or not, so a round fits
    with the slots of its own models (round ``k``: ``k`` effects; a pair one more), not
    those of the largest model a diagnosis may reach: a robot's first round with 5 slots
    instead of 9 (measured: the Jacobian of a step is 0.85 s for 9 tangents, 0.18 s for the
    solve alone). A later round compiles its own program (10-25 s), only if it runs."""
    per = max((len(setup.cand_paths(i)) for i in range(len(setup.effects))), default=0)
    return _base_size(setup) + per * max_effects
