"""One compiled program per call signature for functions that users call on concrete values."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax.numpy as jnp


def compiled(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``eqx.filter_jit`` for a function that users call directly on concrete values (a curve
    over a slip grid, a force at one load, a signal at one time): one XLA program per
    argument shape instead of one small program per operation.

    Python floats are passed as arrays, so calling it for many values of a number compiles
    once (``filter_jit`` alone holds a Python float static and compiles per value). Python
    ints and bools stay static: they are structure here (a track index, a count). Inside a
    traced function the call is inlined as any nested ``jit``.
    """
    jitted = eqx.filter_jit(fn)

    def traced(x: Any) -> Any:
        return jnp.asarray(x) if type(x) is float else x

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        return jitted(*map(traced, args), **{k: traced(v) for k, v in kwargs.items()})

    return wrapper
