"""Make "measured" single-wheel runs from a richer model with hidden effects switched on.

For the discrepancy workflow: the runs come from :class:`jaxslip.AugmentedWheel` (the paper's
wheel, M = 2 kg, r = 0.3 m, SmoothPiecewiseLinear mu_peak 0.8, lambda_peak 0.15) with zero,
one or two effects of :mod:`jaxslip.effects` at the strengths below, under three torque
programmes that excite different physics:

* ``spin``: a 9 N m trapezoid that drives the slip past the traction peak (curve shape,
  saturation, lag);
* ``cruise``: 1.5 N m for 4 s, then coasting (resistances, drag, slope, bearing friction);
* ``reverse``: +3 N m then -3 N m (direction-dependent effects, Coulomb friction).

Each run samples ``v`` (m/s) and ``thetadot`` (rad/s) at 100 Hz with 1% noise (per sample
``sigma = 0.01 max(|y|, 0.01 max|y|)``, :func:`jaxslip.synthetic.synthetic_run`); sensor
effects act on what is sampled. Files: ``<run>.csv`` (``t``, ``torque``, ``v``,
``thetadot``, ``sigma_v``, ``sigma_thetadot``) and ``truth.json`` (the hidden effects and
their parameters: for scoring a diagnosis, not for the diagnosis itself).

    python experiments/hidden_effects.py --effects rolling_resistance --seed 0 --out DIR
    python experiments/hidden_effects.py --effects none --seed 3 --out DIR
    python experiments/hidden_effects.py --effects actuator_lag quadratic_drag --out DIR
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import jaxslip as js  # noqa: E402
from jaxslip import effects as fx  # noqa: E402

# Strengths at which each effect is clearly above 1% noise in at least one programme.
STRENGTHS: dict[str, dict[str, float | str]] = {
    "rolling_resistance": {"c_rr": 0.03},
    "viscous_bearing_friction": {"b": 0.02},
    "coulomb_drivetrain_friction": {"T_c": 0.15},
    "torque_saturation": {"tau_max": 5.0},
    "actuator_lag": {"T": 0.15},
    "radius_error": {"delta": 0.03},
    "load_transfer": {"k": 0.25, "mass": 2.0},
    "peak_slip_shift": {"scale": 1.4},
    "quadratic_drag": {"c_d": 0.3},
    "ground_slope": {"angle": 0.03, "mass": 2.0},
    "sensor_bias": {"bias": 0.05, "channel": "v"},
    "sensor_scale": {"scale_error": 0.03, "channel": "thetadot"},
}

PROGRAMMES = {
    "spin": js.Trapezoid(peak=9.0, t_start=0.1, t_rise=1.0, t_hold=0.2, t_fall=0.5),
    "cruise": js.Trapezoid(peak=1.5, t_start=0.1, t_rise=0.5, t_hold=3.5, t_fall=0.2),
    # +3 N m, then -3 N m (braking through standstill into reverse), then coasting.
    "reverse": js.Sampled(
        times=[0.0, 0.1, 0.4, 1.2, 1.5, 2.3, 2.6, 4.0],
        values=[0.0, 0.0, 3.0, 3.0, -3.0, -3.0, 0.0, 0.0],
        method="linear",
    ),
}
DURATION = {"spin": 2.5, "cruise": 6.0, "reverse": 4.0}
CHANNELS = ("v", "thetadot")


def true_effects(ids: list[str]) -> tuple[fx.AbstractEffect, ...]:
    """The hidden effects at the strengths of :data:`STRENGTHS`."""
    unknown = [i for i in ids if i not in STRENGTHS]
    if unknown:
        raise SystemExit(f"unknown effects {unknown}; allowed: {', '.join(STRENGTHS)} or none")
    return tuple(fx.EFFECTS[i](**STRENGTHS[i]) for i in ids)


def make_runs(ids: list[str], seed: int = 0, noise: float = 0.01):
    """``{programme: SyntheticRun}`` of the wheel with the effects ``ids`` hidden in it."""
    effects = true_effects(ids)
    runs = {}
    for k, (name, torque) in enumerate(PROGRAMMES.items()):
        base = js.SingleWheel(
            curve=js.SmoothPiecewiseLinear(mu_peak=0.8, lambda_peak=0.15), torque=torque
        )
        model = js.AugmentedWheel(base, effects)
        ts = np.linspace(0.0, DURATION[name], int(round(100 * DURATION[name])) + 1)
        runs[name] = js.synthetic.synthetic_run(
            model, ts, CHANNELS, noise=noise, seed=1000 * seed + k
        )
    return runs


def write(out: Path, ids: list[str], seed: int, noise: float) -> None:
    out.mkdir(parents=True, exist_ok=True)
    runs = make_runs(ids, seed, noise)
    for name, run in runs.items():
        cols = run.columns("t")
        torque = np.asarray(PROGRAMMES[name](run.ts), dtype=np.float64)
        cols = {"t": cols.pop("t"), "torque": torque, **cols}
        header = (
            f"# SYNTHETIC single-wheel run '{name}' written by experiments/hidden_effects.py "
            f"(seed {seed}, noise {noise:g}); the hidden effects are in truth.json\n"
        )
        lines = [",".join(cols)]
        n = len(run.ts)
        lines += [",".join(f"{cols[c][i]:.12g}" for c in cols) for i in range(n)]
        (out / f"{name}.csv").write_text(header + "\n".join(lines) + "\n")
    truth = {
        "effects": [{"id": i, **STRENGTHS[i]} for i in ids],
        "seed": seed,
        "noise": noise,
        "runs": list(runs),
        "base": {
            "model": "SingleWheel",
            "mass": 2.0,
            "radius": 0.3,
            "curve": {"model": "smooth_piecewise_linear", "mu_peak": 0.8, "lambda_peak": 0.15},
        },
    }
    (out / "truth.json").write_text(json.dumps(truth, indent=2) + "\n")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--effects", nargs="+", default=["none"], help="effect ids, or none")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise", type=float, default=0.01)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    ids = [] if args.effects == ["none"] else list(args.effects)
    write(args.out, ids, args.seed, args.noise)
    print(f"wrote {args.out}: runs {', '.join(PROGRAMMES)}; hidden: {ids or 'none'}")


if __name__ == "__main__":
    main()
