"""fit_dynamics: parameter recovery through the ODE (single and multiple shooting)."""

import dataclasses
import functools
import json

import numpy as np
import pytest

import jaxslip as js
from jaxslip.identification import dynamics as identify
from jaxslip.identification.dynamics import fit_dynamics
from jaxslip.vehicles import OmniRobot, SingleWheel

# Forward-mode adjoint: two parameters and many residuals, so the Jacobian is cheapest
# column by column (jac="fwd"); Rodas4 at rtol 1e-8 for accurate sensitivities.
CFG = js.SolverConfig(solver="Rodas4", rtol=1e-8, atol=1e-10, adjoint="forward")
TORQUE = js.Trapezoid(peak=9.0, t_start=0.1, t_rise=1.0, t_hold=0.2, t_fall=0.5)
TRUE = {"mu_peak": 0.8, "lambda_peak": 0.15}
PARAMS = ["curve.mu_peak", "curve.lambda_peak"]
SLOW = pytest.mark.slow


def wheel(mu_peak, lambda_peak):
    return SingleWheel(
        curve=js.SmoothPiecewiseLinear(mu_peak=mu_peak, lambda_peak=lambda_peak), torque=TORQUE
    )


def _measure(sol, channels, rng):
    """The channels of a run with 1% Gaussian noise: per sample 1% of the value, floored at
    1% of the channel's maximum (so that samples near zero are not measured exactly).
    Returns ``(data, sigma)``."""
    data, sigma = {}, {}
    for c in channels:
        y = np.asarray(sol.state(c))
        s = 0.01 * np.maximum(np.abs(y), 0.01 * np.abs(y).max())
        data[c] = y + s * rng.standard_normal(y.shape)
        sigma[c] = s
    return data, sigma


def _wheel_run(ts, seed=0):
    sol = js.simulate(wheel(**TRUE), ts=ts, t1=ts[-1], config=CFG)
    assert sol.failures() == []
    slip = np.asarray(wheel(**TRUE).evaluate_outputs(sol.ts, sol.ys)["slip"])
    assert slip.max() > 2 * TRUE["lambda_peak"]
    return _measure(sol, ("v", "thetadot"), np.random.default_rng(seed))


@pytest.fixture(scope="module")
def wheel_data():
    """A run whose slip passes the peak (to ~0.4), 1% Gaussian noise on v and thetadot."""
    ts = np.linspace(0.0, 2.5, 401)
    return (ts, *_wheel_run(ts))


def _check(fit, true, prefix="curve."):
    """Success, every parameter in ``true`` within 2% with a finite standard error, and the
    cost lowered from the start."""
    assert fit.success, fit.status
    for name, value in true.items():
        got = fit.values[prefix + name]
        assert np.all(np.abs(got / value - 1) < 0.02), (name, got, fit.summary())
        assert np.all(np.isfinite(fit.standard_errors[prefix + name])), fit.summary()
    assert fit.cost < fit.initial_cost


