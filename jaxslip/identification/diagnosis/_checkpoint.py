"""A diagnosis' state between rounds, in a checkpoint file tagged with its inputs'
fingerprint (:func:`diagnosis_fingerprint`)."""

from __future__ import annotations

import contextlib
import dataclasses
import os
import re
import warnings
from collections.abc import Sequence
from typing import Any

import jax
import numpy as np

from jaxslip.identification.diagnosis._results import CandidateFit, MeasuredRun, Screening
from jaxslip.simulation.integrate import SolverConfig
from jaxslip.vehicles import effects as fx


@dataclasses.dataclass
class _LoopState:
    """What :func:`diagnose` knows between rounds: enough to continue it elsewhere.
    ``pending`` is the last round's screening while its contenders are being decided."""

    cal: CandidateFit
    values: dict[str, Any]
    latest: CandidateFit
    skip: bool
    timings: dict[str, float]
    rounds: list[Screening] = dataclasses.field(default_factory=list)
    current: list[int] = dataclasses.field(default_factory=list)
    ref: float | None = None
    vetoed: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    alternatives: dict[str, list[tuple[CandidateFit, float]]] = dataclasses.field(
        default_factory=dict
    )
    pending: Screening | None = None
    final: CandidateFit | None = None
    stopped: bool = False
    named_in: dict[str, int] = dataclasses.field(default_factory=dict)  # label -> round


_CHECKPOINT_FORMAT = 2


@dataclasses.dataclass(frozen=True)
class _Checkpoint:
    """A diagnosis' :class:`_LoopState` in a file, tagged with its inputs' fingerprint."""

    path: str
    key: str

    def save(self, state: _LoopState) -> None:
        import cloudpickle

        tmp = f"{self.path}.tmp-{os.getpid()}"
        with open(tmp, "wb") as f:
            cloudpickle.dump(
                {"format": _CHECKPOINT_FORMAT, "fingerprint": self.key, "state": state}, f
            )
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)  # a kill leaves the old checkpoint or the new one

    def load(self) -> _LoopState | None:
        import pickle

        if not os.path.exists(self.path):
            return None
        try:
            with open(self.path, "rb") as f:
                saved = pickle.load(f)
        except Exception as e:  # noqa: BLE001 - any unreadable file: start afresh
            warnings.warn(
                f"checkpoint {self.path} cannot be read ({type(e).__name__}: {e}); the "
                "diagnosis starts afresh",
                stacklevel=3,
            )
            return None
        if not isinstance(saved, dict) or saved.get("format") != _CHECKPOINT_FORMAT:
            warnings.warn(
                f"checkpoint {self.path} is not one this version writes; the diagnosis "
                "starts afresh",
                stacklevel=3,
            )
            return None
        if saved.get("fingerprint") != self.key:
            warnings.warn(
                f"checkpoint {self.path} belongs to a diagnosis of other runs or settings; "
                "the diagnosis starts afresh",
                stacklevel=3,
            )
            return None
        return saved["state"]

    def remove(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            os.remove(self.path)


def _hash_tree(h, tree) -> None:
    """Feed a pytree's structure (memory addresses removed) and leaf values to ``h``."""
    leaves, treedef = jax.tree.flatten(tree, is_leaf=lambda x: x is None)
    h.update(re.sub(r" at 0x[0-9a-f]+", "", str(treedef)).encode())
    for x in leaves:
        if isinstance(x, (str, bool, int, float, type(None))):
            h.update(repr(x).encode())
        else:
            try:
                a = np.asarray(x)
            except Exception:  # noqa: BLE001 - an opaque leaf: its type only
                h.update(type(x).__qualname__.encode())
                continue
            if a.dtype == object:
                h.update(type(x).__qualname__.encode())
                continue
            h.update(f"{a.dtype}{a.shape}".encode())
            h.update(np.ascontiguousarray(a).tobytes())


def diagnosis_fingerprint(
    runs: Sequence[MeasuredRun],
    *,
    params: Sequence[str],
    candidates: Sequence[fx.AbstractEffect] | None = None,
    max_effects: int = 2,
    sparse_fallback: bool = True,
    prescreen: int | None = 5,
    config: SolverConfig | None = None,
    max_steps: int = 40,
) -> str:
    """A SHA-256 of everything that decides a :func:`diagnose` result: the runs (names,
    roles, times, data, noise levels, initial states, the models and their inputs), the
    parameters, the candidates and the settings. A checkpoint resumes only a diagnosis
    with the same fingerprint."""
    import hashlib

    h = hashlib.sha256()
    for r in runs:
        h.update(f"run {r.name} {r.role}".encode())
        _hash_tree(h, (r.model, r.ts, dict(r.data), dict(r.sigma), r.y0))
    h.update(repr(list(params)).encode())
    if candidates is None:
        h.update(b"library")
    else:
        _hash_tree(h, list(candidates))
    h.update(repr((max_effects, sparse_fallback, prescreen, max_steps, config)).encode())
    return h.hexdigest()
