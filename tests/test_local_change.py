"""A patch of low-adhesion ground, an effect in no library: located in time and fitted as a
local change of adhesion (jaxslip.identification.diagnosis.fit_local_change), on data written here
with other code than the library's (NumPy dynamics, a hard-edged patch, SciPy's Radau)."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxslip as js
from jaxslip.identification import diagnosis as dg
from jaxslip.vehicles import effects as fx

CURVE = js.SmoothPiecewiseLinear(mu_peak=0.8, lambda_peak=0.15)
PATCH = (1.2, 1.8, 0.4)  # t_on, t_off (s), adhesion factor inside
TS = np.linspace(0.0, 3.0, 121)
PARAMS = ["curve.mu_peak", "curve.lambda_peak"]


def torque(t):
    """A trapezoid to 6 N m and back, by hand (N m)."""
    return 6.0 * np.clip(np.minimum((t - 0.1) / 0.8, (2.8 - t) / 0.4), 0.0, 1.0)


def wheel():
    return js.SingleWheel(curve=CURVE, torque=js.Sampled(times=TS, values=torque(TS)))


def generate(seed=0, patch=PATCH, drag=0.0):
    """The wheel of Balakrishna & Ghosal on a patch of other ground: eq. (1)-(4) in NumPy,
    the patch a hard step in time, integrated piecewise (SciPy Radau, rtol 1e-10) so that
    no step straddles its edges; 1 % noise. ``drag``: a constant resisting torque on the
    wheel (N m) all along the run."""
    w0 = wheel()
    m, r = float(w0.mass), float(w0.radius)
    J, N, eps = float(w0.inertia), float(w0.normal_load), float(w0.slip_eps)
    t_on, t_off, k = patch
    tau_samples = torque(TS)

    def rhs(t, y, scale):
        x, v, th, w = y
        wg = v / r
        den = np.hypot(max(abs(wg), abs(w), abs(w - wg)), eps)
        lam = (w - wg) / den
        mu = float(np.asarray(CURVE(lam))) * scale
        tau = np.interp(t, TS, tau_samples)  # the same linear input the model sees
        return [v, mu * N / m, w, (tau - drag - r * mu * N) / J]

    y, ys = np.zeros(4), []
    for a, b, scale in ((0.0, t_on, 1.0), (t_on, t_off, k), (t_off, TS[-1], 1.0)):
        inside = (TS >= a) & ((TS < b) | (b == TS[-1]))
        ev = TS[inside]
        sol = solve_ivp(rhs, (a, b), y, "Radau", args=(scale,), rtol=1e-10, atol=1e-12,
                        max_step=0.01, dense_output=True)  # fmt: skip
        assert sol.success
        ys.append(sol.sol(ev).T)
        y = sol.y[:, -1]
    ys = np.concatenate(ys)
    rng = np.random.default_rng(seed)
    data, sigma = {}, {}
    for name, i in (("v", 1), ("thetadot", 3)):
        s = 0.01 * max(np.abs(ys[:, i]).max(), 1e-3)
        data[name], sigma[name] = ys[:, i] + s * rng.standard_normal(len(TS)), s
    return dg.MeasuredRun("patch", wheel(), TS, data, sigma)


@pytest.fixture(scope="module")
def run():
    return generate()


def test_a_patch_of_low_adhesion_is_located_and_fitted_as_a_local_change(run):
    # Where the baseline (right curve, no patch) disagrees: its residual windows. As the
    # fit's gap before is solved (the same program): the wheel with no effect added, the
    # fit's solver.
    cfg = js.SolverConfig("Rodas4", rtol=1e-6, atol=1e-8, adjoint="forward")  # a short run
    with js.float64_mode():
        base = js.AugmentedWheel(run.model, ())
        sol = js.simulate(base, ts=TS, t1=float(TS[-1]), config=cfg)
        res = np.stack(
            [(np.asarray(sol.state(c)) - run.data[c]) / run.sigma[c] for c in ("v", "thetadot")],
            axis=-1,
        )[None]
    win = dg.residual_windows([TS], res, ["v", "thetadot"], [{}], ["patch"])
    assert win["windows"], "the misfit is located"
    top = max(win["windows"], key=lambda w: w["excess"])
    assert top["t_start"] < PATCH[1] and top["t_end"] > PATCH[0]  # it overlaps the patch

    lc = dg.fit_local_change(run, params=PARAMS, window=(top["t_start"], top["t_end"]), config=cfg)
    print(lc.formula, lc.gap_before, lc.gap_after)
    assert lc.factor == pytest.approx(PATCH[2], rel=0.05)
    # Within two sample intervals (25 ms at 40 Hz) of the hard edges (the model's are smooth).
    assert lc.t_on == pytest.approx(PATCH[0], abs=0.05)
    assert lc.t_off == pytest.approx(PATCH[1], abs=0.05)
    assert lc.gap_before > 3.0 and lc.gap_after < 1.2 and lc.at_noise_floor
    assert all(np.isfinite(v) and v > 0 for v in lc.standard_errors.values())
    assert lc.values["curve.mu_peak"] == pytest.approx(0.8, rel=0.03)
    assert "x 0.4" in lc.formula and "run patch" in lc.formula


def test_local_change_input_is_checked(run):
    with pytest.raises(ValueError, match="window"):
        dg.fit_local_change(run, params=PARAMS, window=(2.0, 1.0))
    with pytest.raises(ValueError, match="window"):
        dg.fit_local_change(run, params=PARAMS, window=(-1.0, 1.0))
    robot_run = dg.MeasuredRun("r", js.OmniRobot(), TS, {"x": np.zeros(121)}, {"x": 1.0})
    with pytest.raises(TypeError, match="single wheel only"):
        dg.fit_local_change(robot_run, params=["curve.mu_peak"], window=(1.0, 2.0))


def test_local_adhesion_is_not_screened_and_is_refused_by_the_robot():
    ids = [fx.effect_id(c) for c in dg.candidate_effects(wheel(), ["v"])]
    assert "local_adhesion" not in ids and "rolling_resistance" in ids
    assert "local_adhesion" in [e["id"] for e in fx.list_effects()]
    with pytest.raises(ValueError, match="local_adhesion is not modelled for the robot"):
        js.AugmentedOmniRobot(js.OmniRobot(), (fx.LocalAdhesion(factor=0.5),))
    with pytest.raises(ValueError, match="factor must be > 0"):
        fx.LocalAdhesion(factor=0.0)


@pytest.mark.slow  # about 2 min: a whole diagnosis; the fast test above fits the change
def test_diagnosis_reports_a_local_effect_not_a_wrong_name(run):
    """The candidates that took the patch's place before (torque saturation, a shifted
    peak) do not reach the noise floor; the diagnosis reports the patch as a local change
    and names nothing."""
    from jaxslip.identification.diagnosis import candidate_effects

    ids = ("torque_saturation", "peak_slip_shift", "rolling_resistance")
    cands = [c for c in candidate_effects(wheel(), ["v", "thetadot"]) if fx.effect_id(c) in ids]
    d = dg.diagnose([run], params=PARAMS, candidates=cands, max_effects=1, sparse_fallback=False)
    print(d.verdict)
    assert d.status == "local_effect" and d.named_effects == [], d.verdict
    (lc,) = d.local_changes
    assert lc.factor == pytest.approx(PATCH[2], rel=0.05) and lc.at_noise_floor
    assert d.verdict.startswith("local effect") and "x 0.4" in d.verdict


def test_a_change_that_cannot_reach_the_noise_floor_ends_its_refit_early():
    # A resisting torque all along the run, no patch: a window of other adhesion cannot
    # explain it, and the refit stops once its steps gain too little to reach the floor.
    other = generate(seed=1, patch=(1.2, 1.8, 1.0), drag=0.6)
    cfg = js.SolverConfig("Rodas4", rtol=1e-6, atol=1e-8, adjoint="forward")
    lc = dg.fit_local_change(other, params=PARAMS, window=(1.0, 2.0), config=cfg, max_steps=60)
    print(lc.formula, lc.gap_before, lc.gap_after, lc.fit.num_steps)
    assert not lc.at_noise_floor and lc.gap_after > 2.0
    assert lc.gap_after <= lc.gap_before
    assert lc.fit.num_steps < 20, "stopped by the stall, not the budget"


def test_a_run_already_at_the_noise_floor_needs_no_change():
    cfg = js.SolverConfig("Rodas4", rtol=1e-6, atol=1e-8, adjoint="forward")
    plain = generate(seed=2, patch=(1.2, 1.8, 1.0))  # the right curve, no patch
    kw = dict(params=PARAMS, window=(1.0, 2.0), config=cfg, max_steps=5)
    assert dg.fit_local_change(plain, only_if_needed=True, **kw) is None
    patched = generate(seed=2)
    lc = dg.fit_local_change(patched, only_if_needed=True, **kw)
    assert lc is not None and lc.gap_before > 3.0
