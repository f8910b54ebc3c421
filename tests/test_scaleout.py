"""Scale-out of sweeps: a Dask cluster's workers, and one chunk over several local devices.

The problem is small on purpose (a single wheel under a constant torque, Tsit5, 2 s): a
2 x 6 grid over (mu_peak, tau) in 6 chunks of 2, so that compilation, not solving, is
most of the time. Failures are injected from the host inside the traced builder through
``jax.pure_callback`` (a member range that raises, a chunk that hangs until killed, a
worker process that dies once): the callback returns its input, so the numbers are those
of the plain builder.
"""

import functools
import json
import os
import queue
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import xarray as xr

import jaxslip as js
from jaxslip.simulation.executors import AbstractExecutor, DaskExecutor, InProcessExecutor
from jaxslip.simulation.integrate import TRACE_COUNTS
from jaxslip.simulation.sweeps import open_sweep

CONFIG = js.SolverConfig("Tsit5", rtol=1e-8, atol=1e-10, max_steps=4096)
T1, N_SAVE, CHUNK = 2.0, 21, 2
GRID = {"mu_peak": [0.3, 0.8], "tau": [0.0, 0.5, 1.0, 1.5, 2.0, 2.5]}  # N m
N_CHUNKS = 6
VARIABLES = ("v_end", "peak_abs_slip", "status", "num_steps")
HERE = Path(__file__).resolve().parent


def _hook(poison_from, hang_from, kill_marker, tau):
    """Host side of :class:`Builder`'s callback: one call per chunk, ``tau`` batched."""
    tau = np.asarray(tau)
    if poison_from is not None and tau.max() >= poison_from:
        raise ValueError(f"poisoned member: tau = {tau.max()} N m >= {poison_from}")
    if hang_from is not None and tau.min() >= hang_from:
        time.sleep(600)  # until the test kills this process
    if kill_marker is not None and tau.max() >= 1.75:
        try:  # the first such chunk anywhere kills its worker process, once
            os.close(os.open(kill_marker, os.O_CREAT | os.O_EXCL))
        except FileExistsError:
            pass
        else:
            os._exit(1)
    return tau


class Builder(eqx.Module):
    """A single wheel (paper's, mu_peak swept) under a constant axle torque ``tau``, N m,
    rolling at 1 m/s at t = 0; optionally with a host hook (see :func:`_hook`)."""

    poison_from: float | None = eqx.field(static=True, default=None)
    hang_from: float | None = eqx.field(static=True, default=None)
    kill_marker: str | None = eqx.field(static=True, default=None)

    def __call__(self, p):
        tau = p["tau"]
        if (self.poison_from, self.hang_from, self.kill_marker) != (None, None, None):
            hook = functools.partial(_hook, self.poison_from, self.hang_from, self.kill_marker)
            tau = jax.pure_callback(
                hook, jax.ShapeDtypeStruct(tau.shape, tau.dtype), tau, vmap_method="broadcast_all"
            )
        model = js.SingleWheel(
            curve=js.PiecewiseLinear(mu_peak=p["mu_peak"]), torque=js.Constant(tau)
        )
        return model, jnp.array([0.0, 1.0, 0.0, 1.0 / 0.3])


def metrics(model, sol):
    return {
        "v_end": sol.ys[-1, 1],
        "peak_abs_slip": jnp.max(jnp.abs(jax.vmap(model.slip)(sol.ys))),
    }


def run(build=None, **kw):
    kw = {"metrics": metrics, "t1": T1, "n_save": N_SAVE, "config": CONFIG,
          "chunk_size": CHUNK, "progress": False, **kw}  # fmt: skip
    return js.sweep(Builder() if build is None else build, GRID, **kw)


def assert_same(ds, ref, exact=True, members=slice(None)):
    for name in VARIABLES:
        a, b = ds[name].values[members], ref[name].values[members]
        if exact or name in ("status", "num_steps"):
            np.testing.assert_array_equal(a, b, err_msg=name)
        else:
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=0, err_msg=name)


