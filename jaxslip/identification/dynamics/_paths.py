"""Parameter paths of a dynamics fit: dotted paths into the model pytree, placed with
``eqx.tree_at``, checked before a fit, and their transforms to unconstrained unknowns."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from jaxslip._fields import path_text
from jaxslip.identification import _least_squares as _lsq
from jaxslip.vehicles.base import AbstractVehicleModel


def _parts(path: str) -> tuple[str, ...]:
    if not isinstance(path, str) or not path or any(p == "" for p in path.split(".")):
        raise ValueError(f"parameter path must be a non-empty dotted string, got {path!r}")
    return tuple(path.split("."))


def _get(model, parts):
    node = model
    for p in parts:
        node = node[int(p)] if p.isdigit() else getattr(node, p)
    return node


def _getter(parts):
    return lambda m: _get(m, parts)


def _place(model, paths, values):
    """``model`` with the leaves at ``paths`` replaced by ``values``."""
    getters = [_getter(_parts(p)) for p in paths]
    return eqx.tree_at(lambda m: [g(m) for g in getters], model, list(values))


def param_problems(
    model: AbstractVehicleModel,
    params: Sequence[str],
    bounds: Mapping[str, Sequence[float | None]] | None = None,
    *,
    inputs: Sequence[str] = (),
) -> list[tuple[tuple[str | int, ...], str, Any]]:
    """What is wrong with ``params`` and ``bounds`` of a fit of ``model``, before fitting.

    Arguments:
        model: the start model.
        params: dotted paths of the leaves to fit (as :func:`fit_dynamics` takes them).
        bounds: ``{path: (lo, hi)}``, ``None`` for no bound.
        inputs: paths of the model's input signals taken from data (``torque``,
            ``torques.0``): not parameters.

    Returns:
        ``[(key, message, value)]``, one per problem, ``key`` locating it
        (``("params", 2)``, ``("bounds", "curve.mu_peak")``); empty if none. A message
        names what is allowed: the model's float leaves, the fitted paths, a start value
        strictly inside its bounds.
    """
    import jax.tree_util as jtu

    name = type(model).__name__
    leaves = [
        path_text(path)
        for path, leaf in jtu.tree_flatten_with_path(model)[0]
        if hasattr(leaf, "dtype") and np.issubdtype(np.asarray(leaf).dtype, np.floating)
    ]
    fittable = [p for p in leaves if not any(p.startswith(f"{t}.") for t in inputs)]
    out: list[tuple[tuple[str | int, ...], str, Any]] = []
    for i, p in enumerate(params):
        if any(p == t or p.startswith(f"{t}.") for t in inputs):
            out.append((("params", i), f"{p!r} is an input from the data (data.inputs)", p))
        elif p not in fittable:
            allowed = ", ".join(fittable)
            out.append((("params", i), f"unknown parameter path {p!r} of {name}; allowed: "
                        f"{allowed}", p))  # fmt: skip
    for k, (lo, hi) in (bounds or {}).items():
        if k not in params:
            out.append((("bounds", k), f"{k!r} is not fitted; fitted: {', '.join(params)}", None))
        elif k in fittable:
            for x in np.asarray(_get(model, _parts(k)), dtype=np.float64).ravel():
                if (lo is not None and not x > lo) or (hi is not None and not x < hi):
                    out.append((("bounds", k), f"the start value {k} = {x:g} must lie strictly "
                                f"inside the bounds [{lo}, {hi}]", None))  # fmt: skip
    return out


def _resolve_params(model, params) -> tuple[tuple[str, ...], dict[str, np.ndarray]]:
    if isinstance(params, str):
        params = [params]
    if params is None or len(params) == 0:
        raise ValueError("params: give at least one parameter path, e.g. 'curve.mu_peak'")
    names = tuple(params)
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ValueError(f"parameters listed more than once: {', '.join(dupes)}")
    start = {}
    for n in names:
        parts = _parts(n)
        try:
            v = _get(model, parts)
        except (AttributeError, IndexError, TypeError, ValueError):
            raise ValueError(f"unknown parameter path {n!r} in {type(model).__name__}") from None
        if not (hasattr(v, "dtype") and hasattr(v, "shape")) or not np.issubdtype(
            np.asarray(v).dtype, np.floating
        ):
            raise ValueError(
                f"parameter path {n!r} does not name a float array field of "
                f"{type(model).__name__} (got {type(v).__name__})"
            )
        try:  # must be a leaf of the pytree (not a property or static field)
            _place(model, [n], [np.asarray(v, np.float64)])
        except Exception as e:  # noqa: BLE001 - eqx.tree_at raises several types
            raise ValueError(
                f"parameter path {n!r} is not a leaf of the {type(model).__name__} pytree ({e})"
            ) from None
        a = np.asarray(v, dtype=np.float64)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"start value of {n!r} is not finite: {a.tolist()}")
        start[n] = a
    return names, start


def _element_names(names, start):
    out = []
    for n in names:
        a = start[n]
        if a.ndim == 0:
            out.append(n)
        else:
            out += [f"{n}[{','.join(map(str, idx))}]" for idx in np.ndindex(a.shape)]
    return tuple(out)


def _transform_spec(names, start, bounds):
    """Per scalar element: kind, lo, hi, scale; start in z (see
    :mod:`jaxslip.identification.curves`): a parameter without bounds whose start is positive is
    fitted in log."""
    given = dict(bounds or {})
    resolved = _lsq._resolve_bounds(names, given, start)
    log = {n for n in names if given.get(n) is None}
    return _lsq._transform_spec(names, resolved, start, log=log)


_theta_of = _lsq._theta_of


def _unflatten(names, shapes, theta):
    vals, i = [], 0
    for n in names:
        k = int(np.prod(shapes[n], dtype=int))
        vals.append(jnp.reshape(theta[i : i + k], shapes[n]))
        i += k
    return vals
