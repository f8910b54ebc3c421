"""Shared test set-up: float64 everywhere, and a pytree comparison helper."""

import os
import sys
from pathlib import Path


def _bytecode_cache():
    """Where the environment forbids writing bytecode (``PYTHONDONTWRITEBYTECODE``, set
    on many CI machines) and the install wrote none (the README's ``pip install
    --no-compile``), every process of the suite (the controller, the xdist workers and
    some twenty subprocesses) compiled JAX, SciPy, xarray and matplotlib from source
    again: 9.3 s to import them against 3.9 s with bytecode, measured here. The suite
    then keeps its bytecode in a mirror tree under pytest's cache folder
    (``PYTHONPYCACHEPREFIX``): nothing is written beside the sources, and the first
    process to import a module compiles it for the others."""
    if not sys.dont_write_bytecode or os.environ.get("PYTHONPYCACHEPREFIX"):
        return
    prefix = Path(__file__).resolve().parents[1] / ".pytest_cache" / "pycache"
    sys.pycache_prefix = str(prefix)
    sys.dont_write_bytecode = False
    os.environ["PYTHONPYCACHEPREFIX"] = str(prefix)
    os.environ.pop("PYTHONDONTWRITEBYTECODE", None)


_bytecode_cache()

os.environ.setdefault("MPLBACKEND", "Agg")
# equinox's runtime checks (diffrax puts some into every solve) are host callbacks under the
# default EQX_ON_ERROR=raise, and JAX never writes a program with host callbacks to its
# persistent cache. With "nan" the checks stay in the program without a callback, so the
# suite's programs can be cached (below). No test relies on such a check raising: jaxslip
# solves with throw=False and reports failures through result statuses.
os.environ.setdefault("EQX_ON_ERROR", "nan")
# The command line's own compilation cache (in the user's cache folder) stays off: the
# suite's commands use the session cache below, and tests/test_cli_cache.py turns it on.
os.environ.setdefault("JAXSLIP_NO_CACHE", "1")


def _cheaper_xla_codegen():
    """Cheaper XLA:CPU code generation for the suite, whose time is mostly compilation
    (590 s of compiling and 210 s of tracing in 1000 s of tests, measured) of programs that
    then run for milliseconds: the legacy elemental emitters instead of the fusion emitters
    (about 30 % less compile time) and LLVM at optimisation level 0 (about 20 % less wall
    time again: four test files 148 -> 116 s and 139 -> 114 s, back to back, on a 2-core
    machine). XLA's own HLO optimisations are unchanged, so the programs compute the same
    operations; only rounding differs (no fused multiply-adds), which the tests' tolerances
    absorb (test_single_wheel's gradient check says why it uses Rodas5). A jaxlib that no
    longer knows a flag aborts the process at backend start, so they are tried once in a
    subprocess first; the xdist workers and the suite's own subprocesses inherit the
    result. A user's own ``XLA_FLAGS`` are left alone.
    """
    flag = "--xla_cpu_use_fusion_emitters=false --xla_backend_optimization_level=0"
    if "XLA_FLAGS" in os.environ or os.environ.get("JAXSLIP_TEST_XLA_PROBED"):
        return
    import subprocess
    import sys

    env = dict(os.environ, XLA_FLAGS=flag, JAX_PLATFORMS="cpu")
    probe = subprocess.run(
        [sys.executable, "-c", "import jax; jax.devices()"],
        env=env,
        capture_output=True,
        timeout=120,
    )
    os.environ["JAXSLIP_TEST_XLA_PROBED"] = "1"
    if probe.returncode == 0:
        os.environ["XLA_FLAGS"] = flag


_cheaper_xla_codegen()