@pytest.mark.parametrize("method", ["single", pytest.param("multiple", marks=pytest.mark.slow)])
def test_single_wheel_recovers_traction(wheel_data, method):
    ts, data, sigma = wheel_data
    start = wheel(1.5 * TRUE["mu_peak"], 1.5 * TRUE["lambda_peak"])  # 50% off
    fit = fit_dynamics(
        start, ts, data, params=PARAMS, sigma=sigma, method=method, n_segments=8, config=CFG
    )
    print(fit.summary())
    _check(fit, TRUE)
    if method == "single":
        # The step budget is traced: a fit with another budget reuses the compiled program
        # and stops after that many steps.
        n = identify.TRACE_COUNTS["lm"]
        short = fit_dynamics(
            start, ts, data, params=PARAMS, sigma=sigma, config=CFG, max_steps=1
        )  # fmt: skip
        assert identify.TRACE_COUNTS["lm"] == n
        assert short.num_steps == 1 and not short.success, short.status
        # Watching a fit: a line per step (a host callback, so its own program), the same fit.
        said = []
        watched = fit_dynamics(
            start, ts, data, params=PARAMS, sigma=sigma, config=CFG, max_steps=3,
            progress=said.append,
        )  # fmt: skip
        assert len(said) == watched.num_steps == 3
        assert said[0].startswith("Levenberg-Marquardt step 1/3: cost ")
        costs = [float(m.split("cost ")[1].split(",")[0]) for m in said]
        # the first step evaluates the start; the last reports the fit's cost
        assert costs[0] == pytest.approx(watched.initial_cost, rel=1e-5)
        assert costs[-1] == pytest.approx(watched.cost, rel=1e-5)
    if method == "single":
        # The fit as a dataset (a notebook's view of it, and the CLI's trajectories.zarr).
        y0 = np.asarray(start.default_initial_state())
        ds = identify.fits_dataset([start], [fit], ts, data, [y0], config=CFG)
        assert ds["data_v"].attrs["units"] == "m/s" and ds["v"].dims == ("member", "time")
        assert ds["slip"].attrs["units"] == start.trajectory_units()["slip"]
        assert float(ds["value_curve_mu_peak"][0]) == pytest.approx(
            float(fit.values["curve.mu_peak"])
        )
        assert ds["value_curve_mu_peak"].attrs["path"] == "curve.mu_peak"
        assert int(ds["status"][0]) == 0
        np.testing.assert_allclose(
            ds["v"].values[0], identify.fitted_runs(start, fit, ts, y0, config=CFG)["fit"]["v"]
        )
        # a fit that raised: NaN trajectories, status 1, the others kept
        two = identify.fits_dataset([start, start], [fit, None], ts, data, [y0, y0], config=CFG)
        assert list(two["status"].values) == [0, 1]
        assert np.isnan(two["v"].values[1]).all() and np.isfinite(two["start_v"].values[1]).all()
        # the input samples, named after the data column they came from (no solve: runs given)
        runs = [identify.fitted_runs(start, fit, ts, y0, config=CFG)]
        tq = np.asarray(TORQUE(ts))
        ds = identify.fits_dataset([start], [fit], ts, data, [y0], inputs={"torque": tq},
                                   input_columns={"torque": "tau"}, runs=runs)  # fmt: skip
        assert ds["input_torque"].attrs["long_name"] == "input torque (data column tau)"
        np.testing.assert_array_equal(ds["input_torque"].values, tq)
        ds = identify.fits_dataset([start], [fit], ts, data, [y0], inputs={"torque": tq}, runs=runs)
        assert ds["input_torque"].attrs["long_name"] == "input torque"
        # the key figures, one row per fit (a fit that raised: every name so far, None)
        rows, defs = identify.metric_table([None, fit], list(data))
        assert list(rows[0]) == [*identify.METRICS, "rmse_v", "rmse_thetadot"]
        assert set(rows[0].values()) == {None}
        m = rows[1]
        assert m["cost"] == fit.cost and m["num_steps"] == float(fit.num_steps)
        assert m["rmse_v"] == fit.rmse["v"] and m["continuity_defect"] == 0.0
        assert m["curve.lambda_peak"] == fit.values["curve.lambda_peak"]
        assert m["curve.mu_peak_se"] == fit.standard_errors["curve.mu_peak"] > 0
        assert list(defs)[-4:] == ["curve.mu_peak", "curve.mu_peak_se", "curve.lambda_peak",
                                   "curve.lambda_peak_se"]  # fmt: skip
        assert defs["rmse_thetadot"].startswith("rms of fitted run - data for channel thetadot")
    if method == "multiple":
        assert fit.n_segments == 8 and fit.continuity_defect < 1e-2
    record = fit.to_dict(start=start)  # plain JSON, NaN/inf as null
    json.loads(json.dumps(record, allow_nan=False))
    assert record["values"]["curve.mu_peak"] == pytest.approx(float(fit.values["curve.mu_peak"]))
    assert record["start"]["curve.mu_peak"] == pytest.approx(1.5 * TRUE["mu_peak"])
    rho = record["correlation"]["curve.mu_peak"]["curve.lambda_peak"]
    assert rho == pytest.approx(float(fit.correlation[0, 1]))
    assert record["status"] == fit.status and record["num_samples"] == fit.num_samples


