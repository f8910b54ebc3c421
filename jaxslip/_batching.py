"""``vmap`` that skips a batch of one, and members mapped in lockstep groups.

A vmapped diffrax solve is a batched ``lax.while_loop``: JAX's batching rule finds by a
fixed-point iteration which parts of the loop's carry are batched and rewrites the body
to step every member in lockstep under ``select``. On a batch of one that buys nothing and
costs a retrace of the whole loop, nested loops and all: measured on a single-run
``fit_dynamics`` of the wheel, batching was 14 of 38 s (profiled) of tracing and
compiling. A fit of one run, a diagnosis' held-out run solved alone, or a sweep of one
member then traces and compiles the plain solve instead.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp

__all__ = ["map_members", "vmap_skip_one"]


def _leaf_axis(spec, leaf):
    axis = spec(leaf) if callable(spec) else spec
    if axis not in (None, 0):
        raise ValueError(f"vmap_skip_one supports in_axes of 0 or None per leaf, got {axis!r}")
    return axis


def _is_spec_leaf(spec) -> bool:
    return (
        spec is None
        or isinstance(spec, int)
        or (callable(spec) and not isinstance(spec, eqx.Module))
    )


def _map_spec(spec, arg, fn):
    """``fn(axis_spec, leaf)`` over the array-or-not leaves of ``arg``, where ``spec`` is
    an axis spec (``0``, ``None``, a callable of a leaf) or a pytree prefix of ``arg``
    with such specs at its leaves (as ``eqx.filter_vmap`` takes)."""
    if _is_spec_leaf(spec):
        return jax.tree.map(lambda x: fn(spec, x), arg)
    return jax.tree.map(lambda s, x: _map_spec(s, x, fn), spec, arg, is_leaf=_is_spec_leaf)


def vmap_skip_one(fn: Callable, in_axes: Sequence[Any] | None = None) -> Callable:
    """``eqx.filter_vmap(fn, in_axes=in_axes)``, or, when every mapped leaf has a leading
    axis of size 1, ``fn`` on the leaves' first entries with a unit axis put back on every
    array output.

    ``in_axes``: one entry per positional argument, each ``0``, ``None``, a callable of a
    leaf (such as ``eqx.if_array(0)``) or a pytree prefix of the argument with those at
    its leaves; default ``eqx.if_array(0)`` for every argument. Shapes are static, so the
    choice is made at trace time."""

    def wrapped(*args):
        specs = [eqx.if_array(0)] * len(args) if in_axes is None else list(in_axes)
        if len(specs) != len(args):
            raise ValueError(f"in_axes has {len(specs)} entries for {len(args)} arguments")
        sizes = set()

        def size(spec, leaf):
            if _leaf_axis(spec, leaf) == 0:
                sizes.add(leaf.shape[0])
            return leaf

        for spec, arg in zip(specs, args, strict=True):
            _map_spec(spec, arg, size)
        if sizes != {1}:
            return eqx.filter_vmap(fn, in_axes=tuple(specs))(*args)

        def first(spec, x):
            return x[0] if _leaf_axis(spec, x) == 0 else x

        out = fn(*[_map_spec(s, a, first) for s, a in zip(specs, args, strict=True)])
        return jax.tree.map(lambda x: x[None] if eqx.is_array(x) else x, out)

    return wrapped


def map_members(fn: Callable, xs: Any, group_size: int | None) -> Any:
    """``fn`` over the leading axis of the array pytree ``xs``: all members in lockstep
    (``jax.vmap``, ``group_size=None``), or ``group_size`` at a time, the groups one after
    another inside the same program (``jax.lax.map``; ``1`` maps the unbatched ``fn``).

    A last group that would be short is filled with copies of the last member (their
    results dropped): ``lax.map`` would solve the remainder in a second vmapped copy of
    ``fn``, which is traced and compiled again."""
    n = jax.tree.leaves(xs)[0].shape[0]
    if group_size is None or group_size >= n:  # one group: no padding up to group_size
        return jax.vmap(fn)(xs)
    if group_size == 1:
        return jax.lax.map(fn, xs)
    pad = -n % group_size
    if pad:
        xs = jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], pad, axis=0)]), xs)
    out = jax.lax.map(fn, xs, batch_size=group_size)
    return jax.tree.map(lambda y: y[:n], out) if pad else out
