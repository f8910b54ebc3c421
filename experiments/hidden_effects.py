"""Make "measured" single-wheel runs from a richer model with hidden effects switched on.

For the discrepancy workflow: the runs come from :class:`jaxslip.AugmentedWheel` (the paper's
wheel, M = 2 kg, r = 0.3 m, SmoothPiecewiseLinear mu_peak 0.8, lambda_peak 0.15) with zero,
one or two effects of :mod:`jaxslip.vehicles.effects` at the strengths below, under three torque
programmes that excite different physics:

* ``spin``: a 9 N m trapezoid that drives the slip past the traction peak (curve shape,
  saturation, lag);
* ``cruise``: 1.5 N m for 4 s, then coasting (resistances, drag, slope, bearing friction);
* ``reverse``: +3 N m then -3 N m (direction-dependent effects, Coulomb friction).

Each run samples ``v`` (m/s) and ``thetadot`` (rad/s) at 100 Hz with 1% noise (per sample
``sigma = 0.01 max(|y|, 0.01 max|y|)``, :func:`jaxslip.simulation.synthetic.synthetic_run`); sensor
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
from jaxslip.vehicles import effects as fx  # noqa: E402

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

# The omni robot (paper masses, wheel_angles off, SmoothPiecewiseLinear mu_peak 0.3,
# lambda_peak 0.15): strengths scaled to its 50 kg body and ~1 m/s speeds.
ROBOT_STRENGTHS: dict[str, dict[str, float | str]] = {
    "rolling_resistance": {"c_rr": 0.03},
    "viscous_bearing_friction": {"b": 0.1},
    "coulomb_drivetrain_friction": {"T_c": 0.4},
    "torque_saturation": {"tau_max": 3.0},
    "actuator_lag": {"T": 0.15},
    "radius_error": {"delta": 0.03},
    "peak_slip_shift": {"scale": 1.4},
    "quadratic_drag": {"c_d": 4.0},
    "ground_slope": {"angle": 0.02, "mass": 50.0},
    "sensor_bias": {"bias": 0.02, "channel": "V1"},
    "sensor_scale": {"scale_error": 0.03, "channel": "thetadot1"},
}
ROBOT_CHANNELS = ("V1", "V2", "psidot", "thetadot1", "thetadot2", "thetadot3")
# Per run: duration (s), and per wheel (peak N m, t_start, t_rise, t_hold, t_fall) pulses:
# cruising pulses below the traction limit (r mu_peak N = 4.9 N m), spin-ups past it, and
# sign reversals, at different times per wheel (the body turns and translates).
ROBOT_RUNS = {
    "drive": (
        20.0,
        (
            ((4.0, 0.5, 0.5, 3.0, 0.5), (8.0, 6.0, 0.3, 0.8, 0.3), (-4.0, 11.0, 0.5, 3.0, 0.5)),
            ((-4.0, 0.5, 0.5, 3.0, 0.5), (-3.0, 8.0, 0.5, 2.0, 0.5), (4.5, 14.0, 0.5, 3.0, 0.5)),
            ((2.0, 2.0, 0.5, 2.0, 0.5), (-7.0, 9.0, 0.3, 0.8, 0.3), (3.0, 15.0, 0.5, 2.5, 0.5)),
        ),
    ),
    "check": (
        10.0,
        (
            ((3.5, 0.5, 0.5, 2.5, 0.5), (-6.0, 5.0, 0.3, 0.6, 0.3)),
            ((-3.5, 0.5, 0.5, 2.5, 0.5), (5.0, 6.0, 0.3, 0.6, 0.3)),
            ((1.0, 1.0, 0.5, 2.0, 0.5), (-2.0, 6.5, 0.5, 1.5, 0.5)),
        ),
    ),
}
ROBOT_RATE = 20.0  # Hz


def robot_torques(name: str, ts: np.ndarray) -> list[np.ndarray]:
    """The wheel torques of robot run ``name`` at ``ts``, N m."""
    _, wheels = ROBOT_RUNS[name]
    return [
        sum(
            np.asarray(js.Trapezoid(peak=p, t_start=a, t_rise=b, t_hold=c, t_fall=d)(ts))
            for p, a, b, c, d in pulses
        )
        for pulses in wheels
    ]


def make_robot_runs(ids: list[str], seed: int = 0, noise: float = 0.01, extra=()):
    """``{run: (SyntheticRun, torques)}`` of the open-loop robot with ``ids`` (and the
    effect modules ``extra``) hidden."""
    unknown = [i for i in ids if i not in ROBOT_STRENGTHS]
    if unknown:
        raise SystemExit(f"unknown robot effects {unknown}; allowed: {', '.join(ROBOT_STRENGTHS)}")
    effects = (*(fx.EFFECTS[i](**ROBOT_STRENGTHS[i]) for i in ids), *extra)
    out = {}
    for k, (name, (dur, _)) in enumerate(ROBOT_RUNS.items()):
        ts = np.linspace(0.0, dur, int(round(ROBOT_RATE * dur)) + 1)
        taus = robot_torques(name, ts)
        base = js.OmniRobot(
            curve=js.SmoothPiecewiseLinear(mu_peak=0.3, lambda_peak=0.15),
            torques=tuple(js.Sampled(times=ts, values=t, method="linear") for t in taus),
            wheel_angles=False,
        )
        model = js.AugmentedOmniRobot(base, effects)
        run = js.simulation.synthetic.synthetic_run(model, ts, ROBOT_CHANNELS, noise=noise,
                                         seed=1000 * seed + k)  # fmt: skip
        out[name] = (run, taus)
    return out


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


def make_runs(ids: list[str], seed: int = 0, noise: float = 0.01, extra=()):
    """``{programme: SyntheticRun}`` of the wheel with the effects ``ids`` (and the effect
    modules ``extra``, e.g. an unnamed one) hidden in it."""
    effects = (*true_effects(ids), *extra)
    runs = {}
    for k, (name, torque) in enumerate(PROGRAMMES.items()):
        base = js.SingleWheel(
            curve=js.SmoothPiecewiseLinear(mu_peak=0.8, lambda_peak=0.15), torque=torque
        )
        model = js.AugmentedWheel(base, effects)
        ts = np.linspace(0.0, DURATION[name], int(round(100 * DURATION[name])) + 1)
        runs[name] = js.simulation.synthetic.synthetic_run(
            model, ts, CHANNELS, noise=noise, seed=1000 * seed + k
        )
    return runs


def _write_csv(path: Path, header: str, cols: dict[str, np.ndarray]) -> None:
    lines = [",".join(cols)]
    n = len(next(iter(cols.values())))
    lines += [",".join(f"{cols[c][i]:.12g}" for c in cols) for i in range(n)]
    path.write_text(header + "\n".join(lines) + "\n")


def write_robot(out: Path, ids: list[str], seed: int, noise: float) -> None:
    out.mkdir(parents=True, exist_ok=True)
    runs = make_robot_runs(ids, seed, noise)
    for name, (run, taus) in runs.items():
        cols = run.columns("t")
        cols = {"t": cols.pop("t"), **{f"tau{i + 1}": t for i, t in enumerate(taus)}, **cols}
        header = (
            f"# SYNTHETIC omni-robot run '{name}' written by experiments/hidden_effects.py "
            f"(seed {seed}, noise {noise:g}); the hidden effects are in truth.json\n"
        )
        _write_csv(out / f"{name}.csv", header, cols)
    truth = {
        "vehicle": "omni_robot",
        "effects": [{"id": i, **ROBOT_STRENGTHS[i]} for i in ids],
        "seed": seed,
        "noise": noise,
        "runs": list(runs),
        "base": {"model": "OmniRobot", "mass": 50.0, "radius": 0.1, "wheel_angles": False,
                 "curve": {"model": "smooth_piecewise_linear", "mu_peak": 0.3,
                           "lambda_peak": 0.15}},
    }  # fmt: skip
    (out / "truth.json").write_text(json.dumps(truth, indent=2) + "\n")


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
        _write_csv(out / f"{name}.csv", header, cols)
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
    ap.add_argument("--vehicle", choices=["wheel", "robot"], default="wheel")
    args = ap.parse_args(argv)
    ids = [] if args.effects == ["none"] else list(args.effects)
    (write_robot if args.vehicle == "robot" else write)(args.out, ids, args.seed, args.noise)
    print(f"wrote {args.out}: {args.vehicle} runs; hidden: {ids or 'none'}")


if __name__ == "__main__":
    main()