def test_param_problems_locate_what_is_wrong_before_a_fit():
    m = wheel(0.8, 0.15)
    assert identify.param_problems(m, ["curve.mu_peak"], {"curve.mu_peak": (0.1, 2.0)}) == []
    probs = identify.param_problems(
        m, ["curve.mu_peak", "curve.nu", "torque.peak"], {"mass": (0.0, 1.0),
        "curve.mu_peak": (0.9, None)}, inputs=["torque"],
    )  # fmt: skip
    keys = [p[0] for p in probs]
    assert keys == [("params", 1), ("params", 2), ("bounds", "mass"), ("bounds", "curve.mu_peak")]
    assert probs[0][1].startswith("unknown parameter path 'curve.nu' of SingleWheel; allowed: ")
    assert "curve.lambda_peak" in probs[0][1] and "torque.peak" not in probs[0][1]
    assert probs[1][1] == "'torque.peak' is an input from the data (data.inputs)"
    assert probs[2][1] == "'mass' is not fitted; fitted: curve.mu_peak, curve.nu, torque.peak"
    assert probs[3][1] == ("the start value curve.mu_peak = 0.8 must lie strictly inside the "
                           "bounds [0.9, None]")  # fmt: skip


@pytest.mark.slow
def test_reverse_mode_matches_forward_mode():
    """The reverse-mode path: ``adjoint="recursive_checkpoint"`` (diffrax's checkpointed
    adjoint, a ``custom_vjp``), so Levenberg-Marquardt runs with ``jac="bwd"`` and
    ``jax.jacrev`` through the solve. It gives the forward-mode fit (values, standard
    errors, Jacobian) to 1e-6 relative, and the reported Jacobian matches central
    differences of simulated runs.

    Reverse mode costs one backward pass per residual per step, so the run has only 21
    samples; with so few, ``lambda_peak`` is known to a few percent only (its standard
    error is ~3%), so recovery is checked against the standard errors, not against 2%."""
    ts = np.linspace(0.0, 2.5, 21)
    data, sigma = _wheel_run(ts)
    start = wheel(1.5 * TRUE["mu_peak"], 1.5 * TRUE["lambda_peak"])
    fits = {
        adjoint: fit_dynamics(
            start,
            ts,
            data,
            params=PARAMS,
            sigma=sigma,
            config=dataclasses.replace(CFG, adjoint=adjoint),
        )
        for adjoint in ("recursive_checkpoint", "forward")
    }
    bwd, fwd = fits["recursive_checkpoint"], fits["forward"]
    print(bwd.summary())
    for fit in (bwd, fwd):
        assert fit.success, fit.status
        assert fit.cost < fit.initial_cost
    for p in PARAMS:
        np.testing.assert_allclose(bwd.values[p], fwd.values[p], rtol=1e-6)
        np.testing.assert_allclose(bwd.standard_errors[p], fwd.standard_errors[p], rtol=1e-6)
        name = p.split(".")[-1]
        assert abs(bwd.values[p] - TRUE[name]) < 4 * bwd.standard_errors[p], bwd.summary()
    scale = np.abs(fwd.jacobian).max()
    assert np.abs(bwd.jacobian - fwd.jacobian).max() < 1e-6 * scale

    # d(normalised residual)/d(parameter) by central differences of the fitted model: rows
    # are (sample, channel) in the order of `data`.
    theta = np.array([bwd.values[p] for p in PARAMS])
    fd = np.empty_like(bwd.jacobian)
    for k in range(len(PARAMS)):
        h = 1e-4 * theta[k]
        runs = []
        for sign in (1.0, -1.0):
            t = theta.copy()
            t[k] += sign * h
            sol = js.simulate(wheel(*t), ts=ts, t1=ts[-1], config=CFG)
            runs.append(np.stack([np.asarray(sol.state(c)) / sigma[c] for c in data], axis=1))
        fd[:, k] = ((runs[0] - runs[1]) / (2 * h)).reshape(-1)
    assert np.abs(bwd.jacobian - fd).max() < 1e-4 * scale


# --------------------------------------------------------------------------------------
# The three-wheel robot
# --------------------------------------------------------------------------------------

