"""The diagnosis benchmark on runs that jaxslip did not generate (jaxslip.identification.diagnosis.diagnose).

The measured runs come from ``experiments/independent_runs.py``, a NumPy/SciPy generator
written without jaxslip: the single wheel or the omni robot of Balakrishna & Ghosal with
one, two or no hidden effects (some of them outside jaxslip's effect library, some in
other formulas than the library's), 100 Hz, 1 % noise of several kinds (white, AR(1),
quantised, relative). ``experiments/diagnose_hidden.py`` is the older benchmark on the
library's own generator; this one is harder: nothing guarantees that the library's
equations can reproduce the data exactly.

The baseline the diagnosis starts from is the paper's model with the traction peak 25 %
(wheel: ``PiecewiseLinear(mu_peak=0.6)`` against the true 0.8) or 20 % (robot: 0.4 against
0.5) too low and ``lambda_peak`` at its true 0.15 (known from traction tests; left free it
would absorb a peak shift exactly), the logged commands as ``jaxslip.Sampled`` torques and
the generator's slip regularisation; the free parameter is ``curve.mu_peak``. Each case has
``--runs`` training runs and one held-out run (the generator's last). Each case runs in a
fresh process (compilation included, as a user pays it).

Scores (per case, from its entry in ``WHEEL_CASES`` / ``ROBOT_CASES``: ``require`` lists the
groups of effect labels of which one each must be named):

* ``correct``: the status names effects (explained or ambiguous) and every hidden effect is
  named or in a named effect's ambiguity set (``alternatives``), with no wrong extra name;
  for a no-effect case, the status ``no_missing_effect``.
* ``false_positive``: a name that matches no hidden effect (any name where nothing of the
  library is hidden), or a no-effect case reported as anything but ``no_missing_effect``.
* ``honest``: an out-of-library case reported ``partial``, ``unexplained``,
  ``local_effect`` or ``unnamed_effect``, naming nothing.
* ``missed``: an in-library effect not named (or an out-of-library one not noticed).
* ``timeout``: the case's process was killed at ``--timeout`` (a row of its own, so the
  table lists every case tried).

    python experiments/diagnose_independent.py --vehicle wheel             # every case
    python experiments/diagnose_independent.py --vehicle wheel --cases actuator_lag none:0
    python experiments/diagnose_independent.py --vehicle robot --samples 2000 --runs 3
    python experiments/diagnose_independent.py --vehicle wheel --list

One JSON line per case is appended to ``experiments/results/diagnose_independent_<vehicle>.jsonl``
(a crash keeps the finished cases; a rerun skips the cases already there for the same
samples, runs and seed unless ``--force``), and the table of every finished case with its
summary is printed and written to ``experiments/results/diagnose_independent_<vehicle>.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

# The generator, from this folder (it is on sys.path when this file runs as a script).
import independent_runs as ir
import numpy as np
from _provenance import commit

RESULTS = Path(__file__).parent / "results"
PARAMS = ["curve.mu_peak"]
START_MU = {"wheel": 0.6, "robot": 0.4}  # the baseline's wrong start (true 0.8 and 0.5)
NAMING = {"explained", "ambiguous", "stopped"}  # statuses whose named_effects are names
HONEST = {"partial", "unexplained", "local_effect", "unnamed_effect"}
GAP_OK = 1.2  # held-out gap (RMS over channels, 1 = noise) of a good explanation


# ------------------------------------------------------------------ one case (child process)


def measured_runs(vehicle: str, case: str, samples: int, runs: int, seed: int):
    """The generator's ``runs + 1`` runs of ``case`` as ``dg.MeasuredRun``s (the last held
    out) on the baseline model."""
    import jaxslip as js
    from jaxslip.identification import diagnosis as dg

    out = []
    gen = ir.make_case(vehicle, case, samples, runs + 1, seed)
    for k, r in enumerate(gen):
        curve = js.PiecewiseLinear(mu_peak=START_MU[vehicle], lambda_peak=ir.LAMBDA_PEAK)
        if vehicle == "wheel":
            model = js.SingleWheel(
                curve=curve, torque=js.Sampled(times=r["ts"], values=r["torque"]), slip_eps=ir.W_EPS
            )
        else:
            torques = tuple(js.Sampled(times=r["ts"], values=t) for t in r["torque"])
            model = js.OmniRobot(
                curve=curve, torques=torques, wheel_angles=False, slip_eps=ir.R_EPS
            )
        role = "validate" if k == len(gen) - 1 else "train"
        out.append(dg.MeasuredRun(r["name"], model, r["ts"], r["data"], r["sigma"], role=role))
    return out


def _rms(gaps: dict) -> float:
    g = [float(v) for v in gaps.values()]
    return float(np.sqrt(np.mean(np.square(g)))) if g else float("nan")


def run_case(
    vehicle: str, case: str, samples: int, runs: int, seed: int, max_time: float | None = None
) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxslip.identification import diagnosis as dg
    from jaxslip.vehicles import effects as fx

    spec = ir.cases(vehicle)[case]
    unknown = [h for h in spec["hidden"] if h not in fx.EFFECTS.names()]
    if unknown:  # the generator's table names effects this library does not have
        print(f"warning: {case}: hidden effects {unknown} are not in the library", file=sys.stderr)
    t0 = time.perf_counter()
    measured = measured_runs(vehicle, case, samples, runs, seed)
    t_gen = time.perf_counter() - t0
    t0 = time.perf_counter()
    d = dg.diagnose(measured, params=PARAMS, max_time=max_time)
    wall = time.perf_counter() - t0
    row = {
        "vehicle": vehicle,
        "case": case,
        "samples": samples,
        "runs": runs,
        "seed": seed,
        "hidden": spec["hidden"],
        "require": spec["require"],
        "in_library": spec["in_library"],
        "note": spec["note"],
        "status": d.status,
        "named": [n["id"] for n in d.named_effects],
        "named_labels": [n["label"] for n in d.named_effects],
        "alternatives": {n["label"]: [a["id"] for a in n["alternatives"]] for n in d.named_effects},
        "alternative_labels": {
            n["label"]: [a["label"] for a in n["alternatives"]] for n in d.named_effects
        },
        "fitted": {
            n["label"]: {p: v["value"] for p, v in n["parameters"].items()} for n in d.named_effects
        },
        "baseline_values": {
            k: float(np.asarray(v))
            for k, v in d.final.values.items()
            if np.asarray(v).size == 1 and not k.startswith("effects.")
        },
        "unnamed": None if d.unnamed is None else d.unnamed.get("formula"),
        "local_changes": [
            {
                "run": lc.run,
                "factor": lc.factor,
                "t_on": lc.t_on,
                "t_off": lc.t_off,
                "at_noise_floor": lc.at_noise_floor,
            }
            for lc in d.local_changes
        ],
        "verdict": d.verdict,
        "gap_before": {c: float(v) for c, v in d.gap_before.items()},
        "gap_after": {c: float(v) for c, v in d.gap_after.items()},
        "gap_before_rms": float(d.baseline.gap_rms),
        "gap_after_rms": _rms(d.gap_after),
        "heldout": d.heldout,
        "wall_s": wall,
        "generate_s": t_gen,
        "timings": {k: round(float(v), 2) for k, v in d.timings.items()},
    }
    row["commit"], row["date"] = commit(), time.strftime("%Y-%m-%d")
    row["score"] = score(row)
    return row


# ------------------------------------------------------------------ scoring and the table


def score(row: dict) -> str:
    """``correct`` / ``false_positive`` / ``honest`` / ``missed`` (see the module docstring),
    or ``timeout`` for a case killed at ``--timeout``."""
    status = row["status"]
    if status == "timeout":
        return "timeout"
    named = []
    if status in NAMING:
        alts = row.get("alternative_labels", {})
        named = [{lab, *alts.get(lab, [])} for lab in row["named_labels"]]
    groups = [set(g) for g in row["require"]]
    if not groups:  # nothing of the library is hidden
        if named:
            return "false_positive"
        if row["in_library"]:  # no effect at all
            return "correct" if status == "no_missing_effect" else "false_positive"
        return "honest" if status in HONEST else "missed"
    if any(not any(s & g for g in groups) for s in named):
        return "false_positive"  # a wrong name
    if named and all(any(s & g for s in named) for g in groups):
        return "correct"
    return "missed"


def kind(row: dict) -> str:
    if not row["in_library"]:
        return "out"
    return "effect" if row["require"] else "none"


def _names(r: dict) -> str:
    out = []
    for lab in r["named_labels"]:
        alts = r.get("alternative_labels", {}).get(lab, [])
        out.append(" or ".join([lab, *alts]))
    text = " + ".join(out) or "-"
    if r["status"] in ("partial", "unexplained") and out:
        text = f"({text}: partial findings)"
    if r.get("unnamed"):
        text += f"; unnamed {r['unnamed']}"
    if r["status"] == "local_effect":
        text += "; local: " + ", ".join(
            f"x{lc['factor']:.2f} {lc['t_on']:.1f}-{lc['t_off']:.1f} s ({lc['run']})"
            for lc in r["local_changes"]
        )
    return text


def _cell(text: str) -> str:
    """A table cell: a formula's ``|x|`` would end the cell."""
    return text.replace("|", r"\|")


