"""The single wheel of Balakrishna & Ghosal, eq. (1)-(4) and (23), against an independent
SciPy integration, the ideal-rolling limit, conservation laws and finite differences.

Scenario (Sec. VI; the paper gives M_w = 2 kg, r = 0.3 m and mu_peak 0.10 / 0.30 / 0.80, not
the torque): a trapezoidal axle torque of 1.5 N m, rising from t = 0.5 s over 1 s, held for
2 s, falling over 1 s; J_w = M_w r^2 / 2 and N = M_w g (jaxslip's documented defaults).
With mu_peak = 0.1 the wheel spins up, with 0.8 it nearly rolls.
"""

import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from jaxslip import (
    IdealRollingWheel,
    PiecewiseLinear,
    SingleWheel,
    SmoothPiecewiseLinear,
    SolverConfig,
    Trapezoid,
    simulate,
)
from jaxslip.vehicles import STANDARD_GRAVITY

M, R = 2.0, 0.3
J = 0.5 * M * R**2
N = M * STANDARD_GRAVITY
EPS = 0.01  # slip regularisation, rad/s (jaxslip's default)
T_END = 6.0
TS = np.linspace(0.0, T_END, 601)
TIGHT = SolverConfig(rtol=1e-9, atol=1e-11)
TORQUE = dict(peak=1.5, t_start=0.5, t_rise=1.0, t_hold=2.0, t_fall=1.0)


def torque_ref(t: float) -> float:
    """The trapezoid, written out (N m)."""
    if t < 0.5:
        return 0.0
    if t < 1.5:
        return 1.5 * (t - 0.5)
    if t < 3.5:
        return 1.5
    if t < 4.5:
        return 1.5 * (4.5 - t)
    return 0.0


def impulse_ref(t: float) -> float:
    """Integral of the trapezoid from 0 to t (N m s)."""
    if t < 0.5:
        return 0.0
    if t < 1.5:
        return 0.75 * (t - 0.5) ** 2
    if t < 3.5:
        return 0.75 + 1.5 * (t - 1.5)
    if t < 4.5:
        return 3.75 + 1.5 * (t - 3.5) - 0.75 * (t - 3.5) ** 2
    return 4.5


def mu_eq23(lam: float, mu_peak: float) -> float:
    """Eq. (23) as printed; held at +-0.66 mu_peak beyond |lambda| = 1, which only the
    Newton iterates of the reference solver visit (accepted states stay within [-1, 1])."""
    if -0.15 < lam < 0.15:
        return (lam - 0.15) * mu_peak / 0.15 + mu_peak
    if 0.15 <= lam <= 1.0:
        return -(lam - 0.15) * 0.34 * mu_peak / 0.85 + mu_peak
    if -1.0 <= lam <= -0.15:
        return -(lam + 0.15) * 0.34 * mu_peak / 0.85 - mu_peak
    return np.sign(lam) * 0.66 * mu_peak


def rhs_ref(t, y, mu_peak, torque_scale):
    """Eq. (1)-(4) for forward motion: lambda = (thetadot - w*) / max(w*, thetadot), with the
    max regularised as sqrt(max^2 + eps^2) (the model's stated regularisation)."""
    _, v, _, thetadot = y
    w_star = v / R
    lam = (thetadot - w_star) / np.hypot(max(w_star, thetadot), EPS)  # eq. (1)
    F = mu_eq23(lam, mu_peak) * N  # eq. (4), (23)
    tau = torque_scale * torque_ref(t)
    return [v, F / M, thetadot, (tau - F * R) / J]  # eq. (2)-(3)


def reference(mu_peak, y0=(0.0, 0.0, 0.0, 0.0), torque_scale=1.0):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # Radau's step-size heuristic at 0/0
        sol = solve_ivp(
            rhs_ref,
            (0.0, T_END),
            list(y0),
            method="Radau",
            t_eval=TS,
            rtol=1e-10,
            atol=1e-12,
            args=(mu_peak, torque_scale),
        )
    assert sol.success, sol.message
    return sol.y.T


def wheel(mu_peak, peak_torque=1.5, curve=None):
    curve = PiecewiseLinear(mu_peak=mu_peak) if curve is None else curve
    return SingleWheel(curve=curve, torque=Trapezoid(**{**TORQUE, "peak": peak_torque}))


@pytest.mark.parametrize("mu_peak", [0.1, 0.3, 0.8])
def test_matches_independent_radau_solution(mu_peak):
    ref = reference(mu_peak)
    # The reference's forward-only slip is eq. (1) only if the motion stays forward.
    assert ref[:, 1].min() > -1e-9 and ref[:, 3].min() > -1e-9
    sol = simulate(wheel(mu_peak), t1=T_END, ts=TS, config=TIGHT)
    assert sol.failures() == []
    ys = np.asarray(sol.ys)
    scale = np.maximum(np.abs(ref), 1e-2)
    assert np.max(np.abs(ys - ref) / scale) < 1e-5
    np.testing.assert_allclose(sol.ts, TS)