ROBOT_TRUE = {"mu_peak": 0.5, "lambda_peak": 0.15}
ROBOT_TS = np.linspace(0.0, 2.5, 101)
# Open loop: staggered torque pulses (N m) on the three wheels. The paper's wheels are
# heavy (2 kg m^2 at r = 0.1 m, an equivalent 200 kg each against the 50 kg body), so a
# wheel only spins up past the peak when its torque is well above r mu_peak N ~ 8 N m.
ROBOT_TORQUES = (
    js.Trapezoid(peak=100.0, t_start=0.1, t_rise=0.4, t_hold=0.3, t_fall=0.3),
    js.Trapezoid(peak=-80.0, t_start=0.2, t_rise=0.4, t_hold=0.3, t_fall=0.3),
    js.Trapezoid(peak=60.0, t_start=0.3, t_rise=0.4, t_hold=0.3, t_fall=0.3),
)
ROBOT_CHANNELS = ("V1", "V2", "psidot", "thetadot1", "thetadot2", "thetadot3")
ROBOT_PARAMS = ["curve.mu_peak", "curve.lambda_peak"]
CURVES = {"smooth": js.SmoothPiecewiseLinear, "piecewise": js.PiecewiseLinear}


def robot(mu_peak, lambda_peak, curve="smooth", **fields):
    """The paper's robot without the wheel angles (they feed back into nothing)."""
    return OmniRobot(
        curve=CURVES[curve](mu_peak=mu_peak, lambda_peak=lambda_peak),
        torques=ROBOT_TORQUES,
        wheel_angles=False,
        **fields,
    )


@functools.cache
def robot_run(curve="smooth", loads=None):
    """The true robot's run with 1% noise on the body velocity and the wheel rates (what
    an IMU / odometry and the wheel encoders give), ``(data, sigma)``. ``loads``: a tuple of
    wheel loads (N) for the truth, default the equal split."""
    true = robot(**ROBOT_TRUE, curve=curve, wheel_loads=None if loads is None else np.array(loads))
    sol = js.simulate(true, ts=ROBOT_TS, t1=ROBOT_TS[-1], config=CFG)
    assert sol.failures() == []
    out = true.evaluate_outputs(sol.ts, sol.ys)
    slips = np.abs(np.stack([np.asarray(out[f"slip{i}"]) for i in (1, 2, 3)], axis=1))
    # The design: wheels 1 and 2 spin well past the peak (to ~0.6 and ~0.45, for ~80% and
    # ~30% of the samples), wheel 3 stays on the rising branch.
    lp = ROBOT_TRUE["lambda_peak"]
    assert slips[:, 0].max() > 3 * lp and slips[:, 1].max() > 2.5 * lp
    assert (slips[:, :2] > 2 * lp).mean(axis=0).min() > 0.15
    return _measure(sol, ROBOT_CHANNELS, np.random.default_rng(1))


def _check_noise_floor(fit):
    """At the global minimum the normalised residuals are the unit noise: the cost is
    ~dof/2 (chi-squared; 0.6 dof is ~3 standard deviations above)."""
    assert fit.cost < 0.6 * fit.dof, fit.summary()


