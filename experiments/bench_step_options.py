"""Benchmark: the Rosenbrock step's options on the circle sweep, one process, interleaved.

The 1024-member circle sweep of ``bench_sweep.py`` (Table I's robot under the model-based
law, Rodas5, rtol 1e-6, atol 1e-8, chunks of 256) with each combination of the step's
linear solver (``"inverse"``: ``W^{-1}`` from LAPACK's LU, one call per member;
``"gauss_jordan"``: by elimination in plain array operations) and its stage loop
(a ``lax.scan``, or ``unroll_stages=True``), on one core (the CLI's default). Every
variant is compiled first; then the full sweeps run in turn, ``--repeats`` rounds, so a
drift of the machine's speed reaches every variant alike, and the median members/s is
reported beside the fastest and slowest round. SciPy's LSODA solves 32 of the members
between the rounds (its members/s: the peer). The max radial errors of each variant are
compared with ``"inverse"``/scan's on every member.

    python experiments/bench_step_options.py [--repeats 5] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

VARIANTS = {
    "inverse, scan": dict(linear_solver="inverse"),
    "gauss_jordan, scan": dict(linear_solver="gauss_jordan"),
    "inverse, unrolled": dict(linear_solver="inverse", unroll_stages=True),
    "gauss_jordan, unrolled": dict(linear_solver="gauss_jordan", unroll_stages=True),
}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--members", type=int, default=1024)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--lsoda-members", type=int, default=32)
    p.add_argument("--json", help="also write the results here")
    args = p.parse_args(argv)

    import jaxslip as js

    js.use_cpu_cores(1)
    import bench_sweep as b

    from jaxslip.simulation.sweeps import MemberList

    M, K, _, _ = b.grid(args.members)
    members = MemberList.from_dict({"mu_peak": M, "kp": K})
    chunk = min(256, args.members)
    first = MemberList.from_dict({"mu_peak": M[:chunk], "kp": K[:chunk]})
    kws, compile_s = {}, {}
    for name, opts in VARIANTS.items():
        cfg = js.SolverConfig(solver="Rodas5", rtol=b.RTOL, atol=b.ATOL, **opts)
        kws[name] = dict(metrics=b.metrics, t1=b.T1, n_save=b.N_SAVE, config=cfg,
                         chunk_size=chunk, progress=False)  # fmt: skip
        tic = time.perf_counter()
        js.sweep(b.build, first, **kws[name])
        compile_s[name] = time.perf_counter() - tic  # compilation and one chunk's run
        print(f"compiled {name}: {compile_s[name]:.1f} s", file=sys.stderr, flush=True)
    step = max(args.members // args.lsoda_members, 1)
    lsoda_idx = np.arange(0, args.members, step)[: args.lsoda_members]
    walls = {name: [] for name in VARIANTS}
    lsoda = []
    errors = {}
    for r in range(args.repeats):
        for name in VARIANTS:
            tic = time.perf_counter()
            res = js.sweep(b.build, members, **kws[name])
            walls[name].append(time.perf_counter() - tic)
            errors[name] = res.dataset["max_radial_error"].values
        out = b.scipy_worker("LSODA", lsoda_idx, args.members)
        lsoda.append(out["members"] / out["run_s"])
        print(f"round {r + 1} of {args.repeats} done", file=sys.stderr, flush=True)
    lsoda_rate = float(np.median(lsoda))
    ref = errors["inverse, scan"]
    rows = []
    for name in VARIANTS:
        rates = args.members / np.array(walls[name])
        rel = np.abs(errors[name] - ref) / np.abs(ref)
        rows.append({
            "variant": name, "median": float(np.median(rates)), "min": float(rates.min()),
            "max": float(rates.max()), "first_chunk_s": compile_s[name],
            "vs_lsoda": float(np.median(rates)) / lsoda_rate,
            "rel_diff_median": float(np.median(rel)), "rel_diff_over_1e-3": int((rel > 1e-3).sum()),
        })  # fmt: skip
    print(
        f"| variant (one core, {args.members} members) | members/s, median | slowest-fastest "
        "round | first chunk s (compile + run) | x LSODA | members off by > 1e-3 |"
    )
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['variant']} | {r['median']:.1f} | {r['min']:.0f}-{r['max']:.0f} | "
            f"{r['first_chunk_s']:.1f} | {r['vs_lsoda']:.0f}x | {r['rel_diff_over_1e-3']} |"
        )
    print(
        f"| SciPy LSODA ({len(lsoda_idx)} members) | {lsoda_rate:.1f} | "
        f"{min(lsoda):.1f}-{max(lsoda):.1f} | | 1x | |"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "lsoda": lsoda, "walls": walls}, f, indent=2)


if __name__ == "__main__":
    main()
