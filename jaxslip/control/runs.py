"""Closed-loop robot runs as data: a batch of saved runs as an ``xarray.Dataset`` with units
(states, outputs and, for the model-based law, the error dynamics of eq. (17)-(22)), the
gains and loads a run used, and its figures set beside a paper's."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import equinox as eqx
import jax
import numpy as np
from jaxtyping import ArrayLike, Float

from jaxslip._precision import float64_entry
from jaxslip.control.analysis import error_dynamics_dataset
from jaxslip.control.closed_loop import ClosedLoop
from jaxslip.control.laws import CartesianPID
from jaxslip.vehicles.omni_robot import OmniRobot

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["effective_parameters", "paper_comparison", "runs_dataset"]

# Built once, so that repeated calls on models of one structure reuse the compiled function.
_outputs_batch = eqx.filter_jit(
    eqx.filter_vmap(lambda m, ts, y: m.evaluate_outputs(ts, y), in_axes=(0, None, 0))
)


@float64_entry
def runs_dataset(
    models: ClosedLoop,
    ts: Float[ArrayLike, " n"],
    ys: Float[ArrayLike, "b n s"],
    *,
    error_dynamics: bool = False,
) -> xr.Dataset:
    """Saved closed-loop runs as a Dataset: every state and output, with units.

    Arguments:
        models: a batch of ``b`` closed loops (:func:`jaxslip.stack_models` or
            ``eqx.filter_vmap`` of a builder), one per run.
        ts: the save times shared by the runs, s, shape ``(n,)``.
        ys: the saved states, shape ``(b, n, num_states)`` (a failed run's NaN states give
            NaN outputs).
        error_dynamics: also evaluate eq. (17)-(22) along the runs
            (:func:`jaxslip.control.analysis.error_dynamics_dataset`; the model-based law on
            the slipping :class:`~jaxslip.vehicles.OmniRobot` only).

    Returns:
        Dims ``(member, time)``: each state of the closed loop (``X``, ``Y`` m, ``psi`` rad,
        ...) and each output (slips, torques N m, ``x_ref``, ``tracking_error`` m, ...),
        with ``units`` (:meth:`~jaxslip.vehicles.AbstractVehicleModel.trajectory_units`);
        with ``error_dynamics`` also ``lyapunov_bound``, ``error_norm``,
        ``traction_margin1..3``, ``required_traction1..3`` and ``f_d_x``, ``f_d_y``,
        ``f_d_psi``. Coordinates ``member`` (an index) and ``time`` (s).
    """
    import xarray as xr

    t = np.asarray(ts, dtype=np.float64)
    y = np.asarray(ys, dtype=np.float64)
    if t.ndim != 1 or y.ndim != 3 or y.shape[1] != t.shape[0]:
        raise ValueError(
            f"ts must have shape (n,) and ys (members, n, states); got {t.shape}, {y.shape}"
        )
    first = jax.tree.map(lambda a: a[0] if eqx.is_array(a) else a, models)
    if y.shape[2] != first.num_states:
        raise ValueError(
            f"ys has {y.shape[2]} states, the closed loop {first.num_states} "
            f"({', '.join(first.state_names)})"
        )
    units = first.trajectory_units()
    dims = ("member", "time")
    data: dict[str, Any] = {
        name: (dims, y[..., i], {"units": units[name]}) for i, name in enumerate(first.state_names)
    }
    outs = _outputs_batch(models, jax.numpy.asarray(t), jax.numpy.asarray(y))
    for name, v in outs.items():
        data[name] = (dims, np.asarray(v), {"units": units[name]})
    if error_dynamics:
        ed = error_dynamics_dataset(models, t, y)
        data |= {k: ed[k].variable for k in ed.data_vars}
    coords = {"member": ("member", np.arange(y.shape[0])), "time": ("time", t, {"units": "s"})}
    return xr.Dataset(data, coords=coords)


def _scalar_or_list(a: Any) -> float | list[float]:
    a = np.asarray(a, dtype=np.float64)
    return float(a) if a.ndim == 0 else a.tolist()


def effective_parameters(model: ClosedLoop) -> dict[str, float | list[float]]:
    """The gains and loads a closed loop runs with, as plain numbers (the derived ones
    included, such as a default ``kv = 2 sqrt(kp)`` or wheel loads ``M g / 3``).

    Returns:
        ``kp`` and ``kv`` (1/s^2 and 1/s for the model-based law; the PID law's map pose
        errors to forces, N/m and N s/m on x, y), and ``ki`` for the PID law: a float, or
        ``[x, y, psi]`` per axis; for the slipping :class:`~jaxslip.vehicles.OmniRobot`
        ``wheel_loads_N`` (``[N_1, N_2, N_3]``, N).
    """
    ctrl, plant = model.controller, model.plant
    out = {"kp": _scalar_or_list(ctrl.kp), "kv": _scalar_or_list(ctrl.kv)}
    if isinstance(ctrl, CartesianPID):
        out["ki"] = _scalar_or_list(ctrl.ki)
    if isinstance(plant, OmniRobot):
        out["wheel_loads_N"] = _scalar_or_list(plant.wheel_loads)
    return out


def paper_comparison(
    models: Sequence[ClosedLoop],
    metrics: Sequence[Mapping[str, float | None]],
    paper: Mapping[str, Sequence[float | None]],
    *,
    labels: Sequence[str] | None = None,
    parameters: Sequence[Mapping[str, Any]] | None = None,
) -> list[dict[str, Any]]:
    """Each run's figures beside a paper's, one row per run (JSON-ready).

    Arguments:
        models: the runs' closed loops, in run order.
        metrics: each run's figures by name (``max_radial_error_m``, m, ...; ``None`` where
            a run has none), as :func:`jaxslip.control.metrics.tracking_metrics` gives them.
        paper: figure name -> the paper's value for each run (``None`` where it gives none).
        labels: a label per run (default ``member 0``, ...).
        parameters: the values that tell the runs apart, per run (``{"mu_peak": 0.2}``).

    Returns:
        Per run: ``member`` (its index), ``label``, the ``parameters``, then, unless they
        are among them, the traction curve's ``mu_peak`` and the gains ``kp``, ``kv`` of
        :func:`effective_parameters`, then per figure its value and ``paper_<name>``.
    """
    n = len(models)
    for what, seq in (("metrics", metrics), ("labels", labels), ("parameters", parameters)):
        if seq is not None and len(seq) != n:
            raise ValueError(f"{what} has {len(seq)} entries for {n} runs")
    for name, vals in paper.items():
        if len(vals) != n:
            raise ValueError(f"paper[{name!r}] has {len(vals)} values for {n} runs")
    rows = []
    for k, model in enumerate(models):
        row: dict[str, Any] = {"member": k, "label": labels[k] if labels else f"member {k}"}
        row.update(parameters[k] if parameters else {})
        curve = getattr(model.plant, "curve", None)
        if "mu_peak" not in row and curve is not None and hasattr(curve, "mu_peak"):
            row["mu_peak"] = _scalar_or_list(curve.mu_peak)
        eff = effective_parameters(model)
        row.setdefault("kp", eff["kp"])
        row.setdefault("kv", eff["kv"])
        for name, vals in paper.items():
            row[name] = metrics[k][name]
            row[f"paper_{name}"] = vals[k]
        rows.append(row)
    return rows
