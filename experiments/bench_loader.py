"""Timing of the backhoe loader: one 20 s ride and a speed sweep, jaxslip against SciPy.

    python experiments/bench_loader.py [--t1 20] [--sweep-t1 6] [--seeds 1] [--payloads 0]
    python experiments/bench_loader.py --sweep-t1 12 --seeds 3 --payloads 0 2000 \
        --out bench_full_sweep.json      # the shipped sweep's 48 rides

Both integrate the same right-hand side, ``BackhoeLoader.vector_field``: jaxslip with its
Rodas5 (``jaxslip.simulate`` / ``simulate_batch``, the sweep in one compiled solve, its rides
vmapped in lockstep and, the configs' choice, one after another: ``group_size=1``), SciPy's
``solve_ivp`` (Radau and LSODA) on the RHS and its Jacobian compiled with ``jax.jit``
(``jax.jacfwd``), one ride after another. Same tolerances (rtol 1e-5, atol 1e-7). All
numbers come from one run of this script, printed as a table and written to
``experiments/results/loader/bench.json`` (rewritten after every row, so an interrupted run
keeps what it measured). jaxslip's times are shown with and without the first call's
compilation.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from scipy.integrate import solve_ivp

import jaxslip
from jaxslip.identification.loader_opt import ride_models

OUT = Path(__file__).parent / "results" / "loader"
RTOL, ATOL = 1e-5, 1e-7
CONFIG = jaxslip.SolverConfig(
    solver="Rodas5", rtol=RTOL, atol=ATOL, max_steps=400_000, adjoint="forward"
)


def timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


@eqx.filter_jit
def _rhs(model, t, y):
    return model.vector_field(t, y, None)


@eqx.filter_jit
def _jac(model, t, y):
    return jax.jacfwd(lambda yy: model.vector_field(t, yy, None))(y)


@eqx.filter_jit
def _y0(model):
    return model.default_initial_state()


def scipy_ride(model, t1, ts, method):
    """One ride by ``solve_ivp`` on the jitted right-hand side and Jacobian (compiled once
    for every ride: the model is an argument; ``t`` goes in as an array, since LSODA
    passes Python floats, which ``filter_jit`` would treat as static, one compilation per
    call)."""
    with jaxslip.float64_mode():
        y0 = np.asarray(_y0(model))
        t0 = jnp.asarray(0.0)
        _rhs(model, t0, jnp.asarray(y0)).block_until_ready()  # compile outside the timing
        _jac(model, t0, jnp.asarray(y0)).block_until_ready()

        def rhs(t, y):
            return np.asarray(_rhs(model, jnp.asarray(t, dtype=jnp.float64), jnp.asarray(y)))

        def jj(t, y):
            return np.asarray(_jac(model, jnp.asarray(t, dtype=jnp.float64), jnp.asarray(y)))

        sol, wall = timed(
            lambda: solve_ivp(
                rhs, (0.0, t1), y0, method=method, t_eval=ts, rtol=RTOL, atol=ATOL, jac=jj
            )  # fmt: skip
        )
    return sol, wall


def member(models, i):
    return jax.tree.map(lambda x: x[i] if eqx.is_array(x) else x, models)


class Rows(list):
    """The table so far: each row printed and the whole written to ``name`` as it comes."""

    def __init__(self, name: str):
        super().__init__()
        self.name = name

    def append(self, row):
        super().append(row)
        info = {"machine": platform.processor() or platform.machine(), "jax": jax.__version__,
                "backend": jax.default_backend(), "cpus": jax.local_device_count(),
                "cpu_affinity": sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                else None}  # fmt: skip
        tmp = OUT / f"{self.name}.tmp"
        tmp.write_text(json.dumps({"info": info, "rows": list(self)}, indent=1))
        tmp.replace(OUT / self.name)
        print(f"  measured: {row}", flush=True)


def main(args):
    config = dataclasses.replace(CONFIG, linear_solver=args.linear_solver)
    if args.cpu_cores != "all":  # before the first JAX computation; SciPy's loop is unaffected
        jaxslip.use_cpu_cores(int(args.cpu_cores))
    OUT.mkdir(parents=True, exist_ok=True)
    rows = Rows(args.out)
    ride = ride_models([20.0], [0.0], "D", [0], smooth=False)
    m = member(ride.models, 0)
    ts = np.linspace(0.0, args.t1, int(args.t1 * 50) + 1)
    first, t_first = timed(
        lambda: jaxslip.simulate(m, t1=args.t1, ts=ts, config=config).ys.block_until_ready()
    )
    sol, t_warm = timed(lambda: jaxslip.simulate(m, t1=args.t1, ts=ts, config=config))
    sol.ys.block_until_ready()
    y_ref = np.asarray(sol.ys[-1])
    rows.append({"case": f"ride {args.t1:g} s", "method": "jaxslip Rodas5", "wall_s": t_warm,
                 "wall_first_call_s": t_first, "steps": int(sol.num_steps)})  # fmt: skip
    for method in ("Radau", "LSODA"):
        s, wall = scipy_ride(m, args.t1, ts, method)
        diff = float(np.max(np.abs(s.y[:, -1] - y_ref)[:9])) if s.success else None
        rows.append({"case": f"ride {args.t1:g} s", "method": f"SciPy {method} (jitted RHS+jac)",
                     "wall_s": wall, "nfev": int(s.nfev), "ok": bool(s.success),
                     "max_abs_diff_q_final": diff})  # fmt: skip
    # ---------------------------------------------------------------- sweep
    speeds = [5.0, 10.0, 15.0, 20.0, 25.0, 30.0]
    sweep = ride_models(speeds, args.payloads, "D", list(range(args.seeds)), smooth=True)
    n = len(sweep.index)
    tss = np.linspace(0.0, args.sweep_t1, int(args.sweep_t1 * 50) + 1)

    # The rides in lockstep (one vmapped loop: every ride steps as often as the roughest)
    # and one after another in the same compiled program (group_size=1, the configs').
    for label, group_size in (("vmap, lockstep", None), ("group_size=1", 1)):
        cfg = dataclasses.replace(config, group_size=group_size)

        def run_batch(cfg=cfg):
            s = jaxslip.simulate_batch(sweep.models, t1=args.sweep_t1, ts=tss, config=cfg)
            s.ys.block_until_ready()
            return s

        _, t_first = timed(run_batch)
        sb, t_warm = timed(run_batch)
        steps = np.asarray(sb.num_steps)
        rows.append({"case": f"sweep {n} rides x {args.sweep_t1:g} s",
                     "method": f"jaxslip Rodas5 ({label})", "wall_s": t_warm,
                     "wall_first_call_s": t_first, "ok": bool(np.all(sb.ok)),
                     "steps_min_max_sum": [int(steps.min()), int(steps.max()),
                                           int(steps.sum())]})  # fmt: skip
    for method in ("Radau", "LSODA"):
        wall, ok = 0.0, True
        for i in range(n):
            s, w = scipy_ride(member(sweep.models, i), args.sweep_t1, tss, method)
            wall += w
            ok &= bool(s.success)
        rows.append({"case": f"sweep {n} rides x {args.sweep_t1:g} s",
                     "method": f"SciPy {method} (loop)", "wall_s": wall, "ok": ok})  # fmt: skip
    print(f"{'case':28s} {'method':34s} {'wall s':>9s} {'1st call s':>10s}  notes")
    for r in rows:
        notes = {
            k: v for k, v in r.items() if k not in ("case", "method", "wall_s", "wall_first_call_s")
        }
        first = r.get("wall_first_call_s")
        print(f"{r['case']:28s} {r['method']:34s} {r['wall_s']:9.2f} "
              f"{'' if first is None else f'{first:10.2f}':>10s}  {notes}")  # fmt: skip


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--t1", type=float, default=20.0)
    ap.add_argument("--sweep-t1", type=float, default=6.0)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--payloads", type=float, nargs="+", default=[0.0])
    ap.add_argument("--out", default="bench.json", help="file name in experiments/results/loader")
    ap.add_argument(
        "--cpu-cores", default="1",
        help="cores jaxslip computes on (jaxslip.use_cpu_cores; the CLI's default 1), or all",
    )  # fmt: skip
    ap.add_argument(
        "--linear-solver", default="lu", choices=["lu", "inverse", "gauss_jordan"],
        help="the Rosenbrock step's linear solver (SolverConfig.linear_solver)",
    )  # fmt: skip
    main(ap.parse_args())