@pytest.mark.parametrize(
    "curve, start, method",
    [
        # 41 s; the wheel's fit through the dynamics stays in the default suite
        pytest.param("smooth", (1.5, 1.5), "single", id="smooth-plus50", marks=SLOW),
        pytest.param("smooth", (0.5, 0.5), "single", id="smooth-minus50", marks=SLOW),
        pytest.param("smooth", (1.5, 0.5), "single", id="smooth-mixed1", marks=SLOW),
        pytest.param("smooth", (0.5, 1.5), "single", id="smooth-mixed2", marks=SLOW),
        pytest.param("piecewise", (1.5, 1.5), "single", id="kinked-plus50", marks=SLOW),
        pytest.param("piecewise", (0.5, 0.5), "single", id="kinked-minus50", marks=SLOW),
        pytest.param("smooth", (1.5, 1.5), "multiple", id="smooth-multiple", marks=SLOW),
    ],
)
def test_robot_recovers_traction(curve, start, method):
    """mu_peak and lambda_peak of the open-loop robot from a start 50% off.

    Why open loop, and why these torques. An earlier attempt fitted the closed loop on a
    circle run with wheel spin from +50% and stopped at a wrong minimum (mu_peak 0.31 for
    0.2). Reproduced with model-based control on Table I's 2 m circle from rest (mu_peak 0.2,
    Kp 1, Kv 2, 5 s, the same channels and noise), single shooting stops at mu_peak 0.61,
    lambda_peak 0.11 with a cost of 4.3e5 (the noise floor is ~300) and infinite standard
    errors. That run passes the peak only in the start transient (one wheel, 6 of 101
    samples). Its cost over (mu_peak, lambda_peak) is a plateau (~4.3e5) for every model
    whose wheels do not saturate (mu_peak above ~0.25): the controller compensates, the
    slips stay on the rising branch, and the run depends only on the rising slope
    ``mu_peak / lambda_peak`` (hence the rank-1 Jacobian and the infinite standard errors).
    Below the true mu_peak the model saturates and spins out (costs 1e7-1e10). The true
    minimum is a narrow valley between the plateau and that cliff, and from +50%
    Levenberg-Marquardt goes down onto the plateau. Multiple shooting (4 segments) does not
    rescue it either (it ends at mu_peak 0.87, lambda_peak 0.03 after 100 steps): the data
    hold too little of the falling branch, a flaw of the experiment, not of the method.

    Here the torques are given, so nothing compensates a wrong traction curve, and they are
    large enough that two wheels spin well past the peak for a good part of the run, while
    wheel 3 and the starts of the pulses sample the rising branch: the falling branch
    fixes mu_peak and the rising slope then fixes lambda_peak. Single shooting then converges
    from +-50% in both parameters and from the mixed starts, to the noise floor, with the
    C1 curve and with the kinked eq. (23) (its kink at the peak makes the cost only C0 in
    lambda_peak, which Levenberg-Marquardt tolerates here). Multiple shooting converges too;
    its standard errors are ~3x wider because the soft continuity (weight 100 on states
    scaled by their RMS, i.e. ~1% of the state) is of the order of the noise, so the segment
    states absorb part of the information.
    """
    ts = ROBOT_TS
    data, sigma = robot_run(curve)
    mu0, lp0 = (f * v for f, v in zip(start, ROBOT_TRUE.values(), strict=True))
    fit = fit_dynamics(
        robot(mu0, lp0, curve),
        ts,
        data,
        params=ROBOT_PARAMS,
        sigma=sigma,
        method=method,
        n_segments=4,
        config=CFG,
    )
    print(fit.summary())
    _check(fit, ROBOT_TRUE)
    _check_noise_floor(fit)
    if method == "multiple":
        assert fit.n_segments == 4 and fit.continuity_defect < 1e-2


@pytest.mark.slow
def test_robot_recovers_inertias():
    """Traction and the body and wheel inertias (kg m^2) together, all four 50% off: the
    wheel equation ``I_i thetaddot = tau - r F`` with known torques fixes the forces'
    scale, the body equation then ``I_p`` (the run turns the body at up to ~1.4 rad/s)."""
    data, sigma = robot_run()
    true = {"inertia": 5.0, "wheel_inertia": 2.0}
    start = robot(*(1.5 * v for v in ROBOT_TRUE.values()), inertia=7.5, wheel_inertia=3.0)
    params = [*ROBOT_PARAMS, "inertia", "wheel_inertia"]
    fit = fit_dynamics(start, ROBOT_TS, data, params=params, sigma=sigma, config=CFG)
    print(fit.summary())
    _check(fit, ROBOT_TRUE)
    _check(fit, true, prefix="")
    _check_noise_floor(fit)