@pytest.fixture(scope="module")
def baseline():
    res = run(executor=InProcessExecutor())
    assert res.complete and res.ok.all()
    # The grid spans real differences: mu_peak 0.3 slips more under the same torque.
    slip = res.to_grid("peak_abs_slip").values
    assert (slip[0, 1:] > slip[1, 1:]).all()
    return res.dataset


@pytest.fixture
def dask():
    return pytest.importorskip("distributed")


# ------------------------------------------------------------------------- arguments


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"address": "localhost"}, "address must be None, 'local' or a scheduler address"),
        ({"n_workers": 0}, "n_workers must be an integer >= 1"),
        ({"threads_per_worker": 1.5}, "threads_per_worker must be an integer >= 1"),
        ({"retries": -1}, "retries must be an integer >= 0"),
        ({"processes": "yes"}, "processes must be true or false"),
    ],
)
def test_dask_executor_rejects_bad_arguments(kw, match):
    with pytest.raises(ValueError, match=match):
        DaskExecutor(**kw)


def test_bad_device_counts_raise():
    with pytest.raises(ValueError, match=r"chunk_size \(2\) must be a multiple of devices \(4\)"):
        run(devices=4)
    with pytest.raises(ValueError, match="devices must be an integer >= 1"):
        run(devices=0)
    n = len(jax.local_devices())
    with pytest.raises(ValueError, match=f"devices={2 * n} but this process has {n} local"):
        run(devices=2 * n, chunk_size=2 * n)


# ------------------------------------------------------------------------- dask


def test_thread_workers_equal_in_process(dask, baseline, tmp_path):
    before = TRACE_COUNTS["sweep_chunk"]
    with DaskExecutor("local", n_workers=2, processes=False) as ex:
        stored = run(executor=ex, store=tmp_path / "s.zarr")
        in_memory = run(executor=ex)  # the same cluster again; the client writes
    # Thread workers share this process's compiled chunk solve: nothing was retraced.
    assert TRACE_COUNTS["sweep_chunk"] == before
    assert sorted(e["chunk"] for e in ex.task_log) == sorted(2 * list(range(N_CHUNKS)))
    for res in (stored, in_memory):
        assert res.complete and res.chunk_errors == {}
        assert_same(res.dataset, baseline)
    disk = open_sweep(tmp_path / "s.zarr")
    assert_same(disk, baseline)
    assert disk["done"].values.all() and (disk["error"].values == "").all()


@pytest.mark.slow  # 16 s (two workers compiling); thread workers below share the same code path
def test_two_process_workers_equal_in_process_and_compile_once(dask, baseline, tmp_path):
    plain = Builder()

    def build(p):  # a closure: pickled by value, a new object in every unpickling
        return plain(p)

    with DaskExecutor("local", n_workers=2, threads_per_worker=1) as ex:
        res = run(build, executor=ex, store=tmp_path / "s.zarr")
    assert res.complete
    assert_same(res.dataset, baseline, exact=False)
    log = ex.task_log
    assert sorted(e["chunk"] for e in log) == list(range(N_CHUNKS))
    per_worker = {}
    for e in log:
        per_worker.setdefault(e["pid"], []).append(e["traces"])
    assert os.getpid() not in per_worker
    # Compiled once per worker process, however many chunks it served.
    assert all(max(t) == 1 for t in per_worker.values()), per_worker
    assert max(len(t) for t in per_worker.values()) >= 2


