"""Small dense solves in plain array operations (jaxslip._linalg), against LAPACK."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxslip import _linalg

# Compiled, as they run inside jaxslip's programs (eagerly, each unrolled operation would
# be dispatched, and compiled, on its own).
inverse_small = jax.jit(_linalg.inverse_small)
solve_small = jax.jit(_linalg.solve_small)
solve_3x3 = jax.jit(_linalg.solve_3x3)


@pytest.mark.parametrize("n", [2, 3, 9, 15])
def test_inverse_and_solve_agree_with_lapack_where_pivoting_is_needed(n):
    rng = np.random.default_rng(n)
    for _ in range(20):
        A = rng.normal(size=(n, n))
        A[0, 0] = 0.0  # no elimination without a row exchange
        b = rng.normal(size=(n, 2))
        np.testing.assert_allclose(inverse_small(A) @ A, np.eye(n), atol=1e-10)
        np.testing.assert_allclose(solve_small(A, b), np.linalg.solve(A, b), rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(solve_small(A, b[:, 0]), np.linalg.solve(A, b[:, 0]),
                                   rtol=1e-9, atol=1e-10)  # fmt: skip
    # A permutation matrix: every column needs its pivot from another row.
    P = np.eye(n)[::-1]
    np.testing.assert_array_equal(np.asarray(inverse_small(P)), P.T)


def test_solve_3x3_is_cramers_rule():
    rng = np.random.default_rng(3)
    for _ in range(50):
        A, b = rng.normal(size=(3, 3)), rng.normal(size=3)
        np.testing.assert_allclose(solve_3x3(A, b), np.linalg.solve(A, b), rtol=1e-9, atol=1e-10)
    B = rng.normal(size=(3, 4))
    np.testing.assert_allclose(solve_3x3(A, B), np.linalg.solve(A, B), rtol=1e-9, atol=1e-10)
    assert not np.all(np.isfinite(solve_3x3(np.ones((3, 3)), np.ones(3))))  # singular


def test_gradients_and_vmap_match_jnp_linalg():
    rng = np.random.default_rng(0)
    A = jnp.asarray(rng.normal(size=(9, 9)))
    g = jax.grad(lambda A: jnp.sum(inverse_small(A) ** 2))(A)
    np.testing.assert_allclose(g, jax.grad(lambda A: jnp.sum(jnp.linalg.inv(A) ** 2))(A),
                               rtol=1e-8, atol=1e-10)  # fmt: skip
    A3, b3 = jnp.asarray(rng.normal(size=(3, 3))), jnp.asarray(rng.normal(size=3))
    g3 = jax.grad(lambda A: jnp.sum(solve_3x3(A, b3) ** 2))(A3)
    np.testing.assert_allclose(g3, jax.grad(lambda A: jnp.sum(jnp.linalg.solve(A, b3) ** 2))(A3),
                               rtol=1e-8, atol=1e-10)  # fmt: skip
    W = jnp.asarray(rng.normal(size=(16, 9, 9)))
    np.testing.assert_allclose(jax.jit(jax.vmap(inverse_small))(W), jnp.linalg.inv(W),
                               rtol=1e-8, atol=1e-9)  # fmt: skip