@pytest.mark.slow
def test_robot_recovers_wheel_loads():
    """Unequal wheel loads (N, e.g. an offset centre of mass) with lambda_peak 50% off,
    from the equal split. mu_peak is known here: the traction force is
    ``mu_peak * g(lambda; lambda_peak) * N_i``, so only the products ``mu_peak N_i`` are
    identifiable, and fitting mu_peak too leaves an exact null direction (scale mu_peak by
    k and the loads by 1/k): the Fisher information is singular and the standard errors
    are infinite, which the second fit shows."""
    loads = (190.0, 160.0, 140.33)
    data, sigma = robot_run(loads=loads)
    start = robot(ROBOT_TRUE["mu_peak"], 1.5 * ROBOT_TRUE["lambda_peak"])  # equal loads
    fit = fit_dynamics(
        start,
        ROBOT_TS,
        data,
        params=["curve.lambda_peak", "wheel_loads"],
        sigma=sigma,
        config=CFG,
    )
    print(fit.summary())
    _check(fit, {"lambda_peak": ROBOT_TRUE["lambda_peak"]})
    _check(fit, {"wheel_loads": np.array(loads)}, prefix="")
    _check_noise_floor(fit)

    both = fit_dynamics(
        start,
        ROBOT_TS,
        data,
        params=[*ROBOT_PARAMS, "wheel_loads"],
        sigma=sigma,
        config=CFG,
    )
    print(both.summary())
    assert both.condition_number > 1e12
    assert not np.isfinite(both.standard_errors["curve.mu_peak"])
    products = both.values["curve.mu_peak"] * both.values["wheel_loads"]
    np.testing.assert_allclose(products, ROBOT_TRUE["mu_peak"] * np.array(loads), rtol=0.02)


@SLOW  # 20 s (its step budget is a new program); bad fit input by default: test_errors
def test_failed_start_raises():
    """A start whose solve fails (here: the step budget runs out) has constant residuals and
    a zero Jacobian, so Levenberg-Marquardt cannot move; it must not come back as a
    successful fit at the start."""
    ts = np.linspace(0.0, 2.5, 11)
    data = {"v": np.linspace(0.0, 1.0, 11)}
    cfg = dataclasses.replace(CFG, max_steps=10)
    with pytest.raises(ValueError, match="start model's simulation failed"):
        fit_dynamics(wheel(0.8, 0.15), ts, data, params=["curve.mu_peak"], config=cfg, max_steps=2)


def test_errors(wheel_data):
    ts, data, _ = wheel_data
    m = wheel(0.8, 0.15)
    with pytest.raises(ValueError, match="unknown parameter path"):
        fit_dynamics(m, ts, data, params=["curve.nope"])
    with pytest.raises(ValueError, match="unknown parameter path"):
        fit_dynamics(m, ts, data, params=["plant.curve.mu_peak"])
    with pytest.raises(ValueError, match="float array field"):
        fit_dynamics(m, ts, data, params=["curve"])
    with pytest.raises(ValueError, match="more than once"):
        fit_dynamics(m, ts, data, params=["inertia", "inertia"])
    with pytest.raises(ValueError, match="unknown channel"):
        fit_dynamics(m, ts, {"w": data["v"]}, params=["inertia"])
    bad = dict(data, v=np.where(np.arange(ts.size) == 3, np.nan, data["v"]))
    with pytest.raises(ValueError, match="non-finite.*index 3"):
        fit_dynamics(m, ts, bad, params=["inertia"])
    with pytest.raises(ValueError, match="strictly increasing"):
        fit_dynamics(m, ts[::-1], data, params=["inertia"])
    ts2 = ts.copy()
    ts2[5] = ts2[4]
    with pytest.raises(ValueError, match="strictly increasing"):
        fit_dynamics(m, ts2, data, params=["inertia"])
    with pytest.raises(ValueError, match="shape of ts"):
        fit_dynamics(m, ts, {"v": data["v"][:-1]}, params=["inertia"])
    with pytest.raises(ValueError, match="method"):
        fit_dynamics(m, ts, data, params=["inertia"], method="triple")
    with pytest.raises(ValueError, match="bounds given"):
        fit_dynamics(m, ts, data, params=["inertia"], bounds={"mass": (0, 1)})
    with pytest.raises(ValueError, match="outside its bounds"):
        fit_dynamics(m, ts, data, params=["inertia"], bounds={"inertia": (1.0, 2.0)})


# --------------------------------------------------------------------------------------
# Several runs, and nested sub-models in one vmapped fit


def _short_runs():
    """Two short runs of the wheel under different torques (Sampled, unequal lengths)."""
    out = []
    for k, (peak, dur) in enumerate(((9.0, 2.0), (6.0, 1.5))):
        ts = np.linspace(0.0, dur, int(dur * 40) + 1)
        tq = js.Trapezoid(peak=peak, t_start=0.1, t_rise=0.8, t_hold=0.2, t_fall=0.4)
        sig = js.Sampled(times=ts, values=np.asarray(tq(ts)), method="linear")
        true = SingleWheel(curve=js.SmoothPiecewiseLinear(**TRUE), torque=sig)
        sol = js.simulate(true, ts=ts, t1=ts[-1], config=CFG)
        data, sigma = _measure(sol, ("v", "thetadot"), np.random.default_rng(k))
        out.append((sig, ts, data, sigma))
    return out