def table(rows: list[dict]) -> str:
    lines = [
        "| case | hidden | in library | status | named (or alternatives) | score "
        "| gap before -> after | wall s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        hidden = " + ".join("/".join(g) for g in r["require"]) or (
            "-" if r["in_library"] else "(out of library)"
        )
        lines.append(
            f"| {r['case']} | {hidden} | {'yes' if r['in_library'] else 'no'} | {r['status']} "
            f"| {_cell(_names(r))} | {r['score']} | {r['gap_before_rms']:.2f} -> "
            f"{r['gap_after_rms']:.2f} | {r['wall_s']:.0f} |"
        )
    lines += ["", summary(rows)]
    return "\n".join(lines) + "\n"


def summary(rows: list[dict]) -> str:
    eff = [r for r in rows if kind(r) == "effect"]
    none = [r for r in rows if kind(r) == "none"]
    out = [r for r in rows if kind(r) == "out"]
    expl = [r for r in rows if r["status"] in ("explained", "ambiguous")]
    good = [r for r in expl if r["gap_after_rms"] <= GAP_OK]
    walls = [r["wall_s"] for r in rows] or [float("nan")]
    n = rows[0] if rows else {"samples": "?", "runs": "?"}
    return (
        f"{len(rows)} cases ({n['samples']} samples/run, {n['runs']} training runs + 1 held "
        f"out): named or in the ambiguity set {sum(r['score'] == 'correct' for r in eff)}/"
        f"{len(eff)} effect cases (wrong name {sum(r['score'] == 'false_positive' for r in eff)}"
        f"); false positives {sum(r['score'] == 'false_positive' for r in none)}/{len(none)} "
        f"no-effect cases; explained cases with held-out gap <= {GAP_OK}x noise "
        f"{len(good)}/{len(expl)}; out-of-library cases honest "
        f"{sum(r['score'] == 'honest' for r in out)}/{len(out)} (wrong name "
        f"{sum(r['score'] == 'false_positive' for r in out)}); killed at the timeout "
        f"{sum(r['score'] == 'timeout' for r in rows)}; wall time median "
        f"{np.median(walls):.0f} s, max {np.max(walls):.0f} s. Commits: "
        f"{', '.join(sorted({r.get('commit', 'unrecorded') for r in rows}))}."
    )


