"""Write the synthetic data files of the fitting configs in ``configs/data/``.

``configs/data/wheel_run.csv`` (for ``configs/fit_dynamics_wheel.yaml``): a run of
``jaxslip.SingleWheel`` (M = 2 kg, r = 0.3 m, the defaults) on a
``SmoothPiecewiseLinear`` curve with the true ``mu_peak = 0.8``, ``lambda_peak = 0.15``
(``full_slip_ratio`` 0.66 and ``width`` 0.03, the defaults), under a trapezoid torque of
9 N m (start 0.1 s, rise 1.0 s, hold 0.2 s, fall 0.5 s) that drives the slip past the
peak (to about 0.4). 401 samples on [0, 2.5] s of ``v`` (m/s) and ``thetadot`` (rad/s)
with 1 % Gaussian noise: per sample ``sigma = 0.01 max(|y|, 0.01 max|y|)`` (1 % of the
value, floored at 1 % of the channel's maximum), written beside the data as ``sigma_v``
and ``sigma_thetadot``. Solved with Rodas4, rtol 1e-8, atol 1e-10; noise seed 0.

``configs/data/goodyear_60psi_fx_nominal.csv`` (for ``configs/fit_curve.yaml``): the
braking longitudinal force of the shipped Goodyear 335/65R22.5 G275 MSA 60 psi ``.tir``
file's MF 5.2 model (``jaxslip.tires.tir.MagicFormula52``) at its nominal load
``FNOMIN = 21674 N``, mirrored to positive slip (``s = -kappa``, ``force = -Fx0(-s)``), at
41 slips on [0, 0.8], with Gaussian noise of 0.5 % of the load on the force (``sigma_mu =
0.005``; seed 1). At a fixed load and zero camber the MF 5.2 ``Fx0`` is a 4-parameter Magic
Formula, so the true ``jaxslip.MagicFormula`` values (B, C, D, E; no shifts) are known;
they are written in the file's header comment.

    python experiments/make_wheel_data.py
"""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import jaxslip as js  # noqa: E402
from jaxslip.tires.tir import MagicFormula52  # noqa: E402

DATA = Path(__file__).resolve().parent.parent / "configs" / "data"

TRUE = {"mu_peak": 0.8, "lambda_peak": 0.15}
TORQUE = js.Trapezoid(peak=9.0, t_start=0.1, t_rise=1.0, t_hold=0.2, t_fall=0.5)
CFG = js.SolverConfig(solver="Rodas4", rtol=1e-8, atol=1e-10)
TS = np.linspace(0.0, 2.5, 401)


def wheel_run(path: Path) -> None:
    wheel = js.SingleWheel(curve=js.SmoothPiecewiseLinear(**TRUE), torque=TORQUE)
    run = js.simulation.synthetic.synthetic_run(wheel, TS, ("v", "thetadot"), seed=0, config=CFG)
    slip = np.asarray(wheel.evaluate_outputs(run.ts, run.solution.ys)["slip"])
    cols = run.columns("t")
    header = [
        "Synthetic single-wheel run written by experiments/make_wheel_data.py (do not edit).",
        "jaxslip.SingleWheel (M = 2 kg, r = 0.3 m) on SmoothPiecewiseLinear with TRUE",
        f"mu_peak = {TRUE['mu_peak']}, lambda_peak = {TRUE['lambda_peak']} (full_slip_ratio "
        f"{float(wheel.curve.full_slip_ratio):g}, width {float(wheel.curve.width):g}); torque trapezoid",
        "peak 9 N m, t_start 0.1 s, t_rise 1.0 s, t_hold 0.2 s, t_fall 0.5 s; initial state 0;",
        "Rodas4 rtol 1e-8 atol 1e-10.",
        f"Peak slip {slip.max():.3f}. v [m/s] and thetadot [rad/s] carry 1 % Gaussian noise",
        "(seed 0): sigma = 0.01 max(|y|, 0.01 max|y|), given per sample in sigma_v and",
        "sigma_thetadot. t [s].",
    ]
    write_csv(path, header, cols)


def tire_samples(path: Path) -> None:
    mf = MagicFormula52.from_tir("335_65R22_5_G275MSA_60psi")
    fz = float(mf.FNOMIN)
    s = np.linspace(0.0, 0.8, 41)
    force = -np.asarray(mf.fx0(-s, fz))
    rng = np.random.default_rng(1)
    noisy = force + 0.005 * fz * rng.standard_normal(s.shape)
    # The MF 5.2 pure-slip Fx0 at Fz = FNOMIN (dfz = 0), zero camber, braking (sgn kappa = -1),
    # as jaxslip.MagicFormula: mu(s) = D sin(C atan(B s - E (B s - atan(B s)))).
    C = float(mf.PCX1 * mf.LCX)
    D = float(mf.PDX1 * mf.LMUX)
    E = min(float(mf.PEX1 * (1.0 + mf.PEX4) * mf.LEX), 1.0)
    B = float(mf.PKX1 * mf.LKX / (C * D))
    mu_check = D * np.sin(C * np.arctan(B * s - E * (B * s - np.arctan(B * s))))
    assert np.max(np.abs(mu_check - force / fz)) < 1e-6, np.max(np.abs(mu_check - force / fz))
    k_pk, m_pk = (float(x) for x in mf.longitudinal_peak(fz))
    header = [
        "Synthetic tire samples written by experiments/make_wheel_data.py (do not edit).",
        "Braking longitudinal force of the Goodyear 335/65R22.5 G275 MSA 60 psi .tir file",
        "(jaxslip.tires.tir.MagicFormula52, shipped as 335_65R22_5_G275MSA_60psi) at its nominal",
        f"load FNOMIN = {fz:.0f} N, mirrored: slip s = -kappa [-], force = -Fx0(-s) [N],",
        "load [N]; 41 slips on [0, 0.8]; Gaussian noise of 0.005 * load on the force (seed 1).",
        f"Noise-free truth as jaxslip.MagicFormula: B = {B:.6f}, C = {C:.6f}, D = {D:.6f},",
        f"E = {E:.6f}, no shifts; MF peak mu {-m_pk:.6f} at slip {-k_pk:.6f}.",
    ]
    write_csv(path, header, {"slip": s, "force": noisy, "load": np.full(s.shape, fz)})


def write_csv(path: Path, header: list[str], cols: dict[str, np.ndarray]) -> None:
    lines = [f"# {h}" for h in header]
    lines.append(",".join(cols))
    for row in zip(*cols.values(), strict=True):
        lines.append(",".join(f"{x:.10g}" for x in row))
    path.write_text("\n".join(lines) + "\n")
    print(f"wrote {path} ({len(next(iter(cols.values())))} rows)")


def main() -> None:
    DATA.mkdir(parents=True, exist_ok=True)
    wheel_run(DATA / "wheel_run.csv")
    tire_samples(DATA / "goodyear_60psi_fx_nominal.csv")


if __name__ == "__main__":
    main()
