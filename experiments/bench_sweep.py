"""Benchmark: the Table I circle over a mu_peak x Kp sweep, jaxslip against its peers.

Every method solves the same closed loop (Balakrishna & Ghosal's robot with slip, eq.
(5)-(11), under the model-based law eq. (16), tracking a 2 m circle in 20 s from rest at
(2, 0)) at the same tolerances (rtol 1e-6, atol 1e-8), saving 201 points, and reduces each
member to its maximum radial error (Table I's figure):

* ``jaxslip``: :func:`jaxslip.sweep` with the Rodas5 Rosenbrock solver (``linear_solver=
  "gauss_jordan"``), vmapped in chunks (``jaxslip-lapack``: the same with ``"inverse"``,
  the step's inverse from LAPACK's LU; ``jaxslip-unrolled``: the stages unrolled,
  ``unroll_stages=True``); ``jaxslip-2proc``: the same over two worker processes
  (:class:`jaxslip.simulation.executors.ProcessExecutor`, one per core);
* ``diffrax-kvaerno5``: the same vmapped chunks with diffrax's Kvaerno5 + Newton (what the
  shared notes measured before jaxslip);
* ``diffrax-tsit5``: the same with an explicit solver;
* ``scipy-bdf``, ``scipy-radau``, ``scipy-lsoda``: ``scipy.integrate.solve_ivp`` in a Python
  loop over members, on a NumPy right-hand side written independently below.

All methods integrate the robot without its wheel-angle states (9 states: the angles feed
back into nothing; ``JAXSLIP_BENCH_WHEEL_ANGLES=1`` keeps all 12 everywhere).
Each method runs in its own subprocess (so compile time and peak memory are its own).
The SciPy methods and the slower diffrax ones run on a strided subset of the members
(``--subset``; their members/s does not depend on how many are run); the max radial
errors of all methods are compared on the members they share.

    python experiments/bench_sweep.py                 # 1024 members, default subsets
    python experiments/bench_sweep.py --members 64    # quick look
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

import numpy as np

RTOL, ATOL = 1e-6, 1e-8
T1, N_SAVE = 20.0, 201
# Robot (paper, Sec. VI) and circle (Table I; lap time and start state are ours).
L, R_W, MP, IP, IW, G = 0.5, 0.1, 50.0, 5.0, 2.0, 9.80665
RADIUS, PERIOD, EPS = 2.0, 20.0, 0.01
# Every method integrates the robot without its wheel angles (9 states; the angles feed back
# into nothing). Set JAXSLIP_BENCH_WHEEL_ANGLES=1 for the full 12-state model everywhere.
WHEEL_ANGLES = os.environ.get("JAXSLIP_BENCH_WHEEL_ANGLES", "0") == "1"


def grid(n_members: int):
    """The mu_peak x Kp grid, C order (mu_peak slowest), trimmed to ``n_members``."""
    side = int(np.ceil(np.sqrt(n_members)))
    mus = np.linspace(0.05, 0.9, side)
    kps = np.linspace(0.5, 4.0, side)
    M, K = np.meshgrid(mus, kps, indexing="ij")
    return M.ravel()[:n_members], K.ravel()[:n_members], mus, kps


# ----------------------------------------------------------------------------- SciPy


def numpy_rhs(mu_peak: float, kp: float):
    """The closed loop's right-hand side, written from the paper with NumPy only."""
    kv = 2.0 * np.sqrt(kp)
    s3 = np.sqrt(3.0) / 2.0
    Rm = np.array([[0.0, 1.0, L], [-s3, -0.5, L], [s3, -0.5, L]]) / R_W
    Mdiag = np.array([MP, MP, IP])
    Mstar = np.diag(Mdiag) + Rm.T @ (IW * np.eye(3)) @ Rm
    RT_inv = np.linalg.inv(Rm.T)
    N = MP * G / 3.0
    w = 2.0 * np.pi / PERIOD

    def mu(lam):
        a = np.abs(lam)
        up = mu_peak * a / 0.15
        down = mu_peak - (a - 0.15) * 0.34 * mu_peak / 0.85
        return np.sign(lam) * np.where(a < 0.15, up, np.where(a <= 1.0, down, 0.66 * mu_peak))

    def f(t, y):
        X, Y, psi, V1, V2, r_ = y[0], y[1], y[2], y[3], y[4], y[5]
        thd = y[9:12] if WHEEL_ANGLES else y[6:9]
        V = y[3:6]
        c, s = np.cos(psi), np.sin(psi)
        Xd = np.array([c * V1 - s * V2, s * V1 + c * V2, r_])
        ph = w * t
        xd = np.array([RADIUS * np.cos(ph), RADIUS * np.sin(ph), 0.0])
        vd = np.array([-RADIUS * w * np.sin(ph), RADIUS * w * np.cos(ph), 0.0])
        ad = np.array([-RADIUS * w * w * np.cos(ph), -RADIUS * w * w * np.sin(ph), 0.0])
        a = ad + kv * (vd - Xd) + kp * (xd - np.array([X, Y, psi]))
        ab = np.array([c * a[0] + s * a[1] + r_ * V2, -s * a[0] + c * a[1] - r_ * V1, a[2]])
        Cor = MP * r_ * np.array([-V2, V1, 0.0])
        tau = RT_inv @ (Mstar @ ab + Cor)
        wg = Rm @ V
        den = np.maximum(np.maximum(np.abs(wg), np.abs(thd)), np.abs(thd - wg))
        lam = (thd - wg) / np.sqrt(den * den + EPS * EPS)
        F = mu(lam) * N
        Vdot = (R_W * Rm.T @ F - Cor) / Mdiag
        thdd = (tau - R_W * F) / IW
        return np.concatenate([Xd, Vdot, thd, thdd] if WHEEL_ANGLES else [Xd, Vdot, thdd])

    return f


