"""Closing the loop: a diagnosis's ambiguity settled by a designed run.

For each case (the independent benchmark's ambiguous ones, and two whose runs are too
gentle to tell a wheel torque from a body force; runs from
``experiments/independent_runs.py``, which imports nothing of jaxslip): diagnose the
case's runs; take the ambiguous finding's explanations as the candidates
(``jaxslip.design.candidates_from_diagnosis``); design a run of the same length and
sample rate, within the rig's torque limits (``RIG``; the benchmark's pulses reach 10 N m)
(``jaxslip.design.design_input``); measure it
*under the hidden truth* with the generator (its physics and its noise), add it to the
training runs and diagnose again. The same with a hand-made chirp of the same limits in its
place. Then the same again with the rig's normal load designed beside the torque
(``SingleWheel.load_change``, within ``RIG_LOAD``: a rig that presses the wheel down harder
or lighter during the run), which a torque profile alone cannot vary: the one way to tell a
friction torque from a moment that scales with the load. Each case in a fresh process
(compilation included), on the 2-core CPU::

    python experiments/design_loop.py [--cases coulomb_smooth lag+moment] [--force]

Writes ``results/design_loop.jsonl`` (a row per case) and prints the table
(``results/design_loop.md``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import independent_runs as ir  # noqa: E402
from diagnose_independent import PARAMS, measured_runs  # noqa: E402

RESULTS = Path(__file__).parent / "results"
OUT = RESULTS / "design_loop.jsonl"
CASES = ("coulomb_smooth", "lag+moment", "rolling_resistance_gentle", "coulomb_gentle")
RIG = {"torque_max": 10.0, "torque_rate_max": 200.0}  # N m, N m/s: what the rig's motor can do
# With the load: the torque as above; the load change within +-9 N of the static 19.6 N,
# at up to 20 N/s (a pneumatic or spring-loaded press).
RIG_LOAD = {"torque_max": (10.0, 9.0), "torque_rate_max": (200.0, 20.0), "n_inputs": 2}
LOAD_INPUTS = ("torque", "load_change")
SAMPLES, RUNS, MAX_TIME = 2000, 3, 170.0


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, cwd=Path(__file__).parent).stdout.strip()  # fmt: skip
    except OSError:
        return "?"


def _names(d) -> dict:
    return {n["label"]: [a["label"] for a in n["alternatives"]] for n in d.named_effects}


def run_case(case: str) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxslip import design
    from jaxslip.identification import diagnosis as dg

    row: dict = {"case": case, "commit": _commit(), "date": time.strftime("%Y-%m-%d")}
    measured = measured_runs("wheel", case, SAMPLES, RUNS, 0)
    t0 = time.perf_counter()
    d = dg.diagnose(measured, params=PARAMS, max_time=MAX_TIME)
    row |= {"status_before": d.status, "named_before": _names(d),
            "diagnose_s": time.perf_counter() - t0}  # fmt: skip
    if d.status != "ambiguous":
        return row
    cands = design.candidates_from_diagnosis(d, measured[0].model, PARAMS)
    dt = 1.0 / ir.FS
    limits = design.InputLimits(duration=(SAMPLES - 1) * dt, sample_rate=ir.FS, n_knots=21,
                                **RIG)  # fmt: skip
    sigma = {c: float(np.median(np.asarray(measured[0].sigma[c]))) for c in ("v", "thetadot")}
    t0 = time.perf_counter()
    res = design.design_input(cands, limits, sigma, starts=4, steps=25)
    row |= {"candidates": [c.name for c in cands], "design_s": time.perf_counter() - t0,
            "design_status": res.status, "design_message": res.message,
            "inseparable": [list(p) for p in res.inseparable],
            "pairs": [list(p) for p in res.pairs],
            "smallest": res.smallest_separation(),
            "reference_smallest": res.smallest_separation(reference=True),
            "separation": res.separation.tolist(),
            "reference_separation": res.reference_separation.tolist(),
            "limits_ok": res.limits_ok}  # fmt: skip
    row["limits"] = {"duration_s": limits.duration, "sample_rate_Hz": limits.sample_rate,
                     "torque_max_N_m": limits.torque_max,
                     "torque_rate_max_N_m_s": limits.torque_rate_max, "n_knots": limits.n_knots}  # fmt: skip
    t = limits.sample_times()
    for which, knots in (("designed", res.knots), ("chirp", res.reference_knots)):
        tau = np.interp(t, limits.knot_times(), knots)
        row[which] = _rediagnose(case, measured, which, tau, None)
    # The load designed beside the torque.
    cands = design.with_inputs(cands, LOAD_INPUTS)
    limits = design.InputLimits(duration=(SAMPLES - 1) * dt, sample_rate=ir.FS, n_knots=21,
                                **RIG_LOAD)  # fmt: skip
    t0 = time.perf_counter()
    res = design.design_input(cands, limits, sigma, starts=4, steps=25)
    row["load"] = {"design_s": time.perf_counter() - t0, "design_status": res.status,
                   "design_message": res.message,
                   "inseparable": [list(p) for p in res.inseparable],
                   "smallest": res.smallest_separation(),
                   "reference_smallest": res.smallest_separation(reference=True),
                   "limits_ok": res.limits_ok, "knots": np.asarray(res.knots).tolist()}  # fmt: skip
    for which, knots in (("designed", res.knots), ("chirp", res.reference_knots)):
        rows = np.asarray(knots).reshape(2, -1)
        tau, dn = (np.interp(t, limits.knot_times(), r) for r in rows)
        row["load"][which] = _rediagnose(case, measured, f"{which}_load", tau, dn)
    return row


def _rediagnose(case, measured, which, tau, load):
    """Measure a run under the hidden truth (the generator) and diagnose again with it."""
    import jaxslip as js
    from jaxslip.identification import diagnosis as dg

    r = ir.wheel_run(case, tau, k=RUNS + 1, name=which, load=load)
    extra_signals = {} if load is None else {"load_change": js.Sampled(times=r["ts"], values=load)}
    model = js.SingleWheel(curve=measured[0].model.curve,
                           torque=js.Sampled(times=r["ts"], values=r["torque"]),
                           slip_eps=measured[0].model.slip_eps, **extra_signals)  # fmt: skip
    extra = dg.MeasuredRun(which, model, r["ts"], r["data"], r["sigma"], role="train")
    t0 = time.perf_counter()
    d2 = dg.diagnose([*measured[:-1], extra, measured[-1]], params=PARAMS, max_time=MAX_TIME)
    return {"status": d2.status, "named": _names(d2), "verdict": d2.verdict,
            "gap_after": {c: float(v) for c, v in d2.gap_after.items()},
            "diagnose_s": time.perf_counter() - t0}  # fmt: skip


def table(rows: list[dict]) -> str:
    def fmt(n: dict) -> str:
        return "; ".join(f"{k}" + (f" (or {', '.join(v)})" if v else "") for k, v in n.items())

    def num(x) -> str:
        return "inseparable" if x is None else f"{x:.3g}"

    lines = ["| case | before | candidates | smallest separation (chi2): designed / chirp | "
             "with the designed run | with the chirp | wall (diagnose, design) |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        if "designed" not in r:
            lines.append(f"| {r['case']} | {r['status_before']}: {fmt(r['named_before'])} | - | - "
                         f"| - | - | {r['diagnose_s']:.0f} s |")  # fmt: skip
            continue
        lines.append(
            f"| {r['case']} | {r['status_before']}: {fmt(r['named_before'])} | "
            f"{', '.join(r['candidates'])} | {num(r['smallest'])} / {num(r['reference_smallest'])} "
            f"| {r['designed']['status']}: "
            f"{fmt(r['designed']['named'])} | {r['chirp']['status']}: {fmt(r['chirp']['named'])} "
            f"| {r['diagnose_s']:.0f} s, {r['design_s']:.0f} s |"
        )
    lines += ["", "With the normal load designed beside the torque (RIG_LOAD):", "",
              "| case | smallest separation (chi2): designed / chirp | with the designed run "
              "| with the chirp | design |", "|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        if "load" not in r:
            continue
        ld = r["load"]
        lines.append(
            f"| {r['case']} | {num(ld['smallest'])} / {num(ld['reference_smallest'])} | "
            f"{ld['designed']['status']}: {fmt(ld['designed']['named'])} | "
            f"{ld['chirp']['status']}: {fmt(ld['chirp']['named'])} | {ld['design_s']:.0f} s |"
        )
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", nargs="*", default=list(CASES))
    ap.add_argument("--force", action="store_true", help="rerun cases already in the file")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.one:
        print(json.dumps(run_case(args.one)))
        return
    RESULTS.mkdir(exist_ok=True)
    rows = [json.loads(x) for x in OUT.read_text().splitlines()] if OUT.exists() else []
    done = {r["case"] for r in rows}
    for case in args.cases:
        if case in done and not args.force:
            continue
        print(f"{case} ...", flush=True)
        p = subprocess.run([sys.executable, __file__, "--one", case], capture_output=True,
                           text=True)  # fmt: skip
        if p.returncode != 0:
            print(p.stderr[-3000:], file=sys.stderr)
            continue
        row = json.loads(p.stdout.strip().splitlines()[-1])
        rows = [r for r in rows if r["case"] != case] + [row]
        OUT.write_text("".join(json.dumps(r) + "\n" for r in rows))  # each case kept at once
    md = table(rows)
    (RESULTS / "design_loop.md").write_text(md + "\n")
    print(md)


if __name__ == "__main__":
    main()
