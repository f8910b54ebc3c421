"""Gradient tuning against a grid search over the same gains, with the same loss.

Runs ``configs/tune_gains.yaml`` (the model-based gains ``kp``, ``kv`` of the robot with
slip, robust over mu_peak 0.15 / 0.2 / 0.3; Adam on log gains, 40 evaluations; and a 32 x 32
log grid, 1024 points, over the same loss) through ``jaxslip run`` and prints both methods
side by side: best loss, gains, number of simulations (one simulation = one closed-loop
solve of one scenario member; a gradient evaluation's adjoint solve is not counted
separately), wall time on this machine.

    python experiments/tune_vs_grid.py [--out DIR]
    python experiments/tune_vs_grid.py --from-run runs/tune_gains   # table of a finished run

Writes the run into ``experiments/results/tune_gains/`` (summary.json, history.csv, plots)
and the table into ``experiments/results/tune_vs_grid.json``.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

HERE = Path(__file__).resolve().parent
CONFIG = HERE.parent / "configs" / "tune_gains.yaml"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=HERE / "results" / "tune_gains")
    ap.add_argument(
        "--from-run",
        type=Path,
        default=None,
        help="tabulate a finished `jaxslip run configs/tune_gains.yaml` output folder "
        "(its summary, history and plots are copied into --out) instead of running it",
    )
    args = ap.parse_args()

    if args.from_run is not None:
        if args.out.exists():
            shutil.rmtree(args.out)
        args.out.mkdir(parents=True)
        for name in (
            "summary.json",
            "history.csv",
            "config.resolved.yaml",
            "loss.png",
            "gains.png",
            "paths.png",
            "grid.png",
        ):
            shutil.copy2(args.from_run / name, args.out / name)
        code = 0
    else:
        from jaxslip.cli import main as cli

        if args.out.exists():
            shutil.rmtree(args.out)
        code = cli(["run", str(CONFIG), "--out", str(args.out)])
    s = json.loads((args.out / "summary.json").read_text())
    t, g = s["tuning"], s["grid"]
    rows = [
        {
            "method": "gradient (adam)",
            "loss": t["loss"],
            "kp": t["tuned_gains"]["controller.kp"],
            "kv": t["tuned_gains"]["controller.kv"],
            "simulations": t["num_simulations"],
            "wall_s": t["wall_time_s"],
        },
        {
            "method": f"grid {int(g['num_points'] ** 0.5)}x{int(g['num_points'] ** 0.5)}",
            "loss": g["best_loss"],
            "kp": g["best_gains"]["controller.kp"],
            "kv": g["best_gains"]["controller.kv"],
            "simulations": g["num_simulations"],
            "wall_s": g["wall_time_s"],
        },
    ]
    # The first evaluation at which gradient tuning was within 5% of the grid's best.
    hist = t["history"]["loss"]
    first = next((k for k, v in enumerate(hist) if v <= 1.05 * g["best_loss"]), None)
    m = t["scenario_members"]
    print(f"\n{'method':<18}{'loss':>10}{'kp':>9}{'kv':>9}{'simulations':>13}{'wall s':>9}")
    for r in rows:
        print(
            f"{r['method']:<18}{r['loss']:>10.5f}{r['kp']:>9.3f}{r['kv']:>9.3f}"
            f"{r['simulations']:>13d}{r['wall_s']:>9.1f}"
        )
    print(
        f"\ntuned / grid-best loss = {g['tuned_over_grid_best']:.4f} "
        f"(within 5%: {g['within_5_percent']}); simulations gradient / grid = "
        f"{g['simulation_ratio']:.4f}"
    )
    if first is not None:
        print(
            f"first within 5% of the grid's best at evaluation {first + 1} "
            f"({(first + 1) * m} simulations, {(first + 1) * m / g['num_simulations']:.4f} of the grid's)"
        )
    out = {
        "rows": rows,
        "tuned_over_grid_best": g["tuned_over_grid_best"],
        "within_5_percent": g["within_5_percent"],
        "simulation_ratio": g["simulation_ratio"],
        "first_within_5_percent_evaluation": None if first is None else first + 1,
        "first_within_5_percent_simulations": None if first is None else (first + 1) * m,
        "exit_code": code,
        "platform": s.get("platform"),
    }
    (HERE / "results" / "tune_vs_grid.json").write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