def test_poisoned_chunks_are_marked_failed_and_the_rest_complete(dask, baseline, tmp_path):
    store = tmp_path / "s.zarr"
    with DaskExecutor("local", n_workers=2, processes=False, retries=1) as ex:
        with pytest.warns(RuntimeWarning, match="2 of 6 sweep chunks failed"):
            res = run(Builder(poison_from=2.25), executor=ex, store=store)
        # Chunks 2 and 5 hold tau = 2.5 N m (once per mu_peak).
        assert sorted(e["chunk"] for e in ex.task_log) == [0, 1, 3, 4]
        assert not res.complete and sorted(res.chunk_errors) == [2, 5]
        assert all("poisoned member: tau = 2.5" in m for m in res.chunk_errors.values())
        bad = [4, 5, 10, 11]
        good = [i for i in range(12) if i not in bad]
        np.testing.assert_array_equal(res.dataset["status"].values[bad], -2)
        assert np.isnan(res.dataset["v_end"].values[bad]).all()
        assert_same(res.dataset, baseline, exact=False, members=good)
        failures = res.failures()
        assert [f["member"] for f in failures] == bad
        assert {f["result"] for f in failures} == {"chunk_failed"}
        assert "poisoned member" in failures[0]["message"]
        disk = open_sweep(store)
        np.testing.assert_array_equal(disk["done"].values, [1, 1, 0, 1, 1, 0])
        assert "poisoned member" in str(disk["error"].values[2])

        # Resume with the builder fixed: only the failed chunks run, and the errors clear.
        ex.task_log.clear()
        fixed = run(executor=ex, store=store)
    assert sorted(e["chunk"] for e in ex.task_log) == [2, 5]
    assert fixed.complete and fixed.chunk_errors == {} and fixed.failures() == []
    assert_same(fixed.dataset, baseline, exact=False)
    assert (open_sweep(store)["error"].values == "").all()


_CLIENT = """\
import sys
sys.path.insert(0, {tests!r})
import jax
jax.config.update("jax_enable_x64", True)
from test_scaleout import Builder, run
from jaxslip.simulation.executors import DaskExecutor

def progress(done, total):
    print("done", done, flush=True)

# Chunks whose torques are all >= 0.25 N m hang: only chunks 0 and 3 can finish.
with DaskExecutor("local", n_workers=1, processes=False) as ex:
    run(Builder(hang_from=0.25), executor=ex, store={store!r}, progress=progress)
"""


