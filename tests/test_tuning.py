"""Gain tuning by gradient (jaxslip.tune_gains): gradients, positivity, masking, risk."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import jaxslip as js
from jaxslip.identification import tuning
from jaxslip.identification.dynamics._paths import _place
from jaxslip.identification.tuning._optimize import _step

MU = "plant.curve.mu_peak"


def closed_loop(curve_cls=js.SmoothPiecewiseLinear, controller=None, period=20.0):
    plant = js.OmniRobot(curve=curve_cls(mu_peak=0.2, lambda_peak=0.15), wheel_angles=False)
    controller = js.ModelBased(kp=1.0, kv=2.0) if controller is None else controller
    return js.ClosedLoop(plant, controller, js.Circle(radius=2.0, period=period, heading="tangent"))


LOSS = tuning.TrackingLoss(mse_weight=1.0, max_weight=1.0, effort_weight=1e-3)
RUN = dict(t1=6.0, n_save=61, loss=LOSS)


def rest(m):
    return m.initial_state("rest")


# --------------------------------------------------------------------------------------
# Pure pieces


def test_risk_weights_mean_cvar_max():
    L = jnp.array([1.0, 4.0, 2.0, 3.0, 100.0])
    ok = jnp.array([True, True, True, True, False])
    w = tuning.risk_weights(L, ok, "mean", 0.25)
    np.testing.assert_allclose(w, [0.25, 0.25, 0.25, 0.25, 0.0])
    # CVaR at alpha 0.5 over 4 successful members: the mean of the worst two (4 and 3).
    w = tuning.risk_weights(L, ok, "cvar", 0.5)
    np.testing.assert_allclose(w, [0, 0.5, 0, 0.5, 0])
    # alpha 0.375 -> k = 1.5: the worst fully, the second worst with half its weight.
    w = tuning.risk_weights(L, ok, "cvar", 0.375)
    np.testing.assert_allclose(w, [0, 1 / 1.5, 0, 0.5 / 1.5, 0])
    assert float(jnp.sum(w * L)) == pytest.approx((4 + 0.5 * 3) / 1.5)
    w = tuning.risk_weights(L, ok, "max", 0.25)
    np.testing.assert_allclose(w, [0, 1, 0, 0, 0])


def test_scenario_points():
    np.testing.assert_allclose(
        tuning.scenario_points("uniform", 4, low=0.1, high=0.5), [0.15, 0.25, 0.35, 0.45]
    )
    p = tuning.scenario_points("normal", 5, mean=0.3, std=0.1)
    assert p[2] == pytest.approx(0.3) and np.allclose(p + p[::-1], 0.6)
    p = tuning.scenario_points("normal", 50, mean=0.3, std=0.2, low=0.05, high=0.9)
    assert p.min() > 0.05 and p.max() < 0.9
    p = tuning.scenario_points("lognormal", 3, median=0.3, sigma=0.5)
    assert p[1] == pytest.approx(0.3) and p[0] * p[2] == pytest.approx(0.09)
    # Against SciPy's quantile functions (jaxslip itself does not need SciPy).
    from scipy import stats

    q = (np.arange(7) + 0.5) / 7
    ref = stats.truncnorm.ppf(q, -1.0, 3.0, loc=0.3, scale=0.1)
    got = tuning.scenario_points("normal", 7, mean=0.3, std=0.1, low=0.2, high=0.6)
    np.testing.assert_allclose(got, ref, rtol=1e-12)
    got = tuning.scenario_points("lognormal", 7, median=0.3, sigma=0.5)
    np.testing.assert_allclose(got, 0.3 * np.exp(0.5 * stats.norm.ppf(q)), rtol=1e-12)
    with pytest.raises(ValueError, match="low < high"):
        tuning.scenario_points("uniform", 3, low=0.5, high=0.1)
    with pytest.raises(ValueError, match="unknown distribution"):
        tuning.scenario_points("beta", 3)
    with pytest.raises(ValueError, match="needs std"):
        tuning.scenario_points("normal", 3, mean=0.3)


def test_learning_rate_schedules():
    assert np.allclose(tuning.learning_rates(0.2, 5), 0.2)
    c = tuning.learning_rates(0.2, 5, "cosine", 0.1)
    assert c[0] == pytest.approx(0.2) and c[-1] == pytest.approx(0.02)
    assert np.all(np.diff(c) < 0)
    e = tuning.learning_rates(0.2, 3, "exponential", 0.25)
    np.testing.assert_allclose(e, [0.2, 0.1, 0.05])


def test_tracking_loss_by_hand():
    m = closed_loop()
    ts = jnp.linspace(0.0, 1.0, 5)
    y0 = m.initial_state("rest", offset=(0.1, 0.0, 0.0))
    ys = jnp.broadcast_to(y0, (5, y0.shape[0]))
    total, parts = LOSS(m, ts, ys)
    out = m.evaluate_outputs(ts, ys)
    e = np.asarray(out["tracking_error"])
    r = np.asarray(out["radial_error"])
    tau2 = sum(np.asarray(out[f"tau{i}"]) ** 2 for i in (1, 2, 3))
    assert parts["mse"] == pytest.approx(np.mean(e**2))
    assert parts["max"] == pytest.approx(np.mean(r**8) ** (1 / 8))
    assert r.max() * 5 ** (-1 / 8) <= parts["max"] <= r.max() + 1e-15
    assert parts["effort"] == pytest.approx(np.mean(tau2))
    assert total == pytest.approx(np.mean(e**2) + parts["max"] + 1e-3 * np.mean(tau2))


# --------------------------------------------------------------------------------------
# Gradients


def _fd_check(curve_cls, gains=(1.0, 2.0), adjoint="forward"):
    m = closed_loop(curve_cls, js.ModelBased(kp=gains[0], kv=gains[1]))
    scen = {MU: [0.15, 0.3]}
    cfg = dataclasses.replace(tuning.DEFAULT_CONFIG, adjoint=adjoint)
    prob = tuning.make_problem(m, scenarios=scen, y0=rest, config=cfg, **RUN)
    opt = tuning.make_optimizer("adam")
    z = jnp.zeros(2)
    _, _, info = _step(prob, opt, z, opt.init(z), jnp.asarray(0.1))
    g = np.asarray(info["grad"])
    assert bool(info["good"]) and np.all(np.isfinite(g))
    # Central differences in log gain of rtol-1e-11 solves (forward only).
    tight = js.SolverConfig("Rodas5", rtol=1e-11, atol=1e-13, max_steps=100_000)
    ref = tuning.make_problem(m, scenarios=scen, y0=rest, config=tight, **RUN)
    h = 1e-5
    g0 = np.asarray(gains)
    pts = np.stack([g0 * np.exp(s * h * np.eye(2)[i]) for i in range(2) for s in (1, -1)])
    L, failed = tuning.grid_losses(ref, pts)
    assert not failed.any()
    fd = np.array([(L[2 * i] - L[2 * i + 1]) / (2 * h) for i in range(2)])
    return g, fd


SLOW = pytest.mark.slow


@SLOW  # 60-80 s each (a differentiated and a tight forward compile); by default the gradient
# through the Rodas5 solve is checked against finite differences in test_solvers, and the
# tuning gradient's use (the loss falls) below
@pytest.mark.parametrize("adjoint", ["forward", "recursive_checkpoint"])
@pytest.mark.parametrize("curve_cls", [js.SmoothPiecewiseLinear, js.PiecewiseLinear])
def test_tuning_gradient_matches_tight_central_difference(curve_cls, adjoint):
    # The default tuning solve (Rodas5, rtol 1e-8; forward mode by default, reverse mode on
    # request) must give gradients within 1% of the sensitivity of a much tighter solve,
    # for both gains.
    g, fd = _fd_check(curve_cls, adjoint=adjoint)
    np.testing.assert_array_less(np.abs(g - fd), 0.01 * np.abs(fd))


# --------------------------------------------------------------------------------------
# Tuning


@pytest.fixture(scope="module")
def tuned():
    m = closed_loop(controller=js.ModelBased(kp=0.5, kv=5.0))
    return tuning.tune_gains(
        m, scenarios={MU: [0.15, 0.3]}, y0=rest, steps=6, learning_rate=0.2, **RUN
    )


def test_tuning_lowers_the_loss_and_keeps_gains_positive(tuned):
    r = tuned
    assert r.success, r.summary()
    assert r.loss < 0.8 * r.initial_loss
    assert r.num_simulations == 6 * 2
    h = r.history
    assert h["loss"].shape == (6,) and h["member_loss"].shape == (6, 2)
    for n in ("controller.kp", "controller.kv"):
        assert np.all(h["gains"][n] > 0)
        assert h["gains"][n][0] == pytest.approx(r.initial_gains[n])
    assert r.loss == pytest.approx(h["loss"][r.best_iteration])
    assert r.loss == np.nanmin(h["loss"])
    assert r.model.controller.kp == pytest.approx(r.gains["controller.kp"])
    assert np.all(h["num_failed"] == 0) and not h["skipped"].any()


def test_second_call_does_not_recompile(tuned):
    # New start gains, new scenario values, a new learning rate: same structure, no retrace.
    m = closed_loop(controller=js.ModelBased(kp=0.7, kv=4.0))
    before = tuning.TRACE_COUNTS["tune_step"]
    r = tuning.tune_gains(
        m, scenarios={MU: [0.2, 0.35]}, y0=rest, steps=2, learning_rate=0.05, **RUN
    )
    assert tuning.TRACE_COUNTS["tune_step"] == before
    assert r.history["gains"]["controller.kp"][0] == pytest.approx(0.7)


def test_tune_result_to_dict_is_plain_numbers(tuned):
    import json

    d = tuned.to_dict()
    assert list(d) == [
        "status", "message", "tuned_gains", "initial_gains", "loss", "initial_loss",
        "loss_reduction", "best_evaluation", "evaluations", "num_simulations",
        "scenario_members", "scenarios", "risk", "wall_time_s", "history",
    ]  # fmt: skip
    assert json.loads(json.dumps(d)) == d
    assert d["tuned_gains"] == {n: float(v) for n, v in tuned.gains.items()}
    assert d["initial_gains"] == {"controller.kp": 0.5, "controller.kv": 5.0}
    assert d["loss_reduction"] == pytest.approx(1 - tuned.loss / tuned.initial_loss)
    assert d["best_evaluation"] == tuned.best_iteration + 1 and d["evaluations"] == 6
    assert (d["scenario_members"], d["scenarios"]) == (2, {MU: [0.15, 0.3]})
    assert d["risk"] == "mean" and 0 < d["wall_time_s"] < 3600
    assert d["history"]["loss"] == tuned.history["loss"].tolist()
    assert d["history"]["gains"]["controller.kv"][0] == 5.0


def test_compare_runs_and_grid_search_reproduce_the_tuning_losses(tuned):
    # Three paths to the same numbers: the tuning's own loss, the before/after runs (one
    # simulate_batch) and the grid search (vmapped forward solves) at the same gains.
    m = closed_loop(controller=js.ModelBased(kp=0.5, kv=5.0))
    prob = tuning.make_problem(m, scenarios={MU: [0.15, 0.3]}, y0=rest, **RUN)
    runs = tuning.compare_runs(prob, tuned)
    assert dict(runs.sizes) == {"run": 4, "time": 61}
    assert list(runs["gains"].values) == ["initial", "initial", "tuned", "tuned"]
    np.testing.assert_array_equal(runs["mu_peak"].values, [0.15, 0.3, 0.15, 0.3])
    assert (runs["x"].attrs["units"], runs["psi"].attrs["units"]) == ("m", "rad")
    assert runs["time"].attrs["units"] == "s" and runs["radial_error"].attrs["units"] == "m"
    assert list(runs["status"].values) == ["successful"] * 4
    np.testing.assert_allclose(runs["x"].values[:, 0], 2.0)  # at rest at the circle's start
    np.testing.assert_array_equal(
        runs["max_radial_error_m"].values, runs["radial_error"].values.max(axis=1)
    )
    loss = runs["loss"].values
    assert loss[:2].mean() == pytest.approx(tuned.initial_loss, rel=1e-6)
    assert loss[2:].mean() == pytest.approx(tuned.loss, rel=1e-6)
    rows = tuning.run_table(runs)
    assert rows[3] == {
        "run": 3, "gains": "tuned", "scenario": 1, "mu_peak": 0.3, "status": "successful",
        **{k: float(runs[k].values[3]) for k in tuning.RUN_METRICS},
    }  # fmt: skip

    from jaxslip.plot.tuning import compared_paths

    fig = compared_paths(runs)
    assert [ax.get_title() for ax in fig.axes] == ["mu_peak 0.15", "mu_peak 0.3"]
    tuned_line = [ln for ln in fig.axes[1].lines if ln.get_label() == "tuned gains"][0]
    np.testing.assert_array_equal(tuned_line.get_ydata(), runs["y"].values[3])

    kp, kv = tuned.gains["controller.kp"], tuned.gains["controller.kv"]
    axes = {"controller.kv": [5.0, kv], "controller.kp": [0.5, kp]}  # in problem.names order
    grid = tuning.grid_search(prob, axes, tuned=tuned, chunk_size=4)
    assert grid.names == ("controller.kp", "controller.kv") and grid.losses.shape == (2, 2)
    assert grid.losses[0, 0] == pytest.approx(tuned.initial_loss, rel=1e-6)
    assert grid.losses[1, 1] == pytest.approx(tuned.loss, rel=1e-6)
    i, j = np.unravel_index(np.argmin(grid.losses), (2, 2))
    assert grid.best_index == (i, j) and grid.status == "successful"
    d = grid.to_dict()
    assert d["axes"] == {"kp": [0.5, kp], "kv": [5.0, kv]}
    assert d["best_gains"] == {"controller.kp": [0.5, kp][i], "controller.kv": [5.0, kv][j]}
    assert (d["num_points"], d["num_simulations"], d["num_failed_solves"]) == (4, 8, 0)
    assert d["tuned_over_grid_best"] == pytest.approx(tuned.loss / grid.losses.min())
    assert d["simulation_ratio"] == 12 / 8
    with pytest.raises(ValueError, match="one axis per tuned gain"):
        tuning.grid_search(prob, {"controller.kp": [1.0]})


def _grid(losses, tuned=None):
    losses = np.asarray(losses, dtype=np.float64)
    axes = {"controller.kp": np.array([1.0, 2.0]), "controller.kv": np.array([3.0, 4.0])}
    failed = np.where(np.isnan(losses), 2, 0)
    return tuning.GridSearch(tuple(axes), axes, losses, failed, 2, 1.5, tuned)


def test_grid_search_result_by_hand():
    res = tuning.TuneResult(None, {}, {}, 0.62, 3.0, {"loss": np.zeros(3)}, "max_steps", "",
                            6, 2, (), ())  # fmt: skip
    g = _grid([[0.8, np.nan], [0.6, 2.0]], res)
    assert g.best_index == (1, 0) and g.best_loss == 0.6
    assert g.best_gains == {"controller.kp": 2.0, "controller.kv": 3.0}
    d = g.to_dict()
    assert (d["num_points"], d["num_simulations"], d["num_failed_solves"]) == (4, 8, 2)
    assert d["tuned_over_grid_best"] == pytest.approx(0.62 / 0.6)
    assert d["within_5_percent"] is True and d["simulation_ratio"] == 6 / 8
    assert g.summary() == (
        "grid best loss 0.6 with 8 solves; gradient tuning 0.62 with 6 solves "
        "(loss ratio 1.0333, simulation ratio 0.750)"
    )
    assert _grid([[0.8, 0.7], [0.5, 2.0]], res).to_dict()["within_5_percent"] is False
    none = _grid(np.full((2, 2), np.nan), res)
    assert none.status == "failed" and none.best_gains is None
    d = none.to_dict()
    assert d["best_loss"] is None and d["tuned_over_grid_best"] is None
    assert d["tuned_loss"] == 0.62
    assert none.summary() == "grid search: every member failed at all 4 points"
    alone = _grid([[0.8, 0.7], [0.5, 2.0]]).to_dict()
    assert alone["tuned_loss"] is None and alone["simulation_ratio"] is None


def test_run_table_marks_failed_runs():
    import xarray as xr

    nan = np.nan
    ds = xr.Dataset(
        {
            "status": ("run", np.array(["successful", "max_steps_reached"])),
            **{k: ("run", [0.5 + i, nan]) for i, k in enumerate(tuning.RUN_METRICS)},
        },
        coords={"run": [0, 1], "gains": ("run", ["initial", "tuned"]),
                "scenario": ("run", [0, 0]), "mu_peak": ("run", [0.2, 0.2])},
    )  # fmt: skip
    a, b = tuning.run_table(ds)
    assert a == {"run": 0, "gains": "initial", "scenario": 0, "mu_peak": 0.2,
                 "status": "successful", "loss": 0.5, "mse_m2": 1.5,
                 "smooth_max_radial_error_m": 2.5, "max_radial_error_m": 3.5,
                 "effort_N2m2": 4.5}  # fmt: skip
    assert b["status"] == "max_steps_reached" and b["gains"] == "tuned"
    assert all(b[k] is None for k in tuning.RUN_METRICS)


@pytest.mark.slow
def test_pid_per_axis_cvar():
    pid = js.CartesianPID(kp=5.0, kv=3.0, ki=0.1)
    m = closed_loop(controller=pid)
    r = tuning.tune_gains(
        m,
        params=["controller.kp", "controller.kv", "controller.ki"],
        per_axis=["controller.kp"],
        scenarios={MU: [0.15, 0.2, 0.3, 0.5]},
        risk="cvar",
        cvar_alpha=0.5,
        y0=rest,
        steps=4,
        learning_rate=0.2,
        **RUN,
    )
    assert r.success, r.summary()
    assert r.gains["controller.kp"].shape == (3,)
    assert np.all(r.history["gains"]["controller.kp"] > 0)
    assert r.loss < r.initial_loss


@SLOW  # 37 s (its own step budget compiles a new program); failed members are also tested
# by default in the sweeps, the robot CLI and the fit fan-out
def test_failed_member_is_masked_and_named():
    # Give the solve a step budget that the easy member fits in and the hard one does not.
    m = closed_loop(controller=js.ModelBased(kp=1.0, kv=2.0))
    mus = [0.8, 0.1]
    models = [_place(m, [MU], [np.asarray(v)]) for v in mus]
    cfg = tuning.DEFAULT_CONFIG
    steps = []
    for mm in models:
        sol = js.simulate(mm, rest(mm), t1=RUN["t1"], n_save=RUN["n_save"], config=cfg)
        steps.append(int(sol.num_steps))
    assert steps[0] < steps[1], steps

    budget = dataclasses.replace(cfg, max_steps=(steps[0] + steps[1]) // 2)
    r = tuning.tune_gains(m, scenarios={MU: mus}, y0=rest, steps=2, config=budget, **RUN)
    assert np.all(np.isfinite(r.history["loss"]))
    assert np.all(r.history["num_failed"] >= 1)
    assert np.isnan(r.history["member_loss"][0, 1]) and np.isfinite(r.history["member_loss"][0, 0])
    assert "member 1 (plant.curve.mu_peak=0.1): max_steps_reached" in r.message
    for n, v in r.gains.items():
        assert np.isfinite(v) and v > 0, n


def test_errors():
    m = closed_loop()
    with pytest.raises(TypeError, match="ClosedLoop"):
        tuning.tune_gains(m.plant)
    with pytest.raises(ValueError, match="risk must be one of"):
        tuning.make_problem(m, risk="worst")
    with pytest.raises(ValueError, match="cvar_alpha"):
        tuning.make_problem(m, risk="cvar", cvar_alpha=0.0)
    with pytest.raises(ValueError, match="unknown parameter path"):
        tuning.make_problem(m, params=["controller.kd"])
    with pytest.raises(ValueError, match="same number of members"):
        tuning.make_problem(m, scenarios={MU: [0.1, 0.2], "plant.mass": [50.0]})
    with pytest.raises(ValueError, match="unknown optax optimiser"):
        tuning.tune_gains(m, optimizer="adamm")
    with pytest.raises(ValueError, match="learning_rate"):
        tuning.tune_gains(m, learning_rate=-1.0)
    with pytest.raises(ValueError, match="schedule"):
        tuning.tune_gains(m, schedule="linear")
    with pytest.raises(ValueError, match="non-finite"):
        tuning.make_problem(m, scenarios={MU: [0.1, float("nan")]})
    with pytest.raises(ValueError, match="mu_peak"):
        tuning.make_problem(m, scenarios={MU: [0.1, -0.2]})
    with pytest.raises(ValueError, match="also a tuned gain"):
        tuning.make_problem(m, scenarios={"controller.kp": [1.0]})
    with pytest.raises(ValueError, match="per_axis"):
        tuning.make_problem(m, per_axis=["controller.ki"])
    with pytest.raises(ValueError, match="power"):
        tuning.TrackingLoss(power=1.0)
    with pytest.raises(ValueError, match="effort_weight"):
        tuning.TrackingLoss(effort_weight=-1.0)


@pytest.mark.slow
def test_every_member_failing_stops_with_status_failed_and_finite_gains():

    m = closed_loop()
    starved = dataclasses.replace(tuning.DEFAULT_CONFIG, max_steps=3)
    r = tuning.tune_gains(
        m, scenarios={MU: [0.2]}, y0=rest, steps=5, max_failed_steps=2, config=starved, **RUN
    )
    assert r.status == "failed" and not r.success
    assert "every member failed" in r.message and "max_steps_reached" in r.message
    assert r.history["skipped"].all() and len(r.history["loss"]) == 2
    for v in r.gains.values():
        assert np.isfinite(v)
