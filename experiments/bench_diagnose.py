"""Where a diagnosis spends its time at the sizes of real logs (jaxslip.identification.diagnosis.diagnose).

The measured runs come from a generator written independently of jaxslip: the single
wheel of Balakrishna & Ghosal (eq. (1)-(4), the eq. (23) curve written piecewise, not as
jaxslip's sum of ramps) in NumPy, integrated by SciPy's LSODA at rtol 1e-9, driven by a
torque that changes at every sample (trapezoids, pulses past the traction peak, reversals
and a slow chirp, logged at 100 Hz), with 1 % white noise on v and thetadot. A hidden
effect can be switched on: ``lag`` (a first-order actuator, T = 0.08 s), ``moment``
(rolling resistance written as a moment on the wheel, ``My = -f N r``, as in Pacejka's My)
or ``clip`` (a hard torque limit at 3.5 N m, the drive's current limit).

Each case runs in a fresh process (compilation included, as a user pays it) and reports
the wall time, the peak resident memory, the diagnosis' own stage timings, and the split
of JAX's time into tracing, lowering and XLA compilation (from ``jax.monitoring``); the
rest is running the compiled programs and Python.

    python experiments/bench_diagnose.py                          # 500 and 2000 samples, 3 runs
    python experiments/bench_diagnose.py --samples 500 2000 8000 --runs 1 3 10 --effects none lag
    python experiments/bench_diagnose.py --samples 500 2000 8000 --runs 1 3 10 --cross

``--cross`` varies one size at a time around the middle of each list (samples at the
middle number of runs, runs at the middle number of samples) instead of every pair.

Results are appended per case to ``experiments/results/bench_diagnose.jsonl`` (a crash
keeps the finished cases) and printed as a table.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from _provenance import commit  # (this folder is on sys.path when this file runs)

RESULTS = Path(__file__).parent / "results"
FS = 100.0  # Hz, the logging rate
MASS, RADIUS, G = 2.0, 0.3, 9.80665
INERTIA = 0.5 * MASS * RADIUS**2  # kg m^2, a uniform disc
N_LOAD = MASS * G
MU_PEAK, LAMBDA_PEAK, FULL_SLIP = 0.8, 0.15, 0.66
EPS = 1e-3  # rad/s, regularises the slip's denominator at standstill
NOISE = 0.01  # of each channel's range


# ------------------------------------------------------------------ the generator


def mu_eq23(lam):
    """Eq. (23), piece by piece: linear to the peak, then linear down to 0.66 mu_peak."""
    a = np.abs(lam)
    rising = MU_PEAK * a / LAMBDA_PEAK
    falling = MU_PEAK * (1.0 - (1.0 - FULL_SLIP) * (a - LAMBDA_PEAK) / (1.0 - LAMBDA_PEAK))
    return np.sign(lam) * np.where(a <= LAMBDA_PEAK, rising, falling)


def slip(v, w):
    """Eq. (1): (r w - v) / max(r w, v), mirrored for reverse motion."""
    wg = v / RADIUS
    y = max(abs(wg), abs(w), abs(w - wg))
    return (w - wg) / np.sqrt(y * y + EPS * EPS)


def torque_profile(n: int, rng: np.random.Generator) -> np.ndarray:
    """A drive torque (N m) that changes at every sample: a trapezoid train, pulses past the
    traction peak (r mu_peak N = 4.7 N m), reversals and a slow chirp, plus a small
    random walk (a driver's hand on the throttle)."""
    t = np.arange(n) / FS
    T = t[-1] if n > 1 else 1.0
    peak = RADIUS * MU_PEAK * N_LOAD
    period = T / 4
    phase = (t % period) / period
    trap = np.clip(np.minimum(phase / 0.2, (0.9 - phase) / 0.2), 0.0, 1.0) * 0.4 * peak
    sign = np.where((t // period) % 2 == 0, 1.0, -1.0)  # reversals
    pulses = np.where((phase > 0.45) & (phase < 0.48), 0.8 * peak, 0.0)
    chirp = 0.1 * peak * np.sin(2 * np.pi * (0.1 + 0.4 * t / T) * t)
    walk = np.cumsum(rng.normal(0.0, 0.01 * peak, n)) / np.sqrt(n)
    return sign * (trap + pulses) + chirp + walk


def generate(n: int, effect: str, seed: int):
    """One run: times (s), torque command (N m), clean and noisy v (m/s) and thetadot
    (rad/s), and the noise sds."""
    from scipy.integrate import solve_ivp

    rng = np.random.default_rng(seed)
    ts = np.arange(n) / FS
    tau_cmd = torque_profile(n, rng)
    T_lag, f_rr = 0.08, 0.03

    def rhs(t, y):
        v, w, tau_m = y
        tau_in = np.interp(t, ts, tau_cmd)
        tau = tau_m if effect == "lag" else tau_in
        if effect == "clip":
            tau = min(max(tau, -3.5), 3.5)
        F = mu_eq23(slip(v, w)) * N_LOAD
        moment = 0.0
        if effect == "moment":  # resists the wheel's rotation (smooth sign at rest)
            moment = f_rr * N_LOAD * RADIUS * np.tanh(w / 0.05)
        dtau = (tau_in - tau_m) / T_lag if effect == "lag" else 0.0
        return [F / MASS, (tau - F * RADIUS - moment) / INERTIA, dtau]

    sol = solve_ivp(rhs, (0.0, ts[-1]), [0.0, 0.0, 0.0], method="LSODA", t_eval=ts,
                    rtol=1e-9, atol=1e-11, max_step=1.0 / FS)  # fmt: skip
    if not sol.success:
        raise RuntimeError(f"generator failed: {sol.message}")
    clean = {"v": sol.y[0], "thetadot": sol.y[1]}
    sigma = {c: NOISE * max(np.ptp(x), 1e-6) for c, x in clean.items()}
    data = {c: x + rng.normal(0.0, sigma[c], n) for c, x in clean.items()}
    return ts, tau_cmd, data, sigma


# ------------------------------------------------------------------ one case


def run_case(samples: int, runs: int, effect: str, seed: int, group_size: int = 0) -> dict:
    import collections

    import jax

    jax.config.update("jax_enable_x64", True)
    spent = collections.Counter()
    jax.monitoring.register_event_duration_secs_listener(
        lambda event, dur, **_: spent.update({event.rsplit("/", 1)[-1]: dur})
    )
    import jaxslip as js
    from jaxslip.identification import diagnosis as dg

    t0 = time.perf_counter()
    measured = []
    for k in range(runs + 1):  # the last run is held out
        ts, tau, data, sigma = generate(samples, effect, seed * 100 + k)
        start = js.SingleWheel(
            curve=js.PiecewiseLinear(mu_peak=0.6, lambda_peak=LAMBDA_PEAK),
            torque=js.Sampled(times=ts, values=tau),
            slip_eps=EPS,
        )
        role = "validate" if k == runs else "train"
        measured.append(dg.MeasuredRun(f"run{k}", start, ts, data, sigma, role=role))
    t_gen = time.perf_counter() - t0
    t0 = time.perf_counter()
    # group_size 0: each round's candidate fits in one vmapped program; G: in groups of G,
    # one after another, through the program of the calibration and the refits (G = 1).
    from jaxslip.simulation.executors import InProcessExecutor

    grouped = {"executor": InProcessExecutor(), "group_size": group_size} if group_size else {}
    d = dg.diagnose(measured, params=["curve.mu_peak"], **grouped)
    wall = time.perf_counter() - t0
    return {
        "samples": samples,
        "runs": runs,
        "effect": effect,
        "seed": seed,
        "group_size": group_size,
        "status": d.status,
        "named": [n["id"] for n in d.named_effects],
        "fitted": {
            n["id"]: {p: v["value"] for p, v in n["parameters"].items()} for n in d.named_effects
        },
        "alternatives": {
            n["id"]: [
                {"id": a["id"], "parameters": a["parameters"], "chi2": a["prediction_chi2"]}
                for a in n["alternatives"]
            ]
            for n in d.named_effects
        },
        "verdict": d.verdict,
        "gap_before": float(d.baseline.gap_rms),
        "gap_after": float(d.final.gap_rms),
        "wall_s": wall,
        "generate_s": t_gen,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "trace_s": spent["jaxpr_trace_duration"],
        "lower_s": spent["jaxpr_to_mlir_module_duration"],
        "compile_s": spent["backend_compile_duration"],
        "stages": {k: round(v, 2) for k, v in d.timings.items()},
        "commit": commit(),
        "date": time.strftime("%Y-%m-%d"),
    }


def _names(r: dict) -> str:
    out = []
    for n in r["named"]:
        alts = [a["id"] for a in r.get("alternatives", {}).get(n, [])]
        out.append(" or ".join([n, *alts]))
    return " + ".join(out)


def table(rows: list[dict]) -> str:
    head = ("| samples/run | runs | hidden | verdict | gap before -> after | wall s | trace s "
            "| compile s | other s | peak MB | stages s |")  # fmt: skip
    lines = [head, "|" + "---|" * 11]
    for r in rows:
        other = r["wall_s"] - r["trace_s"] - r["lower_s"] - r["compile_s"]
        stages = ", ".join(f"{k} {v:.0f}" for k, v in r["stages"].items() if k != "total")
        lines.append(
            f"| {r['samples']} | {r['runs']} | {r['effect']} | {r['status']} "
            f"{_names(r)} | {r['gap_before']:.2f} -> {r['gap_after']:.2f} "
            f"| {r['wall_s']:.0f} | {r['trace_s']:.0f} | {r['compile_s']:.0f} | {other:.0f} "
            f"| {r['peak_rss_mb']:.0f} | {stages} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, nargs="+", default=[500, 2000])
    ap.add_argument("--runs", type=int, nargs="+", default=[3])
    ap.add_argument(
        "--effects", nargs="+", default=["none"], choices=["none", "lag", "moment", "clip"]
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--group-size",
        type=int,
        default=0,
        help="candidate fits per program (0: a round's fits in one program)",
    )
    ap.add_argument(
        "--cross",
        action="store_true",
        help="vary one size at a time around the middle of --samples and --runs",
    )
    ap.add_argument("--case", nargs=5, metavar=("SAMPLES", "RUNS", "EFFECT", "SEED", "GROUP"),
                    help=argparse.SUPPRESS)  # fmt: skip
    ap.add_argument("--out", type=Path, default=RESULTS / "bench_diagnose.jsonl")
    args = ap.parse_args()
    if args.case:
        s, r, e, seed, g = args.case
        print(json.dumps(run_case(int(s), int(r), e, int(seed), int(g))))
        return
    args.out.parent.mkdir(parents=True, exist_ok=True)
    rows = []
    if args.cross:
        s0, r0 = args.samples[len(args.samples) // 2], args.runs[len(args.runs) // 2]
        sizes = [(s, r0) for s in args.samples] + [(s0, r) for r in args.runs if r != r0]
    else:
        sizes = [(s, r) for r in args.runs for s in args.samples]
    for effect in args.effects:
        for samples, runs in sizes:
            cmd = [sys.executable, __file__, "--case", str(samples), str(runs), effect,
                   str(args.seed), str(args.group_size)]  # fmt: skip
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ))
            if proc.returncode != 0:
                print(f"case {samples}x{runs} {effect} failed after "
                      f"{time.perf_counter() - t0:.0f} s:\n{proc.stderr[-2000:]}")  # fmt: skip
                continue
            row = json.loads(proc.stdout.strip().splitlines()[-1])
            rows.append(row)
            with args.out.open("a") as f:
                f.write(json.dumps(row) + "\n")
            print(table([row]).splitlines()[-1], flush=True)
    print(table(rows))


if __name__ == "__main__":
    main()
