"""The loader paper's results: Fig. 5-7 and the lift-off question, with jaxslip.

    python experiments/loader_paper.py [--quick]

1. A ride at 20 km/h over an ISO 8608 class-D road (seed 0), with an empty and a
   2000 kg bucket, each beside its smooth-road twin (one vmapped solve): the normalised
   dynamic pressures of the rear (Fig. 5) and front (Fig. 6) wheels and the speed
   normalised to the smooth-road speed (Fig. 7).
2. A speed sweep, 5 to 30 km/h, over two road realisations plus the smooth road, empty and
   loaded (one vmapped solve): the fraction of time with a wheel off the ground per axle and
   the mean speed loss. Does the rear axle lift off below about 24 km/h?

Writes ``experiments/results/loader/{paper.json, ride.npz, sweep.npz, fig5.png, fig6.png,
fig7.png, sweep.png}``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

import jaxslip
from jaxslip.identification.loader_opt import ride_metrics, ride_models

OUT = Path(__file__).parent / "results" / "loader"
CONFIG = jaxslip.SolverConfig(
    solver="Rodas5", rtol=1e-5, atol=1e-7, max_steps=200_000, adjoint="forward"
)


def solve(batch, t1, n_save):
    t = time.perf_counter()
    sol = jaxslip.simulate_batch(batch.models, t1=t1, n_save=n_save, config=CONFIG)
    sol.ys.block_until_ready()
    return sol, time.perf_counter() - t


def fig_pressures(ts, out, batch, keys, title, path):
    fig = Figure(figsize=(10, 6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(keys), 1, sharex=True)
    for ax, key in zip(axes, keys, strict=True):
        for i, r in enumerate(batch.index):
            if r["realisation"] < 0:
                continue
            heavy = r["payload_kg"] > 0
            ax.plot(ts, out[key][i], lw=1.8 if heavy else 0.8, color="k" if heavy else "C0",
                    label=f"bucket {r['payload_kg']:.0f} kg")  # fmt: skip
        ax.axhline(0.0, color="r", lw=0.6)
        ax.set_ylabel(f"{key}: N / N_static [-]")
        ax.legend(fontsize=8)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(title)
    fig.savefig(path, dpi=120)


def main(quick: bool = False):
    OUT.mkdir(parents=True, exist_ok=True)
    report = {}
    # ------------------------------------------------------------ Fig. 5-7
    t1, n = (6.0, 301) if quick else (20.0, 1001)
    ride = ride_models([20.0], [0.0, 2000.0], "D", [0])
    sol, wall = solve(ride, t1, n)
    rows, out = ride_metrics(ride, sol)
    ts = np.asarray(sol.ts[0])
    np.savez(OUT / "ride.npz", ts=ts, **{k: v for k, v in out.items()})
    report["ride"] = {"wall_s": wall, "members": ride.index, "metrics": rows}
    fig_pressures(ts, out, ride, ["p2", "p4"], "Fig. 5: rear wheels, 20 km/h, ISO D",
                  OUT / "fig5.png")  # fmt: skip
    fig_pressures(ts, out, ride, ["p1", "p3"], "Fig. 6: front wheels, 20 km/h, ISO D",
                  OUT / "fig6.png")  # fmt: skip
    fig = Figure(figsize=(10, 4), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for p in (0.0, 2000.0):
        i = ride.members(payload_kg=p, realisation=0)[0]
        j = ride.members(payload_kg=p, realisation=-1)[0]
        ax.plot(ts, out["forward_speed"][i] / np.mean(out["forward_speed"][j][ts > 2]),
                lw=1.8 if p else 0.8, color="k" if p else "C0", label=f"bucket {p:.0f} kg")  # fmt: skip
    ax.set(xlabel="time [s]", ylabel="v / v_smooth [-]", title="Fig. 7: speed / smooth-road speed")
    ax.legend()
    fig.savefig(OUT / "fig7.png", dpi=120)
    print("ride", wall, "s")
    for r, m in zip(ride.index, rows, strict=True):
        print(r, {k: round(v, 4) if isinstance(v, float) else v for k, v in m.items()})

    # ------------------------------------------------------------ speed sweep
    speeds = [5.0, 10.0, 15.0, 20.0, 25.0, 30.0]
    seeds = [0, 1] if quick else [0, 1, 2]
    t1s, ns = (6.0, 301) if quick else (12.0, 601)
    sweep = ride_models(speeds, [0.0, 2000.0], "D", seeds)
    sol, wall = solve(sweep, t1s, ns)
    rows, out = ride_metrics(sweep, sol)
    table = []
    for v in speeds:
        for p in (0.0, 2000.0):
            idx = [
                i
                for i in sweep.members(speed_kmh=v, payload_kg=p)
                if sweep.index[i]["realisation"] >= 0
            ]
            sm = sweep.members(speed_kmh=v, payload_kg=p, realisation=-1)[0]
            table.append({
                "speed_kmh": v, "payload_kg": p,
                "liftoff_rear": float(np.mean([rows[i]["liftoff_rear"] for i in idx])),
                "liftoff_front": float(np.mean([rows[i]["liftoff_front"] for i in idx])),
                "speed_loss_pct": float(100 * (1 - np.mean([rows[i]["speed_ratio"] for i in idx]))),
                "smooth_speed_kmh": rows[sm]["mean_speed_kmh"],
                "rms_seat_acc": float(np.mean([rows[i]["rms_seat_acc"] for i in idx])),
                "min_p_rear": float(np.min([rows[i]["min_p_rear"] for i in idx])),
                "min_p_front": float(np.min([rows[i]["min_p_front"] for i in idx])),
                "all_ok": bool(all(rows[i]["ok"] for i in idx + [sm])),
            })  # fmt: skip
    report["sweep"] = {"wall_s": wall, "t1": t1s, "seeds": seeds, "table": table}
    np.savez(OUT / "sweep.npz", **{k: np.asarray([r[k] for r in table]) for k in table[0]})
    print("sweep", wall, "s")
    for r in table:
        print({k: round(v, 4) if isinstance(v, float) else v for k, v in r.items()})
    fig = Figure(figsize=(11, 4), layout="constrained")
    FigureCanvasAgg(fig)
    a, b = fig.subplots(1, 2)
    for p, ls in ((0.0, "--"), (2000.0, "-")):
        rr = [r for r in table if r["payload_kg"] == p]
        v = [r["speed_kmh"] for r in rr]
        a.plot(v, [r["liftoff_rear"] for r in rr], "o" + ls, color="C3", label=f"rear, {p:.0f} kg")
        a.plot(
            v, [r["liftoff_front"] for r in rr], "s" + ls, color="C0", label=f"front, {p:.0f} kg"
        )
        b.plot(v, [r["speed_loss_pct"] for r in rr], "o" + ls, color="k", label=f"{p:.0f} kg")
    a.axvline(24.0, color="0.5", lw=0.8)
    a.set(xlabel="target speed [km/h]", ylabel="time fraction with a wheel off [-]",
          title="lift-off per axle (ISO D)")  # fmt: skip
    b.set(xlabel="target speed [km/h]", ylabel="speed loss vs smooth road [%]", title="speed loss")
    a.legend(fontsize=8)
    b.legend(fontsize=8)
    fig.savefig(OUT / "sweep.png", dpi=120)
    (OUT / "paper.json").write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    main(ap.parse_args().quick)
