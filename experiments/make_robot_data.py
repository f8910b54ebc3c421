"""Write ``configs/data/robot_run.csv``, the synthetic run of ``configs/fit_dynamics_robot.yaml``.

An open-loop ``jaxslip.OmniRobot`` (the paper's defaults: L = 0.5 m, r = 0.1 m,
M_p = 50 kg, I_p = 5 kg m^2, I_i = 2 kg m^2, loads M_p g / 3; ``wheel_angles=False``) on a
``SmoothPiecewiseLinear`` curve with the true ``mu_peak = 0.3``, ``lambda_peak = 0.15``
(``full_slip_ratio`` 0.66, ``width`` 0.03, the defaults), from rest, 201 samples on
[0, 4] s. Each wheel is driven by two trapezoid pulses of opposite sign at its own times
(:data:`PULSES`): about 40-65 N m, far above the r mu_peak N = 4.9 N m the ground can
take, so every wheel spins up past the peak slip (to |slip| 0.44-0.50, three times
lambda_peak) and is braked back through it.

The pulses' corners lie on the sample grid, so the torque columns, interpolated linearly,
*are* the trapezoids; the run is solved with exactly those columns (as read back from the
file's text) as ``jaxslip.Sampled(method="linear")`` inputs, so the CSV's torques are the
inputs used. Measured: ``V1``, ``V2`` (m/s), ``psidot``, ``thetadot1..3`` (rad/s) with 1 %
Gaussian noise, per sample ``sigma = 0.01 max(|y|, 0.01 max|y|)`` (written as
``sigma_<channel>``; noise seed 0). Solved with Rodas4, rtol 1e-8, atol 1e-10.

    python experiments/make_robot_data.py
"""

from __future__ import annotations

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

# The sibling script (its folder is on sys.path when this one runs): same solve and writer.
from make_wheel_data import CFG, DATA, write_csv  # noqa: E402

import jaxslip as js  # noqa: E402

TRUE = {"mu_peak": 0.3, "lambda_peak": 0.15}
TS = np.linspace(0.0, 4.0, 201)  # s; dt = 0.02 s, a divisor of every pulse corner below
# Per wheel: (peak N m, t_start s, t_rise s, t_hold s, t_fall s) of its two pulses.
PULSES = (
    ((65.0, 0.9, 0.2, 0.3, 0.3), (-40.0, 1.9, 0.3, 0.5, 0.3)),
    ((65.0, 0.2, 0.2, 0.4, 0.3), (-55.0, 1.6, 0.3, 0.3, 0.4)),
    ((-50.0, 0.4, 0.2, 0.4, 0.5), (45.0, 1.9, 0.2, 0.3, 0.3)),
)
CHANNELS = ("V1", "V2", "psidot", "thetadot1", "thetadot2", "thetadot3")


def torque_columns() -> list[np.ndarray]:
    """The wheel torques at ``TS``, N m, as the CSV writes them (10 significant digits)."""
    cols = []
    for pulses in PULSES:
        tau = sum(
            np.asarray(
                js.Trapezoid(peak=p, t_start=t0, t_rise=tr, t_hold=th, t_fall=tf)(TS),
                dtype=np.float64,
            )
            for p, t0, tr, th, tf in pulses
        )
        cols.append(np.asarray([float(f"{x:.10g}") for x in tau]))
    return cols


def robot_run(path) -> None:
    taus = torque_columns()
    robot = js.OmniRobot(
        curve=js.SmoothPiecewiseLinear(**TRUE),
        torques=tuple(js.Sampled(times=TS, values=tau, method="linear") for tau in taus),
        wheel_angles=False,
    )
    run = js.simulation.synthetic.synthetic_run(robot, TS, CHANNELS, seed=0, config=CFG)
    outs = robot.evaluate_outputs(run.ts, run.solution.ys)
    peak = [float(np.max(np.abs(np.asarray(outs[f"slip{i}"])))) for i in (1, 2, 3)]
    assert min(peak) > 2 * TRUE["lambda_peak"], peak  # every wheel well past the peak
    cols = {"t": TS, **{f"tau{i + 1}": tau for i, tau in enumerate(taus)}}
    cols.update({k: v for k, v in run.columns("t").items() if k != "t"})
    pulses = "; ".join(
        f"tau{i + 1}: "
        + ", ".join(
            f"{p:+g} N m at {t0:g} s (rise {tr:g}, hold {th:g}, fall {tf:g} s)"
            for p, t0, tr, th, tf in w
        )
        for i, w in enumerate(PULSES)
    )
    curve = robot.curve
    header = [
        "SYNTHETIC open-loop omni-robot run written by experiments/make_robot_data.py (do",
        "not edit). jaxslip.OmniRobot (L = 0.5 m, r = 0.1 m, M_p = 50 kg, I_p = 5 kg m^2,",
        "I_i = 2 kg m^2, wheel loads M_p g / 3; wheel_angles=False) on SmoothPiecewiseLinear",
        f"with TRUE mu_peak = {TRUE['mu_peak']}, lambda_peak = {TRUE['lambda_peak']} "
        f"(full_slip_ratio {float(curve.full_slip_ratio):g}, width {float(curve.width):g}),",
        "from rest; Rodas4 rtol 1e-8 atol 1e-10. Inputs: the wheel torques tau1..3 [N m], sums",
        "of trapezoid pulses with corners on the sample grid, used exactly as written here",
        "(jaxslip.Sampled, linear):",
        *_wrap(pulses, 84),
        f"Peak |slip| per wheel {', '.join(f'{x:.3f}' for x in peak)}. Measured V1, V2 [m/s],",
        "psidot, thetadot1..3 [rad/s] carry 1 % Gaussian noise (seed 0): sigma = 0.01",
        "max(|y|, 0.01 max|y|), given per sample in sigma_<channel>. t [s].",
    ]
    write_csv(path, header, cols)


def _wrap(text: str, width: int) -> list[str]:
    import textwrap

    return textwrap.wrap(text, width, initial_indent="  ", subsequent_indent="  ")


def main() -> None:
    DATA.mkdir(parents=True, exist_ok=True)
    robot_run(DATA / "robot_run.csv")


if __name__ == "__main__":
    main()