def test_resume_after_the_client_is_killed(dask, baseline, tmp_path):
    store = tmp_path / "s.zarr"
    script = tmp_path / "client.py"
    script.write_text(_CLIENT.format(tests=str(HERE), store=str(store)))
    proc = subprocess.Popen(
        [sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    lines = queue.Queue()
    threading.Thread(target=lambda: lines.put(proc.stdout.readline()), daemon=True).start()
    try:
        try:  # the first line comes once a chunk is in the store
            line = lines.get(timeout=240)
        except queue.Empty:
            pytest.fail("no chunk was done within 240 s")
        assert line.startswith("done"), proc.stderr.read() if proc.poll() is not None else line
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    done = open_sweep(store)["done"].values
    assert 1 <= done.sum() <= 2 and not done[[1, 2, 4, 5]].any(), done

    with DaskExecutor("local", n_workers=1, processes=False) as ex:
        res = run(executor=ex, store=store)
    assert sorted(e["chunk"] for e in ex.task_log) == [i for i in range(N_CHUNKS) if not done[i]]
    assert res.complete
    assert_same(res.dataset, baseline, exact=False)


@pytest.mark.slow  # 16 s; recovery from a lost client: test_resume_after_the_client_is_killed
def test_a_worker_killed_mid_sweep_is_survived(dask, baseline, tmp_path):
    """The first chunk with tau >= 1.75 N m kills its worker process (once): Dask restarts
    the worker and reschedules the chunk, which rewrites its region from scratch."""
    marker = tmp_path / "killed"
    with DaskExecutor("local", n_workers=2) as ex:
        res = run(Builder(kill_marker=str(marker)), executor=ex, store=tmp_path / "s.zarr")
    assert marker.exists()  # a worker really died
    assert res.complete and res.chunk_errors == {}
    assert sorted(e["chunk"] for e in ex.task_log) == list(range(N_CHUNKS))
    assert_same(res.dataset, baseline, exact=False)


def test_a_store_without_an_error_variable_resumes(baseline, tmp_path):
    """Stores written before chunk failures were recorded get the variable on resume."""
    import shutil

    store = tmp_path / "old.zarr"
    run(store=store)
    shutil.rmtree(store / "error")
    ds = xr.open_zarr(store, consolidated=False)
    assert "error" not in ds and ds.attrs["fingerprint"]
    res = run(store=store)
    assert res.complete and (res.dataset["error"].values == "").all()
    assert res.dataset.attrs["fingerprint"] == ds.attrs["fingerprint"]
    assert_same(res.dataset, baseline)


# ------------------------------------------------------------------------- devices


_SHARDED = """\
import json, sys
sys.path.insert(0, {tests!r})
import jax
jax.config.update("jax_enable_x64", True)
assert len(jax.devices()) == 4, jax.devices()
from test_scaleout import run, VARIABLES
out = {{}}
for name, kw in {{"sharded": dict(chunk_size=4, devices=4), "one_device": dict(chunk_size=4),
                 "per_device_width": dict(chunk_size=1)}}.items():
    ds = run(keep_trajectories=True, **kw).dataset
    out[name] = {{v: ds[v].values.tolist() for v in (*VARIABLES, "ys")}}
print("RESULT " + json.dumps(out))
"""


@pytest.mark.slow  # 17 s (a subprocess with 4 fake devices compiles the sweep again)
def test_sharded_over_fake_devices_equals_one_device(tmp_path):
    """shard_map over 4 CPU devices (one member each): the same numbers and statuses as
    one device; exactly those of one device vmapping one member at a time."""
    script = tmp_path / "sharded.py"
    script.write_text(_SHARDED.format(tests=str(HERE)))
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=4"}
    proc = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, env=env, timeout=300
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    assert proc.returncode == 0 and lines, proc.stderr[-3000:]
    out = json.loads(lines[0][7:])
    sharded, one, width = out["sharded"], out["one_device"], out["per_device_width"]
    assert sharded["status"] == one["status"] == [0] * 12
    for v in (*VARIABLES, "ys"):
        np.testing.assert_array_equal(sharded[v], width[v], err_msg=v)
    for v in ("v_end", "peak_abs_slip", "ys"):
        np.testing.assert_allclose(sharded[v], one[v], rtol=1e-9, atol=1e-12, err_msg=v)
    np.testing.assert_allclose(sharded["num_steps"], one["num_steps"], rtol=0.02)


def test_sharded_fingerprint_differs(baseline, tmp_path):
    """Rounding depends on the vmapped width, so a store made with other devices is refused
    (one device is checked in-process; the sharded solve itself in the test above)."""
    store = tmp_path / "s.zarr"
    run(store=store, chunk_size=2)
    with pytest.raises(ValueError, match="holds a different sweep"):
        run(store=store, chunk_size=2, devices=2, executor=_NoRun())


class _NoRun(AbstractExecutor):
    def map(self, task, chunks):
        raise AssertionError("should not run")


# ------------------------------------------------------------------------- CLI


CONFIGS = Path(__file__).resolve().parent.parent / "configs"

_ROBOT = """\
name: executor_test
experiment: robot
model: {{traction: {{model: piecewise_linear, mu_peak: 0.8}}}}
controller: {{law: model_based, kp: 2.0}}
reference: {{path: circle, radius: 2.0, period: 20.0}}
time: {{t1: 2.0, n_save: 21}}
solver: {{max_steps: 400}}
{executor}
"""


@pytest.mark.parametrize(
    "section, expected",
    [
        ("executor: {kind: cluster}", "executor.kind: unknown value 'cluster'; allowed: "
         "in_process, processes, dask"),
        ("executor: {kind: processes, address: local}",
         "executor.address: is only for kind: dask (kind is processes)"),
        ("executor: {kind: dask, address: somewhere}",
         "executor.address: must be local or a scheduler address such as tcp://host:8786"),
        ("executor: {kind: dask, workers: 0}", "executor.workers: must be an integer >= 1"),
        ("executor: {kind: dask, threads: 2}", "executor.threads"),
    ],
)  # fmt: skip
def test_cli_executor_section_errors(capsys, tmp_path, section, expected):
    from jaxslip.cli import main

    config = tmp_path / "bad.yaml"
    config.write_text(textwrap.dedent(_ROBOT.format(executor=section)))
    code = main(["validate", str(config)])
    err = capsys.readouterr().err
    assert code == 2 and expected in err, err


def test_cli_executor_section_makes_executors():
    from jaxslip.cli.config import ExecutorConfig
    from jaxslip.simulation.executors import ProcessExecutor

    assert ExecutorConfig.model_validate({}).make() is None
    p = ExecutorConfig.model_validate({"kind": "processes", "workers": 3}).make()
    assert isinstance(p, ProcessExecutor) and p.workers == 3
    d = ExecutorConfig.model_validate({"kind": "dask", "workers": 4}).make()
    assert isinstance(d, DaskExecutor) and (d.address, d.n_workers) == ("local", 4)
    d = ExecutorConfig.model_validate({"kind": "dask", "address": "tcp://h:8786"}).make()
    assert d.address == "tcp://h:8786"


@pytest.mark.parametrize(
    "spec, section",
    [
        ("in_process", {"kind": "in_process"}),
        ("processes:3", {"kind": "processes", "workers": 3}),
        ("dask", {"kind": "dask"}),
        ("dask:local:4", {"kind": "dask", "address": "local", "workers": 4}),
        ("dask:tcp://10.0.0.5:8786", {"kind": "dask", "address": "tcp://10.0.0.5:8786"}),
    ],
)
def test_executor_flag_specs(spec, section):
    from jaxslip.cli.runner import parse_executor

    assert parse_executor(spec) == section


def test_executor_flag_replaces_the_section_and_is_checked(tmp_path, capsys):
    from jaxslip.cli.errors import UsageError
    from jaxslip.cli.runner import load_plan, parse_executor

    config = tmp_path / "c.yaml"
    config.write_text(textwrap.dedent(_ROBOT.format(executor="executor: {kind: in_process}")))
    plan, _ = load_plan(config, executor="processes:2")
    assert plan.config.executor.kind == "processes" and plan.config.executor.workers == 2
    assert plan.resolved()["executor"]["workers"] == 2  # recorded in config.resolved.yaml
    for bad in ("cluster", "processes:zero", "in_process:4"):
        with pytest.raises(UsageError, match="--executor"):
            parse_executor(bad)
    from jaxslip.cli import main

    code = main(["run", str(CONFIGS / "fit_curve.yaml"), "--out", str(tmp_path / "o"),
                 "--executor", "dask"])  # fmt: skip
    assert code == 2 and "does not fan out" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_run_with_a_dask_executor_resumes_in_process(dask, tmp_path):
    """``executor: dask`` gives the in-process numbers; the executor is not part of the
    store's identity, so the same folder then resumes (nothing left) without it."""
    import contextlib
    import io

    from jaxslip.cli import main

    grid = "sweep: {grid: {controller.kp: [1.0, 2.0, 3.0]}, chunk_size: 2}\n"
    runs = {}
    for name, section in [("dask", "executor: {kind: dask, workers: 1}"), ("plain", "")]:
        config = tmp_path / f"{name}.yaml"
        config.write_text(textwrap.dedent(_ROBOT.format(executor=section)) + grid)
        out = tmp_path / name
        with contextlib.redirect_stderr(io.StringIO()):
            assert main(["run", str(config), "--out", str(out), "--quiet"]) == 0
        runs[name] = (config, out)
    a = open_sweep(runs["dask"][1] / "sweep.zarr")
    b = open_sweep(runs["plain"][1] / "sweep.zarr")
    for v in ("max_radial_error_m", "rms_tracking_error_m", "status"):
        np.testing.assert_allclose(a[v].values, b[v].values, rtol=1e-12, err_msg=v)
    with contextlib.redirect_stderr(io.StringIO()):
        assert main(["run", str(runs["plain"][0]), "--out", str(runs["dask"][1]), "-q"]) == 0
    summary = json.loads((runs["dask"][1] / "summary.json").read_text())
    assert summary["sweep_run"]["chunks_computed"] == 0
