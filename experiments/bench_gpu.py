"""GPU benchmark in one call: the Table I circle sweep at 1e3-1e6 members and the loader sweep,
on the accelerator, beside the CPU of the same machine.

Made for a device lent for a few minutes: everything runs in one command of at most
``--budget`` seconds (default 420, under the 8 minutes a call may take), sizes are tried in
increasing order and a size is skipped once the rate measured so far says it would not fit
in what is left, and each result is appended to the JSON-lines file as soon as it is
measured (a killed run keeps what it finished).

* circle: :func:`jaxslip.sweep` of ``experiments/bench_sweep.py``'s closed loop (the robot
  of Balakrishna & Ghosal under the model-based law, a 2 m circle in 20 s, rtol 1e-6, 201
  saved points, Rodas5 with ``linear_solver="gauss_jordan"``), members on the mu_peak x Kp grid;
  per size: the first call (compilation included) and the members/s of a second call; the
  max radial errors of the first 1000 members are compared with the CPU's;
* loader: :func:`jaxslip.simulate_batch` of ``experiments/bench_loader.py``'s rides (6
  speeds x payloads x road seeds, 6 s) on the device, vmapped in lockstep (on the CPU
  one ride after another, ``group_size=1``);
* cpu: the same circle sweep at ``--cpu-members`` and the loader sweep in a subprocess with
  ``JAX_PLATFORMS=cpu`` (the machine's own cores), for the ratio.

    python experiments/bench_gpu.py                                   # on the device
    python experiments/bench_gpu.py --sizes 16 64 --chunk 16 --cpu-members 16 --loader-seeds 1
                                                                      # a quick check on CPU

Rows go to ``experiments/results/bench_gpu.jsonl`` (``--out``); a table is printed at the end.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"


def _append(path: Path, row: dict) -> None:
    with open(path, "a") as f:  # one line per result: a crash keeps the finished ones
        f.write(json.dumps(row) + "\n")
    print("  " + json.dumps({k: v for k, v in row.items() if k != "max_radial_error"}), flush=True)


def circle(n: int, chunk: int, take: int = 0) -> dict:
    """The circle sweep of the grid of ``n`` members (its first ``take`` only, if given):
    first call (with compilation) and a timed rerun."""
    import jax
    from bench_sweep import ATOL, N_SAVE, RTOL, T1, build, grid, metrics

    import jaxslip as js
    from jaxslip.simulation.sweeps import MemberList

    M, K, _, _ = grid(n)
    if take:
        M, K = M[:take], K[:take]
    grid_n, n = n, len(M)
    cfg = js.SolverConfig(solver="Rodas5", rtol=RTOL, atol=ATOL, linear_solver="gauss_jordan")
    members = MemberList.from_dict({"mu_peak": M, "kp": K})
    kw = dict(metrics=metrics, t1=T1, n_save=N_SAVE, config=cfg, chunk_size=min(chunk, n),
              progress=False)  # fmt: skip
    tic = time.perf_counter()
    js.sweep(build, members, **kw)
    first = time.perf_counter() - tic
    tic = time.perf_counter()
    res = js.sweep(build, members, **kw)
    wall = time.perf_counter() - tic
    ds = res.dataset
    return {
        "case": "circle", "members": n, "grid": grid_n, "chunk": min(chunk, n), "backend": jax.default_backend(),
        "device": str(jax.devices()[0]), "first_call_s": first, "run_s": wall,
        "members_per_s": n / wall, "failed": int((ds["status"].values != 0).sum()),
        "steps_mean": float(ds["num_steps"].values.mean()),
        "max_radial_error": ds["max_radial_error"].values[:1000].tolist(),
    }  # fmt: skip


def loader(seeds: int) -> dict:
    """The loader sweep (6 speeds x seeds rides of 6 s) in one solve: vmapped in lockstep
    on a device, one ride after another on the CPU (``group_size=1``, the loader configs'
    choice there: the rides' step counts differ some sixtyfold)."""
    import dataclasses

    import jax
    from bench_loader import CONFIG, ride_models

    import jaxslip

    cpu = jax.default_backend() == "cpu"
    config = dataclasses.replace(CONFIG, group_size=1 if cpu else None)

    sweep = ride_models([5.0, 10.0, 15.0, 20.0, 25.0, 30.0], [0.0], "D", list(range(seeds)),
                        smooth=True)  # fmt: skip
    ts = np.linspace(0.0, 6.0, 301)

    def run():
        s = jaxslip.simulate_batch(sweep.models, t1=6.0, ts=ts, config=config)
        s.ys.block_until_ready()
        return s

    tic = time.perf_counter()
    run()
    first = time.perf_counter() - tic
    tic = time.perf_counter()
    s = run()
    wall = time.perf_counter() - tic
    n = len(sweep.index)
    return {"case": "loader", "members": n, "backend": jax.default_backend(),
            "device": str(jax.devices()[0]), "first_call_s": first, "run_s": wall,
            "members_per_s": n / wall, "failed": int(np.sum(~np.asarray(s.ok))),
            "group_size": config.group_size}  # fmt: skip


def _child(args) -> None:
    """One measurement in this process (``--child circle N`` / ``--child loader SEEDS``)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    kind, n, take = args.child[0], int(args.child[1]), int(args.child[2])
    row = circle(n, args.chunk, take) if kind == "circle" else loader(n)
    print("RESULT " + json.dumps(row), flush=True)


def _run_child(
    kind: str, n: int, chunk: int, timeout: float, cpu: bool, take: int = 0
) -> dict | None:
    env = dict(os.environ)
    if cpu:
        env["JAX_PLATFORMS"] = "cpu"
    cmd = [sys.executable, __file__, "--child", kind, str(n), str(take), "--chunk", str(chunk)]
    try:
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout,
                              cwd=HERE)  # fmt: skip
    except subprocess.TimeoutExpired:
        return {"case": kind, "members": n, "error": f"timed out after {timeout:.0f} s"}
    lines = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        return {"case": kind, "members": n, "error": proc.stderr.strip()[-1500:]}
    row = json.loads(lines[-1][len("RESULT ") :])
    row["cpu_subprocess"] = cpu
    return row


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10_000, 100_000, 1_000_000])
    ap.add_argument("--chunk", type=int, default=65_536, help="members per compiled solve")
    ap.add_argument("--cpu-members", type=int, default=256, help="circle members on the CPU")
    ap.add_argument("--cpu-chunk", type=int, default=256)
    ap.add_argument("--loader-seeds", type=int, default=8, help="rides = 6 x seeds")
    ap.add_argument("--budget", type=float, default=420.0, help="s for the whole call")
    ap.add_argument("--out", default=str(RESULTS / "bench_gpu.jsonl"))
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        return _child(args)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    t_end = time.perf_counter() + args.budget
    left = lambda: t_end - time.perf_counter()  # noqa: E731
    rows = []
    stamp = {"started": time.strftime("%Y-%m-%d %H:%M:%S")}

    def record(row):
        if row is not None:
            row.update(stamp)
            rows.append(row)
            _append(out, row)

    # The CPU reference first (small, bounded: the first members of the smallest size's
    # grid), then the device's sizes in increasing order.
    sizes = sorted(args.sizes)
    record(_run_child("circle", sizes[0], args.cpu_chunk, 0.25 * left(), cpu=True,
                      take=min(args.cpu_members, sizes[0])))  # fmt: skip
    rate = None  # device members/s so far
    for n in sizes:
        need = 60.0 if rate is None else 60.0 + 2.2 * n / rate  # compile + two calls
        if need > left() - 30.0:
            record({"case": "circle", "members": n, "skipped": f"would take ~{need:.0f} s, "
                    f"{left():.0f} s left"})  # fmt: skip
            continue
        row = _run_child("circle", n, args.chunk, left() - 20.0, cpu=False)
        record(row)
        if row and "members_per_s" in row:
            rate = row["members_per_s"]
    if left() > 90.0:
        record(_run_child("loader", args.loader_seeds, args.chunk, left() - 30.0, cpu=False))
    if left() > 60.0:
        record(_run_child("loader", args.loader_seeds, args.chunk, left() - 10.0, cpu=True))
    # Accuracy: the device's max radial errors against the CPU's on the members both ran
    # (the first members of one grid).
    cpu = next((r for r in rows if r.get("cpu_subprocess") and r["case"] == "circle"), None)
    for r in rows:
        same = cpu is not None and r.get("grid") == cpu.get("grid")
        if same and r.get("case") == "circle" and not r.get("cpu_subprocess") and "run_s" in r:
            k = min(len(cpu["max_radial_error"]), len(r["max_radial_error"]))
            a, b = np.array(cpu["max_radial_error"][:k]), np.array(r["max_radial_error"][:k])
            r["max_rel_diff_vs_cpu"] = float(np.max(np.abs(a - b) / np.maximum(np.abs(a), 1e-12)))
            _append(out, {"case": "accuracy", "members": r["members"], "compared": k,
                          "max_rel_diff_vs_cpu": r["max_rel_diff_vs_cpu"], **stamp})  # fmt: skip
    print(f"\n{'case':7s} {'members':>9s} {'where':>6s} {'1st call s':>10s} {'run s':>8s} "
          f"{'members/s':>10s} {'failed':>6s}  vs CPU")  # fmt: skip
    for r in rows:
        where = "cpu" if r.get("cpu_subprocess") else r.get("backend", "-")
        if "run_s" not in r:
            print(
                f"{r['case']:7s} {r['members']:9d} {where:>6s}  {r.get('skipped') or r.get('error')}"
            )
            continue
        print(f"{r['case']:7s} {r['members']:9d} {where:>6s} {r['first_call_s']:10.1f} "
              f"{r['run_s']:8.2f} {r['members_per_s']:10.1f} {r['failed']:6d}  "
              f"{r.get('max_rel_diff_vs_cpu', '')}")  # fmt: skip


if __name__ == "__main__":
    main()
