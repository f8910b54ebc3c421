"""Shared test set-up: float64 everywhere, and a pytree comparison helper."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import equinox as eqx  # noqa: E402
import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)


def tree_allclose(a, b, *, rtol=1e-7, atol=1e-9) -> bool:
    """True if two pytrees have the same structure and allclose array leaves."""
    da, sa = eqx.partition(a, eqx.is_array)
    db, sb = eqx.partition(b, eqx.is_array)
    if jax.tree.structure(da) != jax.tree.structure(db) or sa != sb:
        return False
    return all(
        np.allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol, equal_nan=True)
        for x, y in zip(jax.tree.leaves(da), jax.tree.leaves(db), strict=True)
    )


@pytest.fixture
def allclose():
    return tree_allclose


def _precision_module(session):
    for item in session.items:
        module = getattr(item, "module", None)
        if hasattr(module, "start_float32_process"):
            return module
    return None


def pytest_collection_finish(session):
    """Start test_precision's float32 subprocess early, if any of its tests will run, so that
    it overlaps with the in-process tests instead of adding to the wall time."""
    module = _precision_module(session)
    if module is not None:
        module.start_float32_process()


def pytest_sessionfinish(session):
    module = _precision_module(session)
    proc = getattr(module, "_PROCESS", None)
    if proc is not None and proc.poll() is None:
        proc.kill()
        proc.communicate()


@pytest.fixture(scope="module")
def release_compiled_programs():
    """Drop JAX's compiled programs after a module with very large ones (the loader's,
    the diagnosis' superset models): the whole suite in one process otherwise accumulates
    their machine code until XLA's JIT cannot map more memory (seen: LLVM "Cannot allocate
    memory", then a segfault late in the run). Not after every module: modules share
    compiled solves, and recompiling them costs minutes over the suite."""
    yield
    jax.clear_caches()