def _one_core_per_worker():
    """Each xdist worker computes on a core of its own (before JAX starts), as the CLI
    does by default (jaxslip._cpu): XLA's threads on every core make the workers' small
    steps wait on each other's time slices (experiments/bench_cpu_cores.py)."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    if worker.startswith("gw"):
        from jaxslip import _cpu  # (imports nothing of JAX)

        _cpu.pin(int(worker[2:]), _cpu.every_core())


_one_core_per_worker()

import equinox as eqx  # noqa: E402
import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)


def pytest_configure(config):
    """JAX's persistent compilation cache for the test session, under pytest's cache folder
    (``.pytest_cache/jax``, or ``JAXSLIP_TEST_JAX_CACHE``; ``none`` turns it off). Within
    one run it serves programs compiled again after ``jax.clear_caches()`` and by the
    suite's subprocesses and xdist workers; a second run starts warm."""
    where = os.environ.get("JAXSLIP_TEST_JAX_CACHE")
    if where is None:
        cache = getattr(config, "cache", None)
        if cache is None:
            return
        where = str(cache.mkdir("jax"))
    if where.lower() == "none":
        return
    # Small programs too: the suite compiles thousands of them, each 0.1-1 s. Set as
    # environment variables too, which JAX reads at import: the suite's subprocesses (the
    # console-script tests) then reuse the programs that the in-process tests compiled.
    settings = {
        "jax_compilation_cache_dir": where,
        "jax_persistent_cache_min_compile_time_secs": 0.1,
        "jax_persistent_cache_min_entry_size_bytes": 0,
    }
    os.environ["JAXSLIP_TEST_JAX_CACHE"] = where
    for name, value in settings.items():
        jax.config.update(name, value)
        os.environ[name.upper()] = str(value)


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
    it overlaps with the in-process tests instead of adding to the wall time. Not in an
    xdist worker: every worker collects every test, and the other worker already keeps the
    second core busy; there the module's fixture starts it."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        return
    module = _precision_module(session)
    if module is not None:
        module.start_float32_process()


_JAX_TIMES: dict = {}


def _record_jax_time(event, duration, **kw):
    """Tracing, lowering and XLA compilation seconds per test and per program."""
    kind = event.rsplit("/", 1)[-1].split("_")[0]  # jaxpr / backend
    if kind not in ("jaxpr", "backend"):
        return
    name = str(kw.get("fun_name", "?"))
    test = os.environ.get("PYTEST_CURRENT_TEST", "?").split(" ")[0]
    for key in (("test", test), ("program", name)):
        row = _JAX_TIMES.setdefault(key[0], {}).setdefault(key[1], [0, 0.0, 0.0])
        row[0] += 1
        row[1 if event.endswith("trace_duration") else 2] += duration


def _log_cache_keys():
    """Record every persistent-cache write and hit (key, program, compile s, test): a key
    written by two workers is a program that two test files compile at the same time, which
    an ``xdist_group`` in ``pytest_collection_modifyitems`` could share."""
    from jax._src import compilation_cache as cc

    put, get = cc.put_executable_and_time, cc.get_executable_and_time
    log = _JAX_TIMES.setdefault("cache", [])

    def test():
        return os.environ.get("PYTEST_CURRENT_TEST", "?").split(" ")[0]

    def logged_put(cache_key, module_name, executable, backend, compile_time, *a, **kw):
        log.append(["put", cache_key, module_name, compile_time, test()])
        return put(cache_key, module_name, executable, backend, compile_time, *a, **kw)

    def logged_get(cache_key, *a, **kw):
        out = get(cache_key, *a, **kw)
        if out[0] is not None:
            log.append(["hit", cache_key, "", out[1], test()])
        return out

    cc.put_executable_and_time, cc.get_executable_and_time = logged_put, logged_get


if os.environ.get("JAXSLIP_TEST_JAX_TIMES"):
    # JAXSLIP_TEST_JAX_TIMES=DIR writes one JSON per worker: where the suite's JAX time goes
    # (per test and per program: [compiles, trace s, lower + compile s]; the persistent
    # cache's writes and hits).
    jax.monitoring.register_event_duration_secs_listener(_record_jax_time)
    _log_cache_keys()


def pytest_sessionfinish(session):
    where = os.environ.get("JAXSLIP_TEST_JAX_TIMES")
    if where and _JAX_TIMES:
        import json

        worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
        os.makedirs(where, exist_ok=True)
        with open(os.path.join(where, f"{worker}.json"), "w") as f:
            json.dump(_JAX_TIMES, f)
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
