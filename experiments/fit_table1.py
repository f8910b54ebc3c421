"""Which unknowns reproduce Table I? A fit of what the paper leaves out to its three errors.

Balakrishna & Ghosal's Table I gives the maximum radial error of the model-based
controller on a 2 m circle: 0.15 m (mu_peak 0.80, Kp 2), 0.58 m (0.20, 1) and 1.71 m
(0.08, 2), Kv = 2 sqrt(Kp). The paper does not give the circle's lap time, the start state
or how the 50 kg weight is shared by the three wheels, and the errors depend strongly on
them. This script uses jaxslip to find values of those unknowns that reproduce the table:

1. a coarse vmapped sweep (``jaxslip.sweep``) over lap time ``T`` (s), start speed as a
   fraction ``s0`` of the reference speed (0 = at rest, 1 = already on the circle) and the
   load fraction ``f1`` on wheel 1 (1/3 = equal split; the others share the rest), for the
   three cases at once, ranking combinations by the misfit
   ``sqrt(mean(log(e / e_paper)**2))``;
2. successively finer vmapped grids around the two best combinations. (The misfit is a
   maximum over time of a nearly chaotic run at mu_peak 0.08, so it is rough in the
   unknowns: a zoomed grid is more robust here than a gradient method.)

    python experiments/fit_table1.py [--quick]

Writes ``experiments/results/table1_fit.json`` and prints the table.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxslip as js
from jaxslip.simulation.sweeps import MemberList

jax.config.update("jax_enable_x64", True)  # this script's own JAX code (the LM fit) too

PAPER = {"mu_peak": [0.80, 0.20, 0.08], "kp": [2.0, 1.0, 2.0], "error_m": [0.15, 0.58, 1.71]}
G = 9.80665
MASS = 50.0


def closed_loop(mu_peak, kp, period, f1, heading="fixed"):
    loads = MASS * G * jnp.stack([f1, 0.5 * (1 - f1), 0.5 * (1 - f1)])
    return js.ClosedLoop(
        js.OmniRobot(curve=js.PiecewiseLinear(mu_peak=mu_peak), wheel_loads=loads),
        js.ModelBased(kp=kp, kv=2.0 * jnp.sqrt(kp)),
        js.Circle(radius=2.0, period=period, heading=heading),
    )


def make_build(heading):
    def build(p):
        model = closed_loop(p["mu_peak"], p["kp"], p["period"], p["f1"], heading)
        return model, model.initial_state("rest", speed_fraction=p["s0"])

    return build


def metrics(model, sol):
    out = model.evaluate_outputs(sol.ts, sol.ys)
    return {"max_radial_error_m": jnp.max(out["radial_error"])}


def misfit(errors):
    e = np.asarray(errors, dtype=float)
    return float(np.sqrt(np.mean(np.log(e / np.asarray(PAPER["error_m"])) ** 2)))


def run_coarse(heading, periods, s0s, f1s, config, t1):
    combos = [(T, s, f) for T in periods for s in s0s for f in f1s]
    cols = {k: [] for k in ("mu_peak", "kp", "period", "s0", "f1")}
    for T, s, f in combos:
        for mu, kp in zip(PAPER["mu_peak"], PAPER["kp"], strict=True):
            for k, v in zip(cols, (mu, kp, T, s, f), strict=True):
                cols[k].append(v)
    # Every member runs the same horizon t1 (one compiled solve for all of them).
    res = js.sweep(make_build(heading), MemberList.from_dict(cols), metrics=metrics,
                   t1=t1, n_save=401, config=config, chunk_size=64, progress=False)  # fmt: skip
    err = res.dataset["max_radial_error_m"].values.reshape(len(combos), 3)
    ok = res.dataset["status"].values.reshape(len(combos), 3) == 0
    rows = []
    for (T, s, f), e, good in zip(combos, err, ok, strict=True):
        rows.append({"period_s": T, "s0": s, "f1": f, "errors_m": e.tolist(),
                     "misfit": misfit(e) if good.all() else float("inf")})  # fmt: skip
    rows.sort(key=lambda r: r["misfit"])
    return rows, res.timings


def zoom(row, heading, config, t1, levels=2):
    """Refine around ``row`` with successively finer vmapped grids (each a ``jaxslip.sweep``)."""
    best = row
    dT, ds, df = 0.25 * best["period_s"], 0.25, 0.08
    history = []
    for _ in range(levels):
        periods = np.clip(best["period_s"] + dT * np.linspace(-1, 1, 5), 3.0, 60.0)
        s0s = np.clip(best["s0"] + ds * np.linspace(-1, 1, 5), 0.0, 1.0)
        f1s = np.clip(best["f1"] + df * np.linspace(-1, 1, 3), 0.05, 0.9)
        rows, _ = run_coarse(
            heading, np.unique(periods), np.unique(s0s), np.unique(f1s), config, t1
        )
        if rows[0]["misfit"] < best["misfit"]:
            best = rows[0]
        history.append(best["misfit"])
        dT, ds, df = dT / 2.5, ds / 2.5, df / 2.5
    return {**best, "zoom_misfits": history}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="a smaller coarse grid")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "table1_fit.json"))
    args = ap.parse_args(argv)
    config = js.SolverConfig(solver="Rodas5", rtol=1e-8, atol=1e-10, linear_solver="inverse")
    periods = [8.0, 12.0, 20.0] if args.quick else [6.0, 8.0, 10.0, 12.0, 15.0, 20.0, 25.0, 30.0]
    s0s = [0.0, 1.0] if args.quick else [0.0, 0.25, 0.5, 0.75, 1.0]
    f1s = [1 / 3] if args.quick else [0.2, 1 / 3, 0.5]
    report = {"paper": PAPER, "unknowns": {
        "period_s": "lap time of the 2 m circle", "s0": "start speed / reference speed",
        "f1": "share of the weight on wheel 1 (the others split the rest)"}}  # fmt: skip
    tic = time.perf_counter()
    for heading in ("fixed", "tangent"):
        t1 = 20.0  # Table I's horizon is not given either: one 20 s run for every member
        rows, timings = run_coarse(heading, periods, s0s, f1s, config, t1)
        best = [zoom(r, heading, config, t1) for r in rows[:2]]
        best.sort(key=lambda r: r["misfit"])
        report[heading] = {"coarse_best": rows[:5], "coarse_members": 3 * len(rows),
                           "coarse_timings_s": timings, "refined": best}  # fmt: skip
    report["wall_s"] = time.perf_counter() - tic
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(report, indent=1))

    print(f"\nTable I fit (jaxslip, {report['wall_s']:.0f} s); paper errors {PAPER['error_m']} m\n")
    print(f"{'heading':<9}{'T s':>7}{'s0':>7}{'f1':>7}   errors m (mu 0.80 / 0.20 / 0.08)   misfit")
    for heading in ("fixed", "tangent"):
        for tag, r in (
            ("coarse", report[heading]["coarse_best"][0]),
            ("refined", report[heading]["refined"][0]),
        ):
            e = " / ".join(f"{v:.3f}" for v in r["errors_m"])
            print(
                f"{heading:<9}{r['period_s']:>7.2f}{r['s0']:>7.2f}{r['f1']:>7.3f}   {e:<34} {r['misfit']:.3f}  ({tag})"
            )


if __name__ == "__main__":
    main()
