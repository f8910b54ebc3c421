"""Benchmark: the bench_sweep problem scaled out, in-process against Dask workers and devices.

The sweep is that of ``experiments/bench_sweep.py`` (imported, not copied): the Table I
circle over a mu_peak x Kp grid, Rodas5 with ``linear_solver="gauss_jordan"``, rtol 1e-6,
atol 1e-8, 201 saves, each member reduced to its maximum radial error; 1024 members in
chunks of 256, into a zarr store (as the CLI runs it). Methods, each in its own process:

* ``in-process``: :class:`jaxslip.simulation.executors.InProcessExecutor`, one device;
* ``devices-1`` / ``devices-2``: the same in a process started with two fake CPU devices
  (``XLA_FLAGS=--xla_force_host_platform_device_count=2``), unsharded and with
  ``sweep(devices=2)`` (``shard_map``: each device solves half of every chunk);
* ``dask-1`` / ``dask-2``: :class:`jaxslip.simulation.executors.DaskExecutor` on a local cluster of 1 or
  2 worker processes (one thread each), the workers writing their chunks into the store.

Every method first compiles (one chunk in-process; for Dask a first full sweep, which
also starts the cluster and compiles in every worker, reported as ``cold s``), then runs
the full sweep ``--repeat`` times, each into a fresh store; members/s is from the fastest
of those runs (the median is in the JSON), since on a shared machine other jobs only ever
slow a run down. Overhead per chunk is ``(wall - sum of chunk solve times / parallel) /
chunks``, ``parallel`` the workers or 1: what a chunk costs beyond its solve (the store's
creation, writes and read-back; for Dask also scheduling, pickling and the trip back).

    python experiments/bench_scaleout.py                # 1024 members, chunks of 256
    python experiments/bench_scaleout.py --members 256 --chunk 64
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import bench_sweep as bs  # noqa: E402  (the problem definition)

METHODS = ("in-process", "devices-1", "devices-2", "dask-1", "dask-2")


def _sweep_kw(chunk: int):
    import jaxslip as js

    cfg = js.SolverConfig(solver="Rodas5", rtol=bs.RTOL, atol=bs.ATOL, max_steps=16384,
                          linear_solver="gauss_jordan")  # fmt: skip
    return dict(metrics=bs.metrics, t1=bs.T1, n_save=bs.N_SAVE, config=cfg, chunk_size=chunk,
                progress=False)  # fmt: skip


def _cpu_s(executor=None) -> float:
    """CPU seconds used so far by this process and, with a Dask executor, its workers."""
    total = time.process_time()
    if executor is not None:
        total += sum(executor.client.run(time.process_time).values())
    return total


def worker(method: str, n_members: int, chunk: int, repeat: int) -> dict:
    import jaxslip as js
    from jaxslip.simulation.executors import DaskExecutor
    from jaxslip.simulation.sweeps import MemberList

    M, K, _, _ = bs.grid(n_members)
    members = MemberList.from_dict({"mu_peak": M, "kp": K})
    first = MemberList.from_dict({"mu_peak": M[:chunk], "kp": K[:chunk]})
    kw = _sweep_kw(chunk)
    n_chunks = -(-n_members // chunk)
    out: dict = {"method": method, "members": n_members, "chunk": chunk, "chunks": n_chunks}
    tmp = Path(tempfile.mkdtemp(prefix="bench_scaleout_"))
    if method.startswith("dask"):
        workers = int(method.split("-")[1])
        tic = time.perf_counter()
        with DaskExecutor("local", n_workers=workers, threads_per_worker=1) as ex:
            js.sweep(bs.build, members, executor=ex, store=tmp / "cold.zarr", **kw)
            out["cold_s"] = time.perf_counter() - tic
            ex.task_log.clear()
            runs = []
            for r in range(repeat):
                cpu = _cpu_s(ex)
                tic = time.perf_counter()
                res = js.sweep(bs.build, members, executor=ex, store=tmp / f"{r}.zarr", **kw)
                runs.append((time.perf_counter() - tic, res, _cpu_s(ex) - cpu))
            log = list(ex.task_log)
        out["parallel"] = workers
        out["worker_pids"] = sorted({e["pid"] for e in log})
        out["traces_per_worker"] = {str(e["pid"]): e["traces"] for e in log}
    else:
        devices = 2 if method == "devices-2" else None
        import jax

        out["local_devices"] = len(jax.local_devices())
        tic = time.perf_counter()
        js.sweep(bs.build, first, devices=devices, **kw)  # compiles the chunk solve
        out["cold_s"] = time.perf_counter() - tic
        runs = []
        for r in range(repeat):
            cpu = _cpu_s()
            tic = time.perf_counter()
            res = js.sweep(bs.build, members, devices=devices, store=tmp / f"{r}.zarr", **kw)
            runs.append((time.perf_counter() - tic, res, _cpu_s() - cpu))
        out["parallel"] = 1
    out["run_s_all"] = [w for w, _, _ in runs]
    out["run_s_median"] = float(np.median(out["run_s_all"]))
    out["run_s"], res, out["cpu_s"] = min(runs, key=lambda x: x[0])
    out["cores_busy"] = out["cpu_s"] / out["run_s"]
    solve_s = res.timings["first_chunk_s"] + res.timings["other_chunks_s"]
    out["chunk_solve_s"] = solve_s
    out["overhead_per_chunk_s"] = (out["run_s"] - solve_s / out["parallel"]) / n_chunks
    ds = res.dataset
    out["max_radial_error"] = ds["max_radial_error"].values.tolist()
    out["status"] = ds["status"].values.tolist()
    out["steps_max"] = int(ds["num_steps"].values.max())
    out["complete"] = res.complete
    out["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out


def main(argv=None):
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--members", type=int, default=1024)
    p.add_argument("--chunk", type=int, default=256)
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--repeat", type=int, default=3, help="timed sweeps per method")
    p.add_argument("--json", default=str(HERE / "results" / "bench_scaleout.json"))
    p.add_argument("--worker", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        print("RESULT " + json.dumps(worker(args.worker, args.members, args.chunk, args.repeat)))
        return

    load_before = os.getloadavg()
    results = {}
    for m in args.methods.split(","):
        if m not in METHODS:
            raise SystemExit(f"--methods: unknown method {m!r}; allowed: {', '.join(METHODS)}")
        env = os.environ.copy()
        if m.startswith("devices"):
            env["XLA_FLAGS"] = (
                env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"
            ).strip()
        cmd = [sys.executable, __file__, "--worker", m, "--members", str(args.members),
               "--chunk", str(args.chunk), "--repeat", str(args.repeat)]  # fmt: skip
        print(f"running {m} ...", file=sys.stderr, flush=True)
        tic = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=1800)
        line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
        if proc.returncode != 0 or not line:
            print(proc.stderr[-3000:], file=sys.stderr)
            raise SystemExit(f"{m} failed")
        results[m] = json.loads(line[0][7:])
        results[m]["process_s"] = time.perf_counter() - tic
    load_after = os.getloadavg()

    ref = results.get("in-process")
    print(
        f"\nbench_sweep's circle sweep: {args.members} members in chunks of {args.chunk}, "
        f"into a zarr store; {os.cpu_count()} CPU cores, load average {load_before[0]:.1f} "
        f"before / {load_after[0]:.1f} after\n"
    )
    header = (f"{'method':<12}{'members/s':>10}{'run s':>8}{'median s':>9}{'cores':>7}{'cold s':>8}"
              f"{'solve s':>9}{'overhead/chunk s':>18}{'max|dErr| m':>13}{'same status':>13}")  # fmt: skip
    print(header)
    for m, r in results.items():
        rate = r["members"] / r["run_s"]
        if ref is not None:
            a, b = np.asarray(r["max_radial_error"]), np.asarray(ref["max_radial_error"])
            track = b < 1.0  # members that stay on the circle (the others are chaotic)
            derr = float(np.nanmax(np.abs(a - b)[track])) if track.any() else float("nan")
            same = r["status"] == ref["status"]
        else:
            derr, same = float("nan"), None
        r["members_per_s"] = rate
        r["max_abs_dErr_tracking_m"] = derr
        print(f"{m:<12}{rate:>10.1f}{r['run_s']:>8.2f}{r['run_s_median']:>9.2f}{r['cores_busy']:>7.2f}{r['cold_s']:>8.1f}{r['chunk_solve_s']:>9.2f}"
              f"{r['overhead_per_chunk_s']:>18.3f}{derr:>13.1e}{str(same):>13}")  # fmt: skip
    print(
        f"\nrun s: fastest of {args.repeat} timed sweeps (median beside it). cores: CPU "
        "seconds (all processes of the method) per second of that run. "
        "cold s: in-process and devices: compiling one chunk; dask: a first full sweep "
        "(cluster start, each worker's compilation). solve s: chunk solves summed over "
        "workers. max|dErr|: largest difference from in-process max radial error on the "
        "members that track the circle (error < 1 m)."
    )
    record = {
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(),
                    "load_average_before": load_before, "load_average_after": load_after},
        "members": args.members,
        "chunk": args.chunk,
        "repeat": args.repeat,
        "results": {m: {k: v for k, v in r.items() if k not in ("max_radial_error", "status")}
                    for m, r in results.items()},
    }  # fmt: skip
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(record, indent=1) + "\n")
    print(f"wrote {args.json}", file=sys.stderr)


if __name__ == "__main__":
    main()
