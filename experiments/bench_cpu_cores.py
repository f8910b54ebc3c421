"""Benchmark: the circle sweep's throughput with XLA's threads on every core (the default of
JAX) against one core (``jaxslip._cpu.use_cpu_cores(1)``, the CLI's default), on a quiet
machine and beside a busy process.

Each case runs ``bench_sweep.py``'s jaxslip worker (Rodas5 with ``linear_solver="gauss_jordan"``;
on the quiet machine also ``"inverse"``, LAPACK's LU; chunks of 256, rtol 1e-6; its
members/s excludes compilation: a first chunk compiles) in a fresh process, while the
machine is quiet, or while one other process keeps one core busy: a Python busy loop, or
another JAX program (a matrix product in a loop, XLA's threads on every core). SciPy's
LSODA runs the same members beside the same hogs, as the peer whose speed does not depend
on threads.

    python experiments/bench_cpu_cores.py [--members 1024] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
SWEEP = os.path.join(HERE, "bench_sweep.py")

HOGS = {
    "quiet": None,
    "python busy loop": "while True:\n    pass\n",
    "JAX program": (
        "import jax, jax.numpy as jnp\n"
        "x = jnp.ones((256, 256))\n"
        "f = jax.jit(lambda a: jnp.tanh(a @ a / 256.0))\n"
        "while True:\n"
        "    x = f(x).block_until_ready()\n"
    ),
}


def run(method: str, members: int, cores: str, hog: str | None) -> dict:
    step = max(1024 // members, 1)
    idx = list(range(0, 1024, step))[:members]
    env = {**os.environ, "JAXSLIP_CPU_CORES": cores}
    proc = None
    if hog is not None:
        proc = subprocess.Popen([sys.executable, "-c", hog], env={**os.environ})
        time.sleep(2.0)  # let it start (the JAX one imports and compiles)
    try:
        cmd = [sys.executable, SWEEP, "--worker", method, "--members", "1024", "--chunk",
               "256", "--index", json.dumps(idx)]  # fmt: skip
        out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=1800)
    finally:
        if proc is not None:
            proc.kill()
            proc.wait()
    line = [ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")]
    if out.returncode != 0 or not line:
        raise SystemExit(f"{method} ({cores} cores) failed:\n{out.stderr[-3000:]}")
    r = json.loads(line[0][7:])
    return {"members": r["members"], "run_s": r["run_s"], "rate": r["members"] / r["run_s"],
            "compile_s": r.get("compile_s")}  # fmt: skip


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--members", type=int, default=1024)
    p.add_argument("--lsoda-members", type=int, default=32)
    p.add_argument("--json", help="also write the results here")
    args = p.parse_args(argv)
    rows = []
    for hog_name, hog in HOGS.items():
        for label, method, cores, n in (
            ("jaxslip, XLA's threads on every core", "jaxslip", "all", args.members),
            ("jaxslip, one core (CLI default)", "jaxslip", "1", args.members),
            ("jaxslip, one core, LAPACK inverse", "jaxslip-lapack", "1", args.members),
            ("jaxslip, one core, stages unrolled", "jaxslip-unrolled", "1", args.members),
            ("SciPy LSODA", "scipy-lsoda", "all", args.lsoda_members),
        ):
            if hog is not None and method in ("jaxslip-lapack", "jaxslip-unrolled"):
                continue  # the solver options' comparison: on the quiet machine only
            print(f"{hog_name}: {label} ...", file=sys.stderr, flush=True)
            r = run(method, n, cores, hog)
            rows.append({"beside": hog_name, "method": label, **r})
    quiet = {r["method"]: r["rate"] for r in rows if r["beside"] == "quiet"}
    print("| beside | method | members | members/s | slowdown vs quiet | compile s |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        slow = quiet[r["method"]] / r["rate"]
        comp = "" if r["compile_s"] is None else f"{r['compile_s']:.1f}"
        print(f"| {r['beside']} | {r['method']} | {r['members']} | {r['rate']:.1f} | {slow:.2f}x "
              f"| {comp} |")  # fmt: skip
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)


if __name__ == "__main__":
    main()