def scipy_worker(method: str, idx: np.ndarray, n_members: int):
    from scipy.integrate import solve_ivp

    M, K, _, _ = grid(n_members)
    t_eval = np.linspace(0.0, T1, N_SAVE)
    y0 = np.zeros(12 if WHEEL_ANGLES else 9)
    y0[0] = RADIUS
    out, steps = [], []
    tic = time.perf_counter()
    for i in idx:
        sol = solve_ivp(numpy_rhs(M[i], K[i]), (0.0, T1), y0, method=method, t_eval=t_eval,
                        rtol=RTOL, atol=ATOL)  # fmt: skip
        if not sol.success:
            out.append(float("nan"))
        else:
            out.append(float(np.max(np.abs(RADIUS - np.hypot(sol.y[0], sol.y[1])))))
        steps.append(int(sol.nfev))
    wall = time.perf_counter() - tic
    return {"members": len(idx), "run_s": wall, "compile_s": 0.0, "index": idx.tolist(),
            "max_radial_error": out, "nfev_mean": float(np.mean(steps))}  # fmt: skip


# ---------------------------------------------------------------------------- JAX


def build(p):
    """A member of the sweep: the closed loop for ``p = {"mu_peak", "kp"}`` (traced)."""
    import jax.numpy as jnp

    import jaxslip as js

    model = js.ClosedLoop(
        js.OmniRobot(curve=js.PiecewiseLinear(mu_peak=p["mu_peak"]), wheel_angles=WHEEL_ANGLES),
        js.ModelBased(kp=p["kp"], kv=2.0 * jnp.sqrt(p["kp"])),
        js.Circle(radius=RADIUS, period=PERIOD),
    )
    return model, model.initial_state("rest")


def metrics(model, sol):
    import jax.numpy as jnp

    out = model.evaluate_outputs(sol.ts, sol.ys)
    return {"max_radial_error": jnp.max(out["radial_error"])}


