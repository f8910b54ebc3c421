"""On how many CPU cores JAX computes, chosen before its CPU backend starts.

XLA's CPU runtime sizes its thread pools from the process's CPU affinity when the backend
starts, and splits each compiled program over them. jaxslip's programs are loops of many
small steps (one solver step: a few small matrix operations on a batch), where threads
mostly hand work to each other; when another process is busy on one of the cores, every
hand-off to a thread that shares its core with it waits for a time slice.
``experiments/bench_cpu_cores.py`` measures it (one core against the default, on a quiet
machine and beside a busy process).

:func:`use_cpu_cores` restricts the process to the least busy cores (JAX's own advice for
limiting its threads is the affinity mask). It must run before the first JAX computation;
:func:`release` gives the process every core back (for worker processes it starts, which
inherit the mask and size their own pools from it).
"""

from __future__ import annotations

import os
import sys
import time

__all__ = ["every_core", "pin", "pin_worker", "release", "use_cpu_cores"]

_ALL: set[int] | None = None  # the affinity before use_cpu_cores, to give back


def _backend_started() -> bool:
    if "jax" not in sys.modules:
        return False
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge._backends)
    except (ImportError, AttributeError):  # pragma: no cover - another jax layout
        return False


def _idle_ticks() -> dict[int, int]:
    """Idle (and I/O wait) clock ticks of each CPU so far, from ``/proc/stat``."""
    out = {}
    with open("/proc/stat", encoding="ascii") as f:
        for line in f:
            name, *fields = line.split()
            if name.startswith("cpu") and name != "cpu":
                out[int(name[3:])] = int(fields[3]) + int(fields[4])
    return out


def _least_busy(n: int, allowed: list[int], sample: float) -> list[int]:
    try:
        before = _idle_ticks()
        time.sleep(sample)
        after = _idle_ticks()
    except (OSError, ValueError, IndexError):  # no /proc/stat: the first allowed ones
        return allowed[:n]
    idle = {c: after.get(c, 0) - before.get(c, 0) for c in allowed}
    return sorted(sorted(allowed, key=lambda c: -idle[c])[:n])


def _set_all_threads(cores: set[int]) -> None:
    # sched_setaffinity(0, ...) sets the calling thread only; the others (pools started by
    # imports) are set one by one.
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = [0]
    for tid in tids:
        try:
            os.sched_setaffinity(tid, cores)
        except OSError:  # a thread that has just ended
            pass


def use_cpu_cores(
    n: int | None = 1, *, sample: float = 0.1, strict: bool = True
) -> list[int] | None:
    """Compute on ``n`` CPU cores, the least busy ones now (``None``: leave the process as
    it is). Call it before the first JAX computation of the process.

    Arguments:
        n: the number of cores (>= 1); more than the process may use means all of them.
        sample: seconds over which the cores' idle time is compared.
        strict: raise if JAX's backend has already started; ``False``: change nothing
            then, and return ``None`` (the command line, called from a running program).

    Returns:
        The cores chosen, or ``None`` where nothing was changed (``n`` None, a platform
        without CPU affinity such as macOS, or a started backend with ``strict=False``).

    Raises:
        ValueError: ``n`` is not a positive integer.
        RuntimeError: JAX's backend has already started; its thread pools are sized.
    """
    global _ALL
    if n is None or not hasattr(os, "sched_setaffinity"):
        return None
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n: the number of CPU cores must be a positive integer, got {n!r}")
    if _backend_started():
        if not strict:
            return None
        raise RuntimeError(
            "use_cpu_cores must run before the first JAX computation of the process (JAX's "
            "CPU backend has started and sized its thread pools); call it first thing"
        )
    allowed = sorted(os.sched_getaffinity(0))
    _ALL = set(allowed) if _ALL is None else _ALL
    if n >= len(allowed):
        return allowed
    cores = _least_busy(n, allowed, sample)
    _set_all_threads(set(cores))
    return cores


def release() -> None:
    """Give every thread of the process the cores it had before :func:`use_cpu_cores`
    (the pools already sized stay as they are; processes started later size theirs)."""
    if _ALL is not None and hasattr(os, "sched_setaffinity"):
        _set_all_threads(_ALL)


def every_core() -> list[int]:
    """The cores the process may use, as before :func:`use_cpu_cores` (empty where the
    platform has no CPU affinity)."""
    if not hasattr(os, "sched_getaffinity"):
        return []
    return sorted(_ALL if _ALL is not None else os.sched_getaffinity(0))


def pin_worker(counter, cores: list[int]) -> None:
    """Initializer of a worker process: the ``k``-th worker started computes on
    ``cores[k % len(cores)]`` alone (``counter``: a shared ``multiprocessing.Value``), so
    workers neither share a core nor spread XLA's threads over each other's."""
    with counter.get_lock():
        k = counter.value
        counter.value += 1
    pin(k, cores)


def pin(k: int, cores: list[int]) -> None:
    """Compute on ``cores[k % len(cores)]`` alone (nothing where there is no affinity)."""
    if cores and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {cores[k % len(cores)]})
