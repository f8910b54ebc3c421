"""Float64 policy.

The slip equations are stiff and their solves need ``rtol ~ 1e-6`` or tighter; in float32
the implicit solvers fail (see ``shared/notes``), so jaxslip computes in float64.
It does so **without** flipping the process-wide ``jax_enable_x64`` flag at import:

* every public entry point (:func:`jaxslip.simulate`, :func:`jaxslip.simulate_batch`, ...)
  runs under :func:`float64_mode`, JAX's thread-local ``jax.enable_x64`` context, so its
  tracing, compilation and results are float64 while the user's other JAX code keeps
  the default float32;
* physical parameters given as Python or NumPy numbers are stored as float64 NumPy
  arrays (:func:`float_array`), so no precision is lost before the entry point runs.

Your own transformations of a function that calls jaxslip (``jax.grad``, ``jax.jit``,
``jax.jvp``) must be traced in float64: under ``with jaxslip.float64_mode():`` or with x64
enabled globally (``jax.config.update("jax_enable_x64", True)``). Traced in JAX's default
float32, the solve's float64 states meet the transformation's float32 values (in the
backward pass of ``grad``, which JAX runs after the entry point has returned, and in the
integer types of an outer ``jit``), so the solving entry points (:func:`jaxslip.simulate`,
:func:`jaxslip.simulate_batch`, :func:`jaxslip.sweep`) refuse such tracers with a message
that says this. An eager ``jax.vmap`` works in either mode: float32 arrays and tracers an
entry point is given are widened to float64.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterator
from typing import Any, ParamSpec, TypeVar

import jax
import numpy as np

__all__ = [
    "float64_mode",
    "float64_entry",
    "float64_solve_entry",
    "float_array",
    "require_float64_trace",
]

P = ParamSpec("P")
R = TypeVar("R")


@contextlib.contextmanager
def float64_mode() -> Iterator[None]:
    """Context in which JAX computes in float64 (thread-local, restored on exit)."""
    if jax.config.jax_enable_x64:
        yield
    else:
        with jax.enable_x64(True):
            yield


def _widen(x: Any) -> Any:
    if isinstance(x, jax.Array | jax.core.Tracer):
        dtype = x.dtype
        if jax.numpy.issubdtype(dtype, jax.numpy.floating) and dtype != np.float64:
            return x.astype(np.float64)
    return x


def _outer_transform(x: Any) -> bool:
    """Whether ``x`` is a tracer of a transformation other than an eager ``vmap``."""
    if not isinstance(x, jax.core.Tracer):
        return False
    if type(x).__name__ == "BatchTracer":  # vmap: the batched value may itself be traced
        return _outer_transform(getattr(x, "val", None))
    return True


def require_float64_trace(name: str, tree: Any) -> None:
    """Raise if a solving entry point ``name`` is traced by a transformation (grad, jit,
    jvp) in float32 mode (see the module docstring)."""
    if jax.config.jax_enable_x64:
        return
    if any(_outer_transform(x) for x in jax.tree.leaves(tree)):
        raise TypeError(
            f"jaxslip.{name} was called inside jax.grad / jax.jit / jax.jvp traced in float32 "
            "(JAX's default). jaxslip solves in float64, and a float32 trace cannot carry its "
            "solve: trace the transformation in float64, e.g. `with jaxslip.float64_mode(): "
            "g = jax.grad(loss)(theta)`, or enable float64 for the whole process with "
            "`jax.config.update('jax_enable_x64', True)` before any JAX computation"
        )


def _entry(fn: Callable[P, R], solves: bool) -> Callable[P, R]:
    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        if jax.config.jax_enable_x64:
            return fn(*args, **kwargs)
        if solves:
            require_float64_trace(fn.__name__, (args, kwargs))
        with float64_mode():
            # An eager vmap's float32 tracers (and float32 arrays) as float64 values.
            args, kwargs = jax.tree.map(_widen, (args, kwargs))
            return fn(*args, **kwargs)

    return wrapper


def float64_entry(fn: Callable[P, R]) -> Callable[P, R]:
    """Decorator: run a public entry point under :func:`float64_mode`, the float32 JAX
    arrays and tracers among its arguments (in models and other pytrees too) widened to
    float64 first."""
    return _entry(fn, solves=False)


def float64_solve_entry(fn: Callable[P, R]) -> Callable[P, R]:
    """:func:`float64_entry` for an entry point that solves: it first refuses a float32 trace
    of ``grad`` / ``jit`` / ``jvp`` (:func:`require_float64_trace`)."""
    return _entry(fn, solves=True)


def float_array(x: Any) -> Any:
    """Field converter for physical parameters.

    JAX arrays and tracers pass through unchanged (so ``vmap``/``grad`` over a field work);
    anything else becomes a float64 NumPy array, keeping full precision whatever the
    current JAX mode.
    """
    if isinstance(x, jax.Array | jax.core.Tracer):
        return x
    # Objects with a dtype (e.g. ShapeDtypeStruct, used by eqx.filter_eval_shape) pass through.
    if hasattr(x, "dtype") and hasattr(x, "shape") and not isinstance(x, np.ndarray | np.generic):
        return x
    return np.asarray(x, dtype=np.float64)