def test_paper_trend_and_angular_momentum_about_contact():
    """Lower adhesion: more slip (Fig. 4). Whatever mu, d/dt (J thetadot + M r v) = tau, so at
    the end it equals the torque impulse 1.5 N m * (0.5 + 2 + 0.5) s = 4.5 N m s."""
    peaks = []
    for mu_peak in (0.1, 0.3, 0.8):
        m = wheel(mu_peak)
        sol = simulate(m, t1=T_END, ts=TS, config=TIGHT)
        lam = np.asarray(m.evaluate_outputs(sol.ts, sol.ys)["slip"])
        peaks.append(np.abs(lam).max())
        ys = np.asarray(sol.ys)
        impulse = np.array([impulse_ref(t) for t in TS])
        np.testing.assert_allclose(J * ys[:, 3] + M * R * ys[:, 1], impulse, rtol=1e-7, atol=1e-9)
        assert J * ys[-1, 3] + M * R * ys[-1, 1] == pytest.approx(4.5, rel=1e-8)
    assert peaks[0] > peaks[1] > peaks[2]
    assert peaks[0] > 0.5  # the mu = 0.1 wheel spins well past the peak of eq. (23)


def test_ideal_rolling_limit():
    """Steeper adhesion (larger mu_peak at the same lambda_peak): the slip falls ~ 1/mu_peak
    and the trajectory approaches the slip-free model."""
    ideal = np.asarray(
        simulate(IdealRollingWheel(torque=Trapezoid(**TORQUE)), t1=T_END, ts=TS, config=TIGHT).ys
    )
    # Closed form of the ideal model at the end: thetadot = impulse / (J + M r^2).
    assert ideal[-1, 3] == pytest.approx(4.5 / (J + M * R**2), rel=1e-9)
    assert ideal[-1, 1] == pytest.approx(R * ideal[-1, 3], rel=1e-9)
    peak_slip, dev = [], []
    for mu_peak in (1.0, 10.0, 100.0):
        m = wheel(mu_peak)
        sol = simulate(m, t1=T_END, ts=TS, config=TIGHT)
        assert sol.failures() == []
        lam = np.asarray(m.evaluate_outputs(sol.ts, sol.ys)["slip"])
        peak_slip.append(np.abs(lam).max())
        dev.append(np.abs(np.asarray(sol.ys) - ideal).max(axis=0))
    peak_slip, dev = np.array(peak_slip), np.array(dev)
    # Below the peak of eq. (23) the slip is F / (N a), a = mu_peak / 0.15: ~ 1 / mu_peak.
    np.testing.assert_allclose(peak_slip[:-1] / peak_slip[1:], 10.0, rtol=0.05)
    assert peak_slip[-1] < 1e-3
    assert np.all(dev[:-1] > 5 * dev[1:])  # every state converges, roughly linearly
    assert dev[-1].max() < 1e-2


def test_energy_never_increases_without_torque():
    """Start spinning on the spot (v = 0, thetadot = 10 rad/s), no torque: friction converts
    and dissipates energy until rolling, conserving angular momentum about the contact."""
    m = wheel(0.3, peak_torque=0.0)
    y0 = jnp.array([0.0, 0.0, 0.0, 10.0])
    sol = simulate(m, y0, t1=T_END, ts=TS, config=TIGHT)
    ys = np.asarray(sol.ys)
    ke = 0.5 * M * ys[:, 1] ** 2 + 0.5 * J * ys[:, 3] ** 2
    assert np.all(np.diff(ke) <= 1e-12)
    assert ke[0] == pytest.approx(4.5)
    np.testing.assert_allclose(J * ys[:, 3] + M * R * ys[:, 1], J * 10.0, rtol=1e-9)
    # Ends rolling at thetadot = J * 10 / (J + M r^2), with kinetic energy 1.5 J.
    assert ys[-1, 3] == pytest.approx(10.0 * J / (J + M * R**2), rel=1e-7)
    assert ys[-1, 1] == pytest.approx(R * ys[-1, 3], rel=1e-7)
    assert ke[-1] == pytest.approx(1.5, rel=1e-7)
    # Against the independent reference as well.
    ref = reference(0.3, y0=(0.0, 0.0, 0.0, 10.0), torque_scale=0.0)
    np.testing.assert_allclose(ys, ref, rtol=1e-5, atol=1e-7)


# A Rosenbrock solver: its derivative is that of a fixed sequence of linear solves. Through
# Kvaerno5's Newton iterations the derivative follows the iteration counts, which the
# rounding alone changes: dv/dmu_peak at 0.1 is 19.658 with LLVM at -O0 and 19.668 at -O2
# (central differences 19.668); through Rodas5, 19.66801 and 19.66824.
GRAD_CFG = SolverConfig("Rodas5", rtol=1e-10, atol=1e-12)


def smooth_wheel(mu_peak):
    return wheel(None, curve=SmoothPiecewiseLinear(mu_peak=mu_peak, width=0.03))