@pytest.mark.slow
def test_several_runs_share_the_parameters():
    runs = _short_runs()
    n = max(len(ts) for _, ts, _, _ in runs)
    models = [
        SingleWheel(
            curve=js.SmoothPiecewiseLinear(mu_peak=1.0, lambda_peak=0.2), torque=sig.padded(n)
        )  # fmt: skip
        for sig, *_ in runs
    ]
    fit = fit_dynamics(models, [r[1] for r in runs], [r[2] for r in runs], params=PARAMS,
                       sigma=[r[3] for r in runs], config=CFG)  # fmt: skip
    _check(fit, TRUE)
    assert fit.residuals.shape == (2, n, 2)
    assert np.isnan(fit.residuals[1, len(runs[1][1]) :]).all()  # past the shorter run's end
    assert len(fit.models) == 2 and fit.num_samples == 2 * sum(len(r[1]) for r in runs)
    # One run alone is fitted less precisely than both together.
    one = fit_dynamics(models[0], runs[0][1], runs[0][2], params=PARAMS, sigma=runs[0][3],
                       config=CFG)  # fmt: skip
    assert fit.standard_errors["curve.mu_peak"] < one.standard_errors["curve.mu_peak"]
    with pytest.raises(ValueError, match="one structure"):
        fit_dynamics([models[0], wheel(1.0, 0.2)], [r[1] for r in runs],
                     [r[2] for r in runs], params=PARAMS, config=CFG)  # fmt: skip
    with pytest.raises(ValueError, match="list of 2"):
        fit_dynamics(models, runs[0][1], [r[2] for r in runs], params=PARAMS, config=CFG)


@SLOW  # 74 s (three fit programs); fit_nested runs by default under the screening test of
# test_diagnose, and fits that compile once under test_fit_fanout's multistart test
def test_fit_nested_matches_separate_fits_and_compiles_once():
    from jaxslip.identification import dynamics as identify

    sig, ts, data, sigma = _short_runs()[0]
    start = SingleWheel(curve=js.SmoothPiecewiseLinear(mu_peak=1.0, lambda_peak=0.2), torque=sig)
    fits = identify.fit_nested(start, ts, data, params=PARAMS, sigma=sigma, config=CFG,
                               subsets=[PARAMS, ["curve.mu_peak"]],
                               values=[{}, {"curve.lambda_peak": 0.15}])  # fmt: skip
    full = fit_dynamics(start, ts, data, params=PARAMS, sigma=sigma, config=CFG)
    for p in PARAMS:
        assert fits[0].values[p] == pytest.approx(full.values[p], rel=1e-6)
        assert fits[0].standard_errors[p] == pytest.approx(full.standard_errors[p], rel=1e-4)
    held = eqx_replace_lambda(start, 0.15)
    one = fit_dynamics(held, ts, data, params=["curve.mu_peak"], sigma=sigma, config=CFG)
    assert fits[1].param_names == ("curve.mu_peak",)
    assert fits[1].values["curve.mu_peak"] == pytest.approx(one.values["curve.mu_peak"], rel=1e-6)
    assert float(fits[1].model.curve.lambda_peak) == 0.15
    n = identify.TRACE_COUNTS["fit_nested"]
    identify.fit_nested(start, ts, data, params=PARAMS, sigma=sigma, config=CFG,
                        subsets=[["curve.lambda_peak"], PARAMS], num_free=2)  # fmt: skip
    assert identify.TRACE_COUNTS["fit_nested"] == n  # other subsets, same program
    with pytest.raises(ValueError, match="not in params"):
        identify.fit_nested(start, ts, data, params=PARAMS, sigma=sigma, subsets=[["mass"]])


def eqx_replace_lambda(model, lam):
    import equinox as eqx

    return eqx.tree_at(lambda m: m.curve.lambda_peak, model, np.asarray(lam))