def jax_worker(solver: str, idx: np.ndarray, n_members: int, chunk: int, linear_solver: str,
               workers: int = 1, unroll: bool = False):  # fmt: skip
    import jaxslip as js
    from jaxslip.simulation.executors import ProcessExecutor
    from jaxslip.simulation.integrate import TRACE_COUNTS
    from jaxslip.simulation.sweeps import MemberList

    M, K, _, _ = grid(n_members)
    max_steps = 200_000 if solver == "Tsit5" else 16384
    cfg = js.SolverConfig(solver=solver, rtol=RTOL, atol=ATOL, max_steps=max_steps,
                          linear_solver=linear_solver, unroll_stages=unroll)  # fmt: skip
    chunk = min(chunk, len(idx))
    kw = dict(metrics=metrics, t1=T1, n_save=N_SAVE, config=cfg, chunk_size=chunk, progress=False)
    if workers > 1:
        # Worker processes compile once each, on their first chunk, in parallel; the run
        # below then includes that compilation (reported as compile_s from the first chunks).
        executor = ProcessExecutor(workers)
        tic = time.perf_counter()
        res = js.sweep(build, MemberList.from_dict({"mu_peak": M[idx], "kp": K[idx]}),
                       executor=executor, **kw)  # fmt: skip
        wall = time.perf_counter() - tic
        per_chunk = res.timings["other_chunks_s"] / max(len(idx) // chunk - 1, 1)
        return {
            "members": len(idx), "run_s": wall, "compile_s": res.timings["first_chunk_s"] - per_chunk,
            "recompiled": False, "index": idx.tolist(),
            "max_radial_error": res.dataset["max_radial_error"].values.tolist(),
            "steps_mean": float(res.dataset["num_steps"].values.mean()),
            "steps_max": int(res.dataset["num_steps"].values.max()),
            "failed": int((res.dataset["status"].values != 0).sum()), "workers": workers,
            "note": "includes each worker's compilation",
        }  # fmt: skip
    # Warm-up: one chunk compiles the chunk solve; the full sweep then reuses it.
    tic = time.perf_counter()
    js.sweep(build, MemberList.from_dict({"mu_peak": M[idx[:chunk]], "kp": K[idx[:chunk]]}), **kw)
    t_first = time.perf_counter() - tic
    traces = TRACE_COUNTS["sweep_chunk"]
    tic = time.perf_counter()
    res = js.sweep(build, MemberList.from_dict({"mu_peak": M[idx], "kp": K[idx]}), **kw)
    wall = time.perf_counter() - tic
    return {
        "members": len(idx),
        "run_s": wall,
        "compile_s": max(t_first - wall * chunk / len(idx), 0.0),
        "recompiled": TRACE_COUNTS["sweep_chunk"] != traces,
        "index": idx.tolist(),
        "max_radial_error": res.dataset["max_radial_error"].values.tolist(),
        "steps_mean": float(res.dataset["num_steps"].values.mean()),
        "steps_max": int(res.dataset["num_steps"].values.max()),
        "steps": res.dataset["num_steps"].values.tolist(),
        "failed": int((res.dataset["status"].values != 0).sum()),
    }


# ----------------------------------------------------------------------------- main


def run_worker(args):
    cores = os.environ.get("JAXSLIP_CPU_CORES")
    if cores and cores != "all":  # before JAX starts (bench_cpu_cores.py sets it)
        from jaxslip._cpu import use_cpu_cores

        use_cpu_cores(int(cores))
    idx = np.array(json.loads(args.index), dtype=int)
    if args.worker.startswith("scipy-"):
        method = {"scipy-bdf": "BDF", "scipy-radau": "Radau", "scipy-lsoda": "LSODA"}[args.worker]
        out = scipy_worker(method, idx, args.members)
    else:
        solver = {"jaxslip": "Rodas5", "jaxslip-2proc": "Rodas5", "jaxslip-lapack": "Rodas5",
                  "jaxslip-unrolled": "Rodas5", "diffrax-kvaerno5": "Kvaerno5",
                  "diffrax-tsit5": "Tsit5"}[args.worker]  # fmt: skip
        # jaxslip-lapack: the step's inverse through LAPACK's LU (one call per member).
        if args.worker.startswith("jaxslip"):
            ls = "inverse" if args.worker == "jaxslip-lapack" else "gauss_jordan"
        else:
            ls = "lu"
        workers = 2 if args.worker == "jaxslip-2proc" else 1
        out = jax_worker(solver, idx, args.members, args.chunk, ls, workers,
                         unroll=args.worker == "jaxslip-unrolled")  # fmt: skip
    out["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print("RESULT " + json.dumps(out))


def main(argv=None):
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--members", type=int, default=1024)
    p.add_argument("--chunk", type=int, default=256, help="jaxslip members per compiled solve")
    p.add_argument("--subset", type=int, default=64, help="members run by SciPy and Tsit5")
    p.add_argument("--kvaerno-subset", type=int, default=256)
    p.add_argument(
        "--methods",
        default="jaxslip,jaxslip-2proc,diffrax-kvaerno5,diffrax-tsit5,scipy-lsoda,scipy-bdf,scipy-radau",
    )
    p.add_argument("--json", help="also write the results here")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--index", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        return run_worker(args)

    n = args.members
    full = np.arange(n)
    sub = np.unique(np.linspace(0, n - 1, min(args.subset, n)).round().astype(int))
    ksub = np.unique(np.linspace(0, n - 1, min(args.kvaerno_subset, n)).round().astype(int))
    which = {"jaxslip": full, "jaxslip-2proc": full, "diffrax-kvaerno5": ksub}
    results = {}
    for m in args.methods.split(","):
        idx = which.get(m, sub)
        cmd = [sys.executable, __file__, "--worker", m, "--members", str(n), "--chunk",
               str(args.chunk), "--index", json.dumps(idx.tolist())]  # fmt: skip
        print(f"running {m} on {len(idx)} members ...", file=sys.stderr, flush=True)
        proc = subprocess.run(cmd, capture_output=True, text=True, env=os.environ.copy())
        line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
        if proc.returncode != 0 or not line:
            print(proc.stderr[-3000:], file=sys.stderr)
            raise SystemExit(f"{m} failed")
        results[m] = json.loads(line[0][7:])

    # Agreement on shared members, against the jaxslip values.
    ref = (
        dict(zip(results["jaxslip"]["index"], results["jaxslip"]["max_radial_error"], strict=True))
        if "jaxslip" in results
        else {}
    )
    rows = []
    for m, r in results.items():
        rate = r["members"] / r["run_s"]
        pairs = [(v - ref[i], ref[i]) for i, v in zip(r["index"], r["max_radial_error"], strict=True)
                 if i in ref and np.isfinite(v)]  # fmt: skip
        d = np.array([abs(p[0]) for p in pairs]) if pairs else np.array([np.nan])
        e = np.array([p[1] for p in pairs]) if pairs else np.array([np.nan])
        tracking = e < 1.0  # members that stay on the circle (max radial error < 1 m)
        d_track = d[tracking].max() if tracking.any() else float("nan")
        d_lost = d[~tracking].max() if (~tracking).any() else float("nan")
        rows.append((m, r["members"], rate, r["compile_s"], r["peak_rss_mib"], d_track, d_lost))
    best_scipy = max((x[2] for x in rows if x[0].startswith("scipy")), default=float("nan"))
    print(
        f"\nTable I circle sweep: {n} members (mu_peak x Kp), rtol {RTOL:g}, atol {ATOL:g}, {N_SAVE} saves\n"
    )
    print(
        "max |dErr|: largest difference from jaxslip's max radial error on shared members, for those"
    )
    print("that track the circle (error < 1 m) and for those that lose it (error > 1 m, chaotic)\n")
    print(
        f"{'method':<18}{'members':>8}{'members/s':>11}{'x best SciPy':>13}{'compile s':>10}{'peak RSS MiB':>13}{'dErr track m':>13}{'dErr lost m':>12}"
    )
    for m, k, rate, comp, rss, dt, dl in rows:
        print(
            f"{m:<18}{k:>8}{rate:>11.1f}{rate / best_scipy:>13.1f}{comp:>10.1f}{rss:>13.0f}{dt:>13.1e}{dl:>12.1e}"
        )
    if "jaxslip" in results:
        r = results["jaxslip"]
        print(
            f"\njaxslip: steps mean {r['steps_mean']:.0f}, max {r['steps_max']}, failed {r['failed']}, recompiled on second call: {r['recompiled']}"
        )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1)


if __name__ == "__main__":
    main()
