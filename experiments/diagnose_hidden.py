"""Hidden-effect benchmark of the discrepancy workflow (jaxslip.identification.diagnosis.diagnose).

For the single wheel and the omni robot, "measured" runs are made by
``experiments/hidden_effects.py`` from a richer model with zero, one or two effects switched
on (1 % noise), and the diagnosis is run on them without being told which: the baseline
starts from wrong traction parameters (calibrated with every candidate), the whole effect
library is screened, and the held-out run scores the models. Per case it records whether
the named effects are the hidden ones, the gap before/after (held-out RMS of the normalised
residuals, 1 = noise floor) and the wall time. An *unnamed* case hides a linear body damping
``F = -c v`` (wheel in grass) to exercise the sparse-regression fallback; the library's
``linear_drag`` now has this form, so the case tests the naming of it instead (not rerun
since it was added).

    python experiments/diagnose_hidden.py --vehicle wheel            # every case
    python experiments/diagnose_hidden.py --vehicle robot --cases rolling_resistance none:0

Results are appended per case to ``experiments/results/diagnose_hidden_<vehicle>.jsonl``
(a crash keeps the finished cases; a rerun skips them) and tabulated into
``experiments/results/diagnose_hidden_<vehicle>.md``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import hidden_effects as he  # noqa: E402

import jaxslip as js  # noqa: E402
from jaxslip.identification import diagnosis as dg  # noqa: E402
from jaxslip.vehicles import effects as fx  # noqa: E402

RESULTS = Path(__file__).parent / "results"
# The baseline's free parameter: mu_peak (started 25-30 % off). lambda_peak is held at its
# true value (known from traction tests): left free it absorbs a peak-slip shift exactly
# (the shift *is* a change of lambda_peak), which no diagnosis can then see.
PARAMS = ["curve.mu_peak"]
TWO = {
    "wheel": [["rolling_resistance", "actuator_lag"], ["quadratic_drag", "sensor_bias"]],
    "robot": [["quadratic_drag", "sensor_bias"], ["rolling_resistance", "actuator_lag"]],
}
UNNAMED_C = {"wheel": 0.3, "robot": 8.0}  # N s/m of the hidden linear body damping


def label(eid: str, vehicle: str) -> str:
    strengths = he.STRENGTHS if vehicle == "wheel" else he.ROBOT_STRENGTHS
    ch = strengths[eid].get("channel")
    return f"{eid}:{ch}" if ch else eid


def wheel_runs(ids, seed, unnamed=False):
    extra = ()
    if unnamed:
        terms = ("F: v",)
        extra = (fx.DiscoveredTerms(terms=terms, coefficients=np.asarray([-UNNAMED_C["wheel"]])),)
    runs = he.make_runs(ids, seed=seed, extra=extra)
    out = []
    for name, run in runs.items():
        tau = np.asarray(he.PROGRAMMES[name](run.ts))
        model = js.SingleWheel(
            curve=js.SmoothPiecewiseLinear(mu_peak=1.0, lambda_peak=0.15),
            torque=js.Sampled(times=run.ts, values=tau, method="linear"),
        )
        role = "validate" if name == "reverse" else "train"
        out.append(dg.MeasuredRun(name, model, run.ts, run.data, run.sigma, role=role))
    return out


def robot_runs(ids, seed, unnamed=False):
    extra = ()
    if unnamed:
        c = UNNAMED_C["robot"]
        extra = (fx.DiscoveredTerms(terms=("F1: V1", "F2: V2"), coefficients=np.asarray([-c, -c])),)
    runs = he.make_robot_runs(ids, seed=seed, extra=extra)
    out = []
    for name, (run, taus) in runs.items():
        model = js.OmniRobot(
            curve=js.SmoothPiecewiseLinear(mu_peak=0.4, lambda_peak=0.15),
            torques=tuple(js.Sampled(times=run.ts, values=t, method="linear") for t in taus),
            wheel_angles=False,
        )
        role = "validate" if name == "check" else "train"
        out.append(dg.MeasuredRun(name, model, run.ts, run.data, run.sigma, role=role))
    return out


def cases(vehicle: str) -> list[str]:
    strengths = he.STRENGTHS if vehicle == "wheel" else he.ROBOT_STRENGTHS
    out = list(strengths)
    out += [f"none:{s}" for s in range(5)]
    out += ["+".join(p) for p in TWO[vehicle]]
    out += ["unnamed"]
    return out


def run_case(vehicle: str, case: str, sparse: bool = True) -> dict:
    seed = 0
    unnamed = case == "unnamed"
    if case.startswith("none:"):
        ids, seed = [], int(case.split(":")[1])
    elif unnamed:
        ids = []
    else:
        ids = case.split("+")
    make = wheel_runs if vehicle == "wheel" else robot_runs
    runs = make(ids, seed, unnamed)
    t0 = time.perf_counter()
    d = dg.diagnose(runs, params=PARAMS, sparse_fallback=sparse or unnamed)
    wall = time.perf_counter() - t0
    truth = sorted(label(i, vehicle) for i in ids)
    named = [n["label"] for n in d.named_effects]
    gap_b = float(np.sqrt(np.mean(np.square(list(d.gap_before.values())))))
    gap_a = float(np.sqrt(np.mean(np.square(list(d.gap_after.values())))))
    if unnamed:
        hit = d.status == "unnamed_effect" and not named
    else:
        # A hit: each hidden effect named, or in the ambiguity set reported with a named one.
        sets = [{n["label"], *(a["label"] for a in n.get("alternatives", []))}
                for n in d.named_effects]  # fmt: skip
        hit = len(sets) == len(truth) and all(any(t in st for st in sets) for t in truth)
    return {
        "vehicle": vehicle,
        "case": case,
        "hidden": truth if not unnamed else ["unnamed: linear body damping"],
        "named": named,
        "alternatives": {
            n["label"]: [a["label"] for a in n.get("alternatives", [])] for n in d.named_effects
        },
        "unnamed": None if d.unnamed is None else d.unnamed.get("formula"),
        "status": d.status,
        "hit": bool(hit),
        "gap_before": gap_b,
        "gap_after": gap_a,
        "gap_after_max_channel": float(max(d.gap_after.values())),
        "fitted": {
            n["label"]: {p: v["value"] for p, v in n["parameters"].items()} for n in d.named_effects
        },  # fmt: skip
        "final_z": d.final.noise_floor_z,
        "verdict": d.verdict,
        "identifiability": d.suggestions,
        "wall_s": wall,
        "timings": d.timings,
    }


def table(rows: list[dict]) -> str:
    lines = [
        "| case | hidden | named | status | gap before | gap after | wall (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['case']} | {', '.join(r['hidden']) or '-'} | "
            f"{', '.join(r['named']) or (r['unnamed'] or '-')} | {r['status']} | "
            f"{r['gap_before']:.2f} | {r['gap_after']:.2f} | {r['wall_s']:.0f} |"
        )
    single = [r for r in rows if "+" not in r["case"] and not r["case"].startswith(("none",
              "unnamed"))]  # fmt: skip
    none = [r for r in rows if r["case"].startswith("none")]
    two = [r for r in rows if "+" in r["case"]]
    ok_gap = [r for r in single if r["hit"] and r["gap_after"] <= 1.5]
    lines += [
        "",
        f"Single hidden effects: named correctly {sum(r['hit'] for r in single)}/{len(single)}, "
        f"of which gap after <= 1.5x noise {len(ok_gap)}; "
        f"no hidden effect: false positives {sum(not r['hit'] for r in none)}/{len(none)}; "
        f"two hidden effects: both named {sum(r['hit'] for r in two)}/{len(two)}; "
        f"median wall time {np.median([r['wall_s'] for r in rows]):.0f} s.",
    ]
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicle", choices=["wheel", "robot"], default="wheel")
    ap.add_argument("--cases", nargs="*", help="default: all (see cases())")
    ap.add_argument(
        "--no-sparse",
        action="store_true",
        help="no sparse-regression fallback except in the unnamed case (faster)",
    )
    args = ap.parse_args(argv)
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"diagnose_hidden_{args.vehicle}.jsonl"
    done = {}
    if path.exists():
        for line in path.read_text().splitlines():
            r = json.loads(line)
            done[r["case"]] = r
    todo = args.cases or cases(args.vehicle)
    for case in todo:
        if case in done:
            continue
        print(f"{args.vehicle} {case} ...", flush=True)
        r = run_case(args.vehicle, case, sparse=not args.no_sparse)
        print(f"  -> {r['named'] or r['unnamed']} ({r['status']}), gap {r['gap_before']:.1f} -> "
              f"{r['gap_after']:.2f}, {r['wall_s']:.0f} s", flush=True)  # fmt: skip
        with open(path, "a") as f:
            f.write(json.dumps(r) + "\n")
        done[case] = r
    rows = [done[c] for c in cases(args.vehicle) if c in done]
    md = table(rows)
    (RESULTS / f"diagnose_hidden_{args.vehicle}.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
