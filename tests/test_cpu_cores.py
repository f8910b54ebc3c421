"""Where JAX computes: jaxslip._cpu.use_cpu_cores and the command line's --cpu-cores."""

import os
import subprocess
import sys

import pytest

from jaxslip.cli import main

pytestmark = pytest.mark.skipif(
    not hasattr(os, "sched_setaffinity"), reason="no CPU affinity on this platform"
)

_SCRIPT = """
import os, threading
from jaxslip._cpu import release, use_cpu_cores
every = os.sched_getaffinity(0)
cores = use_cpu_cores(1, sample=0.05)
assert len(cores) == 1 and cores[0] in every, cores
assert os.sched_getaffinity(0) == set(cores)
seen = []
t = threading.Thread(target=lambda: seen.append(os.sched_getaffinity(0)))
t.start(); t.join()
assert seen == [set(cores)]  # threads started later (XLA's pools) inherit it
import jax, jax.numpy as jnp
float(jnp.ones(3).sum())  # the backend starts
try:
    use_cpu_cores(1)
except RuntimeError as e:
    assert "before the first JAX computation" in str(e)
else:
    raise AssertionError("no error once the backend runs")
assert use_cpu_cores(1, strict=False) is None
release()
assert os.sched_getaffinity(0) == every
print("ok", len(every))
"""


def test_one_core_before_jax_starts_and_an_error_after():
    env = {k: v for k, v in os.environ.items() if k != "PYTEST_XDIST_WORKER"}
    p = subprocess.run(
        [sys.executable, "-c", _SCRIPT], capture_output=True, text=True, env=env, timeout=120
    )
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith("ok")


def test_the_number_of_cores_is_checked():
    from jaxslip._cpu import use_cpu_cores

    assert use_cpu_cores(None) is None
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="positive integer"):
            use_cpu_cores(bad)


def test_cpu_cores_on_the_command_line(capsys, tmp_path):
    assert main(["run", "x.yaml", "--out", str(tmp_path), "--cpu-cores", "0"]) == 2
    assert "--cpu-cores: must be a positive integer or all, got '0'" in capsys.readouterr().err
    assert main(["run", "--help"]) == 0
    assert "--cpu-cores N" in capsys.readouterr().out


def _affinity(_):
    import time

    time.sleep(0.3)  # long enough that both workers take tasks
    return os.getpid(), tuple(sorted(os.sched_getaffinity(0)))


def test_process_workers_compute_on_cores_of_their_own():
    from jaxslip._cpu import every_core
    from jaxslip.simulation.executors import ProcessExecutor

    cores = every_core()
    with ProcessExecutor(2) as ex:
        seen = dict(a for _, a in ex.map(_affinity, range(6)))
    assert all(len(a) == 1 and a[0] in cores for a in seen.values()), seen
    if len(cores) >= 2 and len(seen) == 2:  # two workers: two different cores
        assert len(set(seen.values())) == 2, seen