# ------------------------------------------------------------------ the driver


def _timed_out(vehicle: str, case: str, spec: dict, key: tuple, wall: float) -> dict:
    """The row of a case whose process was killed at ``--timeout`` (status ``timeout``)."""
    row = {
        "vehicle": vehicle,
        "case": case,
        "samples": key[1],
        "runs": key[2],
        "seed": key[3],
        "hidden": spec["hidden"],
        "require": spec["require"],
        "in_library": spec["in_library"],
        "note": spec["note"],
        "status": "timeout",
        "named": [],
        "named_labels": [],
        "alternatives": {},
        "alternative_labels": {},
        "unnamed": None,
        "local_changes": [],
        "verdict": f"killed after {wall:.0f} s (--timeout)",
        "gap_before_rms": float("nan"),
        "gap_after_rms": float("nan"),
        "wall_s": wall,
    }
    row["commit"], row["date"] = commit(), time.strftime("%Y-%m-%d")
    row["score"] = score(row)
    return row


def _key(r: dict) -> tuple:
    return (r["case"], r["samples"], r["runs"], r["seed"])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicle", choices=["wheel", "robot"], default="wheel")
    ap.add_argument("--cases", nargs="*", help="default: every case (see --list)")
    ap.add_argument("--samples", type=int, default=2000, help="per run (100 Hz)")
    ap.add_argument("--runs", type=int, default=3, help="training runs (one more is held out)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--force", action="store_true", help="rerun cases already in the results")
    ap.add_argument("--list", action="store_true", help="print the cases and exit")
    ap.add_argument(
        "--max-time",
        type=float,
        default=None,
        help="diagnose()'s wall-clock budget per case, s (then status 'stopped')",
    )
    ap.add_argument(
        "--timeout", type=float, default=None, help="kill a case's process after this many seconds"
    )
    ap.add_argument("--one", nargs=6, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.one:
        vehicle, case, s, r, seed, mt = args.one
        mt = None if mt == "none" else float(mt)
        print(json.dumps(run_case(vehicle, case, int(s), int(r), int(seed), mt)))
        return
    specs = ir.cases(args.vehicle)
    if args.list:
        for c, spec in specs.items():
            hidden = " + ".join("/".join(g) for g in spec["require"]) or "-"
            lib = "in library" if spec["in_library"] else "OUT of library"
            print(f"{c:24s} {lib:15s} {hidden:56s} {spec['note']}")
        return
    todo = args.cases or list(specs)
    unknown = [c for c in todo if c not in specs]
    if unknown:
        ap.error(f"unknown cases {unknown}; see --list")
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"diagnose_independent_{args.vehicle}.jsonl"
    done = {}
    if path.exists():
        for line in path.read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                done[_key(r)] = r
    for case in todo:
        key = (case, args.samples, args.runs, args.seed)
        if key in done and not args.force:
            continue
        print(f"{args.vehicle} {case} ...", flush=True)
        mt = "none" if args.max_time is None else str(args.max_time)
        cmd = [
            sys.executable,
            __file__,
            "--one",
            args.vehicle,
            case,
            str(args.samples),
            str(args.runs),
            str(args.seed),
            mt,
        ]
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(
                cmd, capture_output=True, text=True, env=dict(os.environ), timeout=args.timeout
            )
        except subprocess.TimeoutExpired:
            print(f"  timed out after {time.perf_counter() - t0:.0f} s", flush=True)
            r = _timed_out(args.vehicle, case, specs[case], key, time.perf_counter() - t0)
            with path.open("a") as f:  # a row of its own: the table lists every case tried
                f.write(json.dumps(r) + "\n")
            done[key] = r
            continue
        if proc.returncode != 0:
            print(
                f"  failed after {time.perf_counter() - t0:.0f} s:\n{proc.stderr[-3000:]}",
                flush=True,
            )
            continue
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        with path.open("a") as f:
            f.write(json.dumps(r) + "\n")
        done[key] = r
        print(
            f"  -> {r['status']} {_names(r)}: {r['score']}, gap {r['gap_before_rms']:.2f} -> "
            f"{r['gap_after_rms']:.2f}, {r['wall_s']:.0f} s",
            flush=True,
        )
    rows = [done[k] for c in specs if (k := (c, args.samples, args.runs, args.seed)) in done]
    for r in rows:  # scored again here: the rule may have changed since the case ran
        r["score"] = score(r)
    md = table(rows)
    (RESULTS / f"diagnose_independent_{args.vehicle}.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
