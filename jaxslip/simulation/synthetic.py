"""Synthetic "measured" runs: a model's solve, sampled on chosen channels, with noise.

Used to make data with a known truth (for identification tests, the shipped example data
and the hidden-effect runs of the discrepancy workflow). The noise model is relative with a
floor: per sample ``sigma = noise * max(|y|, floor * max|y|)`` (``noise = 0.01``: 1% of the
value, at least 1% of the channel's largest magnitude), Gaussian, independent.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from jaxslip._precision import float64_entry
from jaxslip.simulation.integrate import SolverConfig, simulate
from jaxslip.vehicles.base import AbstractVehicleModel

__all__ = ["SyntheticRun", "noise_sigma", "synthetic_run"]


def noise_sigma(y: np.ndarray, noise: float = 0.01, floor: float = 0.01) -> np.ndarray:
    """Per-sample noise standard deviation ``noise * max(|y|, floor * max|y|)``, in the
    units of ``y``."""
    y = np.asarray(y, dtype=np.float64)
    return noise * np.maximum(np.abs(y), floor * np.max(np.abs(y)))


@dataclasses.dataclass(frozen=True)
class SyntheticRun:
    """A synthetic run.

    Attributes:
        ts: sample times, s, shape ``(n,)``.
        data: channel -> noisy measurement, shape ``(n,)`` (the channel's units).
        sigma: channel -> per-sample noise standard deviation, shape ``(n,)``.
        truth: channel -> the noise-free measured value (sensor effects included).
        solution: the :class:`~jaxslip.Solution` of the true model.
    """

    ts: np.ndarray
    data: dict[str, np.ndarray]
    sigma: dict[str, np.ndarray]
    truth: dict[str, np.ndarray]
    solution: Any

    def columns(self, time_column: str = "t") -> dict[str, np.ndarray]:
        """Columns for a CSV file: time, the channels, then ``sigma_<channel>``."""
        cols = {time_column: self.ts, **self.data}
        cols.update({f"sigma_{c}": s for c, s in self.sigma.items()})
        return cols


@float64_entry
def synthetic_run(
    model: AbstractVehicleModel,
    ts: Any,
    channels: Sequence[str],
    *,
    y0: Any = None,
    noise: float = 0.01,
    floor: float = 0.01,
    seed: int = 0,
    config: SolverConfig | None = None,
) -> SyntheticRun:
    """Solve ``model`` on ``ts`` and return noisy samples of ``channels``.

    Arguments:
        model: the true model.
        ts: sample times, s, shape ``(n,)``; the run starts at ``ts[0]``.
        channels: state names or outputs of the model. A model with a ``measured`` method
            (e.g. :class:`~jaxslip.AugmentedWheel` with sensor effects) is sampled as its
            sensors report it.
        y0: initial state (default the model's ``default_initial_state()``).
        noise, floor: the noise model (see the module docstring); ``noise = 0`` gives exact
            data.
        seed: NumPy random seed; the channels draw their noise in the order given.
        config: the solve (default Rodas4, rtol 1e-8, atol 1e-10).

    Raises:
        ValueError: for an unknown channel or a failed solve.
    """
    config = config or SolverConfig(solver="Rodas4", rtol=1e-8, atol=1e-10)
    t = np.asarray(ts, dtype=np.float64)
    y0 = model.default_initial_state() if y0 is None else y0
    sol = simulate(model, y0, t0=float(t[0]), t1=float(t[-1]), ts=t, config=config)
    if sol.failures():
        raise ValueError(f"the true model's solve failed: {sol.failures()}")
    if hasattr(model, "measured"):
        avail = {k: np.asarray(v) for k, v in model.measured(sol.ts, sol.ys).items()}
    else:
        avail = {n: np.asarray(sol.ys[:, i]) for i, n in enumerate(model.state_names)}
        avail.update({k: np.asarray(v) for k, v in model.evaluate_outputs(sol.ts, sol.ys).items()})
    unknown = [c for c in channels if c not in avail]
    if unknown:
        raise ValueError(f"unknown channels {unknown}; available: {', '.join(avail)}")
    rng = np.random.default_rng(seed)
    data, sigma, truth = {}, {}, {}
    for c in channels:
        y = avail[c]
        s = noise_sigma(y, noise, floor)
        data[c] = y + s * rng.standard_normal(y.shape)
        sigma[c], truth[c] = s, y
    return SyntheticRun(ts=t, data=data, sigma=sigma, truth=truth, solution=sol)
