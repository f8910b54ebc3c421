"""Dense linear algebra for the small systems inside a vector field or a solver step.

jaxslip's matrices are tiny (3 x 3 wheel Jacobians, 9-20 state Rosenbrock matrices), and
its solves run vmapped over hundreds of sweep members. ``jnp.linalg.solve`` and
``jax.scipy.linalg.lu_factor`` lower on the CPU to one LAPACK call per matrix, whose
per-call cost dwarfs the arithmetic at these sizes: the robot's closed-loop vector field
(one 3 x 3 solve of eq. (16)) took 79 us per 256 members with LAPACK against 24 us with
the closed form below, and the 9 x 9 inverse of a Rosenbrock step 240 us against 115 us by
the elimination below (one core, measured in a loop of 100 under jit). These helpers are
plain array operations instead, unrolled over the (static) matrix size, so a vmapped call
becomes a few vectorised operations over the batch, on the CPU and on an accelerator.
They are differentiable like any JAX expression.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

__all__ = ["solve_3x3", "inverse_small", "solve_small"]


def solve_3x3(A: ArrayLike, b: ArrayLike) -> Float[Array, "3 ..."]:
    """``A^{-1} b`` for a 3 x 3 matrix ``A`` by its adjugate (Cramer's rule).

    ``b`` has shape ``(3,)`` or ``(3, k)``. Exact up to rounding for a well-conditioned
    ``A`` (the wheel Jacobians and mass matrices it is used on); a singular ``A`` gives
    non-finite values, as division by a zero determinant does.
    """
    A = jnp.asarray(A)
    b = jnp.asarray(b)
    r0, r1, r2 = A[0], A[1], A[2]
    # Rows of the cofactor matrix; the adjugate is its transpose.
    cof = jnp.stack([jnp.cross(r1, r2), jnp.cross(r2, r0), jnp.cross(r0, r1)])
    det = jnp.dot(r0, cof[0])
    return (cof.T @ b) / det


def _eliminate(A, B):
    """Gauss-Jordan elimination with partial pivoting of ``[A | B]``: returns ``A^{-1} B``.

    Unrolled over the static size ``n``: each column is one argmax over the rows still to
    be pivoted, one row swap (a single-row gather) and one rank-one update of the whole tableau.
    """
    n = A.shape[0]
    X = jnp.concatenate([A, B], axis=1)
    rows = jnp.arange(n)
    for k in range(n):
        # Partial pivoting: the largest entry of column k among rows k..n-1.
        col = jnp.where(rows >= k, jnp.abs(X[:, k]), -1.0)
        p = jnp.argmax(col)
        row_p, row_k = X[p], X[k]
        X = jnp.where((rows == k)[:, None], row_p, jnp.where((rows == p)[:, None], row_k, X))
        pivot_row = X[k] / X[k, k]
        X = X - X[:, k, None] * pivot_row[None, :]
        X = X.at[k].set(pivot_row)
    return X[:, n:]


def inverse_small(A: ArrayLike) -> Float[Array, "n n"]:
    """``A^{-1}`` of a small square matrix by Gauss-Jordan elimination with partial
    pivoting (as stable as an LU factorisation with partial pivoting at these sizes)."""
    A = jnp.asarray(A)
    return _eliminate(A, jnp.eye(A.shape[0], dtype=A.dtype))


def solve_small(A: ArrayLike, b: ArrayLike) -> Float[Array, "n ..."]:
    """``A^{-1} b`` for a small square ``A``, ``b`` of shape ``(n,)`` or ``(n, k)``."""
    A = jnp.asarray(A)
    b = jnp.asarray(b)
    out = _eliminate(A, b.reshape(b.shape[0], -1).astype(jnp.result_type(A, b)))
    return out.reshape(b.shape)
