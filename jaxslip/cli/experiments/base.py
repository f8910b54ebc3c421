"""The interface of an experiment kind.

An experiment kind is a class registered in :data:`EXPERIMENTS` under the name a config
gives as ``experiment:``. It brings

* ``Config``: its pydantic config, a subclass of
  :class:`~jaxslip.cli.config.ExperimentConfig` (which supplies the common ``name``,
  ``time``, ``solver``, ``sweep`` and ``output`` sections) adding its own sections;
* :meth:`Experiment.prepare`: build everything the run needs from the validated members
  (e.g. stack the members' models) and raise a located ``ConfigError`` for what only shows
  up then (members of different structure), so that ``jaxslip validate`` catches it;
* :meth:`Experiment.run`: solve, returning a :class:`RunResult` (an xarray Dataset with a
  ``member`` dimension, per-member status and key figures);
* :meth:`Experiment.plot`: draw one of its named plots from a result.

The runner (:mod:`jaxslip.cli.runner`) does the rest for every kind: loading, validation,
sweeps, output folder, ``config.resolved.yaml``, ``summary.json``, zarr, plots.
"""

from __future__ import annotations

import abc
import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from jaxslip._registry import Registry

if TYPE_CHECKING:
    import xarray as xr

    from jaxslip.cli.config import ExperimentConfig, Plan
    from jaxslip.cli.runner import Reporter

__all__ = ["EXPERIMENTS", "Experiment", "MemberStatus", "RunResult", "default_identity"]

EXPERIMENTS: Registry[type[Experiment]] = Registry("experiment kind")
"""Experiment kinds by name (the ``experiment:`` key of a config)."""


@dataclasses.dataclass
class MemberStatus:
    """Outcome of one member's solve.

    Attributes:
        ok: whether it succeeded.
        result: diffrax result name (``"successful"``, ``"max_steps_reached"``, ...).
        message: diffrax's message for a failure ("" on success).
        stats: step counts and the like.
    """

    ok: bool
    result: str
    message: str = ""
    stats: dict[str, Any] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass
class RunResult:
    """What :meth:`Experiment.run` returns.

    Attributes:
        dataset: trajectories, dims ``(member, time)``, swept parameters as coordinates
            along ``member``, and a ``status`` variable per member.
        members: one :class:`MemberStatus` per member.
        metrics: per member, key figures by name (floats; ``None`` where undefined).
        metric_definitions: name -> how it is computed, with units and resolution.
        extra: further entries for ``summary.json``.
        context: anything the plots need besides the dataset (not serialised).
    """

    dataset: xr.Dataset
    members: list[MemberStatus]
    metrics: list[dict[str, float | None]]
    metric_definitions: dict[str, str]
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)
    context: dict[str, Any] = dataclasses.field(default_factory=dict)


def default_identity(resolved: Mapping[str, Any]) -> dict[str, Any]:
    """A resolved config without ``name``, ``description``, ``executor`` and ``output``
    (plots, dpi), as plain YAML data (as read back from a file)."""
    import yaml

    from jaxslip.cli.output import dump_yaml

    skip = ("name", "description", "executor", "output")
    data = {k: v for k, v in resolved.items() if k not in skip}
    return yaml.safe_load(dump_yaml(data)) or {}


class Experiment(abc.ABC):
    """Base class of experiment kinds (see the module docstring).

    Class attributes:
        name: the registered name.
        Config: the pydantic config model.
        sweepable: top-level sections whose keys a sweep may vary (the members share
            one solve, so ``time`` and ``solver`` cannot be swept).
        plots: plot name -> description; a config's ``output.plots`` picks among them.
    """

    name: ClassVar[str]
    Config: ClassVar[type[ExperimentConfig]]
    sweepable: ClassVar[tuple[str, ...]] = ("model", "initial_state")
    plots: ClassVar[dict[str, str]] = {}
    output_files: ClassVar[tuple[str, ...]] = ()
    """Files (and stores) the kind writes into the output folder besides the runner's
    (``config.resolved.yaml``, ``summary.json``, ``trajectories.zarr``, the plots);
    ``jaxslip run --force`` removes them with the rest of an earlier run's outputs."""

    def identity(self, resolved: Mapping[str, Any]) -> dict[str, Any]:
        """The parts of a resolved config that decide the results: an output folder holding
        results of a config with another identity is refused (``--force`` replaces them),
        one of the same identity is run again or resumed. By default
        :func:`default_identity`."""
        return default_identity(resolved)

    stored_per_save: ClassVar[int] = 16
    """Values a member stores per save time (states and derived outputs), for the memory
    estimate checked before the members are built (``JAXSLIP_MAX_MEMORY_MB``)."""

    def stored_values_per_save(self, config: ExperimentConfig, n_members: int) -> int:
        """Values per member and save time that the run keeps in memory (an estimate; by
        default :attr:`stored_per_save`)."""
        return self.stored_per_save

    def reserved_names(self, config: ExperimentConfig) -> set[str]:
        """Names of the dataset's variables, which swept-parameter coordinates must avoid."""
        return {"member", "time", "status"}

    @abc.abstractmethod
    def prepare(self, plan: Plan) -> Any:
        """Build what :meth:`run` needs; raise ``plan.error([...])`` on a config problem."""

    @abc.abstractmethod
    def run(self, plan: Plan, prepared: Any, reporter: Reporter) -> RunResult:
        """Solve every member."""

    @abc.abstractmethod
    def plot(self, name: str, plan: Plan, result: RunResult, path: Path, dpi: int) -> None:
        """Draw plot ``name`` into the PNG file ``path``."""