@eqx.filter_jit
@eqx.filter_value_and_grad
def final_speed_and_grad(model_and_y0):
    """v(3 s) (during the torque plateau) and its gradient w.r.t. every model leaf and the
    initial state."""
    model, y0 = model_and_y0
    sol = simulate(model, y0, t1=3.0, ts=jnp.array([3.0]), config=GRAD_CFG)
    return sol.ys[-1, 1]


@pytest.mark.parametrize("mu_peak", [0.1, 0.3])
def test_gradient_wrt_mu_peak_matches_finite_differences(mu_peak):
    y0 = jnp.zeros(4)
    _, (grads, _) = final_speed_and_grad((smooth_wheel(mu_peak), y0))
    g = float(grads.curve.mu_peak)
    h = 1e-5
    vp, _ = final_speed_and_grad((smooth_wheel(mu_peak + h), y0))
    vm, _ = final_speed_and_grad((smooth_wheel(mu_peak - h), y0))
    fd = (float(vp) - float(vm)) / (2 * h)
    assert g == pytest.approx(fd, rel=1e-4)
    assert abs(g) > 1e-2  # not trivially zero


def test_gradients_finite_from_standstill():
    """All-zero state and zero torque for the first 0.5 s: the slip's 0/0 is regularised, so
    the gradients w.r.t. every parameter and the initial state are finite."""
    y0 = jnp.zeros(4)
    m = smooth_wheel(0.3)
    v, (grads, gy0) = final_speed_and_grad((m, y0))
    leaves = jax.tree.leaves(eqx.filter(grads, eqx.is_array))
    assert len(leaves) >= 10 and all(np.all(np.isfinite(np.asarray(x))) for x in leaves)
    assert np.isfinite(float(v))
    assert np.all(np.isfinite(np.asarray(gy0)))
    # A faster initial spin transmits more speed: d v(3) / d thetadot(0) > 0.
    assert float(gy0[3]) > 0.0


def test_outputs_and_validation():
    m = wheel(0.8)
    out = m.outputs(1.0, jnp.array([0.0, 1.5, 0.0, 6.0]))
    lam = (6.0 - 5.0) / np.hypot(6.0, EPS)
    assert float(out["slip"]) == pytest.approx(lam)
    assert float(out["mu"]) == pytest.approx(mu_eq23(lam, 0.8))
    assert float(out["traction_force"]) == pytest.approx(mu_eq23(lam, 0.8) * N)
    assert float(out["torque"]) == pytest.approx(0.75)
    assert set(m.output_units()) == set(out)
    np.testing.assert_allclose(m.breakpoints(), [0.5, 1.5, 3.5, 4.5])
    assert float(m.inertia) == pytest.approx(0.09) and float(m.normal_load) == pytest.approx(N)
    for field in ("mass", "radius", "inertia", "slip_eps"):
        with pytest.raises(ValueError, match=rf"SingleWheel\.{field}"):
            SingleWheel(**{field: -1.0})


def test_wheel_run_metrics_against_the_trajectories():
    # Fig. 4's figures of two members, each recomputed here from the saved trajectories
    # (a different route: the reference solver's slip, not the model's outputs).
    from jaxslip import simulate_batch, stack_models
    from jaxslip.simulation.metrics import WHEEL_METRIC_DEFINITIONS, wheel_run_metrics

    models = [wheel(0.1), wheel(0.8)]
    sol = simulate_batch(stack_models(models), np.zeros((2, 4)), t0=0.0, t1=T_END,
                         n_save=601, config=TIGHT)  # fmt: skip
    got = wheel_run_metrics(sol, stack_models(models))
    assert [set(g) for g in got] == [set(WHEEL_METRIC_DEFINITIONS)] * 2
    ys = np.asarray(sol.ys)
    for k, mu_peak in enumerate((0.1, 0.8)):
        x, v, _, w = ys[k].T
        d = np.maximum(np.abs(w), np.abs(v / R))
        slip = (w - v / R) / np.sqrt(d**2 + EPS**2)  # eq. (1), regularised
        assert got[k]["final_x_m"] == pytest.approx(x[-1])
        assert got[k]["final_v_over_r_thetadot"] == pytest.approx(v[-1] / R / w[-1])
        assert got[k]["max_deviation_from_rolling_rad_s"] == pytest.approx(
            np.max(np.abs(w - v / R))
        )
        assert got[k]["peak_abs_slip"] == pytest.approx(np.max(np.abs(slip)), rel=1e-2)
        assert got[k]["curve_peak_mu"] == pytest.approx(mu_peak, rel=1e-6)
    # the low-adhesion wheel spins beyond the curve's peak longer than the high one
    assert got[0]["time_beyond_peak_s"] > got[1]["time_beyond_peak_s"]
    failed = simulate_batch(stack_models(models), np.zeros((2, 4)), t0=0.0, t1=T_END,
                            n_save=11, config=SolverConfig(max_steps=4))  # fmt: skip
    assert (
        wheel_run_metrics(failed, stack_models(models))
        == [dict.fromkeys(WHEEL_METRIC_DEFINITIONS)] * 2
    )
