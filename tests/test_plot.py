"""jaxslip.plot: figures of library results, every axis with its quantity and unit."""

import numpy as np
import pytest
from matplotlib.figure import Figure

import jaxslip
from jaxslip.plot import trajectories


@pytest.fixture(scope="module")
def batch():
    with jaxslip.float64_mode():
        models = jaxslip.stack_models(
            [
                jaxslip.SingleWheel(
                    curve=jaxslip.PiecewiseLinear(mu_peak=m), torque=jaxslip.Constant(3.0)
                )
                for m in (0.3, 0.8)
            ]
        )
        return models, jaxslip.simulate_batch(models, t1=1.0, n_save=21)


def test_states_draws_every_state_and_output_with_units(batch, tmp_path):
    models, sol = batch
    fig = trajectories.states(sol, models, member_labels=["mu 0.3", "mu 0.8"])
    assert isinstance(fig, Figure)
    drawn = [ax for ax in fig.axes if ax.lines]
    names = [*sol.state_names, *models.output_units()]
    assert len(drawn) == len(sol.to_xarray(models).data_vars) - 2  # not status, num_steps
    labels = {ax.get_ylabel() for ax in drawn}
    assert {"v (m/s)", "thetadot (rad/s)", "slip (1)"} <= labels, labels
    assert all(ax.get_xlabel() == "t (s)" for ax in drawn)
    assert [line.get_label() for line in drawn[0].lines] == ["mu 0.3", "mu 0.8"]
    np.testing.assert_allclose(drawn[1].lines[1].get_ydata(), np.asarray(sol.ys)[1, :, 1])
    fig.savefig(tmp_path / "states.png", dpi=40)
    assert (tmp_path / "states.png").read_bytes()[:4] == b"\x89PNG"
    assert set(names) >= {"x", "v", "slip"}


def test_states_names_what_it_can_draw(batch):
    models, sol = batch
    fig = trajectories.states(sol, models, names=["slip"])
    assert [ax.get_ylabel() for ax in fig.axes if ax.lines] == ["slip (1)"]
    with pytest.raises(ValueError, match=r"no quantity \['omega'\] in the solution; allowed: x, v"):
        trajectories.states(sol, models, names=["omega"])


def _wheel(p):
    model = jaxslip.SingleWheel(
        curve=jaxslip.PiecewiseLinear(mu_peak=p["mu_peak"]), torque=jaxslip.Constant(p["torque"])
    )
    return model, model.default_initial_state()


def _final_speed(model, sol):
    return {"final_v": sol.ys[-1, 1]}


def test_heatmap_of_a_sweep_has_the_grid_on_its_axes_and_the_metric_on_its_colorbar():
    from jaxslip.plot import sweeps

    grid = {"mu_peak": [0.3, 0.6, 0.9], "torque": [1.0, 4.0]}
    with jaxslip.float64_mode():
        res = jaxslip.sweep(_wheel, grid, metrics=_final_speed, t1=0.5, n_save=5,
                            progress=False)  # fmt: skip
    fig = sweeps.heatmap(res, "final_v", units={"torque": "N m", "final_v": "m/s"})
    ax, cbar = fig.axes
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("mu_peak", "torque (N m)")
    assert cbar.get_ylabel() == "final_v (m/s)"
    z = ax.collections[0].get_array().reshape(2, 3)  # (torque, mu_peak)
    np.testing.assert_allclose(z.T.ravel(), res.dataset["final_v"].values)
    with pytest.raises(ValueError, match="no metric 'speed' in the sweep; allowed: final_v"):
        sweeps.heatmap(res, "speed")
    # log scale, the values in the cells (a small grid), a failed member marked
    res.dataset["status"].values[4] = 5
    fig = sweeps.heatmap(res, "final_v", log=True, title="final speed")
    ax, cbar = fig.axes
    assert cbar.get_ylabel() == "final_v (log scale)" and ax.get_title() == "final speed"
    assert len(ax.texts) == 5  # not in the failed cell
    (cross,) = [line for line in ax.lines if line.get_marker() == "x"]
    a, b = res.grid.axes["mu_peak"], res.grid.axes["torque"]
    assert (cross.get_xdata()[0], cross.get_ydata()[0]) == (a[2], b[0])  # member 4: (0.9, 1.0)


def test_fig4_draws_the_four_panels_of_each_member(batch):
    from jaxslip.plot import wheel

    models, sol = batch
    fig = wheel.fig4(sol, models, member_labels=["mu 0.3", "mu 0.8"], title="two grounds")
    a, b, c, d = fig.axes
    assert a.get_ylabel() == r"slip $\lambda$ (1)" and c.get_ylabel().endswith("(N m)")
    ds = sol.to_xarray(models)
    np.testing.assert_allclose(a.lines[1].get_ydata(), ds["slip"].values[1])
    np.testing.assert_allclose(b.lines[0].get_xdata(), ds["thetadot"].values[0])
    # (d): each member's curve, its visited part, its peak at the curve's own peak
    peaks = [line for line in d.lines if line.get_marker() == "o"]
    assert [float(p.get_xdata()[0]) for p in peaks] == pytest.approx([0.15, 0.15])
    assert [float(p.get_ydata()[0]) for p in peaks] == pytest.approx([0.3, 0.8])
    assert fig._suptitle.get_text() == "two grounds"
    with pytest.raises(ValueError, match="member_labels has 1 labels for 2 members"):
        wheel.fig4(sol, models, member_labels=["one"])


@pytest.mark.slow
def test_dynamics_fit_draws_data_start_fit_and_residuals():
    from jaxslip.identification.dynamics import fitted_runs
    from jaxslip.plot import dynamics

    with jaxslip.float64_mode():
        truth = jaxslip.SingleWheel(curve=jaxslip.PiecewiseLinear(mu_peak=0.5),
                                    torque=jaxslip.Constant(3.0))  # fmt: skip
        ts = np.linspace(0.0, 1.0, 41)
        y0 = truth.default_initial_state()
        data = {"v": np.asarray(jaxslip.simulate(truth, y0, t1=1.0, ts=ts).state("v"))}
        start = jaxslip.SingleWheel(curve=jaxslip.PiecewiseLinear(mu_peak=0.9),
                                    torque=jaxslip.Constant(3.0))  # fmt: skip
        f = jaxslip.fit_dynamics(start, ts, data, params=["curve.mu_peak"], sigma=1e-3, y0=y0)
        runs = fitted_runs(start, f, ts, y0)
    assert f.values["curve.mu_peak"] == pytest.approx(0.5, rel=1e-4)
    fig = dynamics.fit(f, start, ts, data)
    ax, ax_r, ax_c, ax_text = fig.axes
    assert ax.get_ylabel() == "v (m/s)" and ax_r.get_ylabel() == "fit - data, v (m/s)"
    np.testing.assert_allclose(ax.lines[0].get_ydata(), data["v"])  # the data
    np.testing.assert_allclose(ax.lines[1].get_ydata(), runs["start"]["v"])
    np.testing.assert_allclose(ax.lines[2].get_ydata(), runs["fit"]["v"])
    assert np.max(np.abs(ax_r.lines[0].get_ydata())) < 1e-5  # a fit to noise-free data
    assert "curve.mu_peak = 0.5" in ax_text.texts[0].get_text()
    # a fit that raised: its start is drawn, and its error said
    fig = dynamics.fit([f, None], start, ts, data, y0=y0, errors=["", "bad start"])
    assert "fit 1: error: bad start" in fig.axes[3].texts[0].get_text()


@pytest.fixture(scope="module")
def robot_runs():
    from jaxslip.control.analysis import error_dynamics, error_dynamics_dataset

    with jaxslip.float64_mode():
        loops = [
            jaxslip.ClosedLoop(
                jaxslip.OmniRobot(curve=jaxslip.PiecewiseLinear(mu_peak=mu)),
                jaxslip.ModelBased(kp=4.0, kv=4.0),
                jaxslip.Circle(radius=2.0, period=20.0),
            )
            for mu in (0.3, 0.8)
        ]
        models = jaxslip.stack_models(loops)
        y0 = np.stack([m.initial_state("rest") for m in loops])
        cfg = jaxslip.SolverConfig(solver="Rodas4", rtol=1e-7, atol=1e-9)
        sol = jaxslip.simulate_batch(models, y0, t1=2.0, n_save=41, config=cfg)
        ds = sol.to_xarray(models)
        ed = error_dynamics_dataset(models, ds["time"].values, sol.ys)
        one = error_dynamics(loops[1], sol.ts[1], sol.ys[1])  # the batch, member by member
    return ds.merge(ed), one


def test_closed_loop_outputs_and_error_dynamics_carry_units(robot_runs):
    ds, one = robot_runs
    assert ds["x_ref"].attrs["units"] == "m" and ds["tau1"].attrs["units"] == "N m"
    assert ds["radial_error"].attrs["units"] == "m" and ds["slip1"].attrs["units"] == "1"
    assert ds["traction_margin2"].attrs == {"units": "1", "equation": "(22)"}
    np.testing.assert_allclose(ds["lyapunov_bound"].values[1], one["lyapunov_bound"], rtol=1e-12)
    np.testing.assert_allclose(ds["traction_margin3"].values[1], one["traction_margin"][:, 2],
                               rtol=1e-12)  # fmt: skip


def test_robot_figures_draw_each_member_beside_the_reference(robot_runs):
    from jaxslip.plot import robot

    ds, _ = robot_runs
    fig = robot.xy_time(ds, member_labels=["mu 0.3", "mu 0.8"])
    ax_x, ax_y, ax_e = fig.axes
    assert ax_x.get_ylabel() == "x (m)" and ax_e.get_ylabel().startswith("radial error")
    np.testing.assert_allclose(ax_y.lines[1].get_ydata(), ds["Y"].values[1])
    assert [line.get_label() for line in ax_x.lines] == ["mu 0.3", "mu 0.8", "reference"]
    fig = robot.paths(ds)
    ax = fig.axes[0]
    np.testing.assert_allclose(ax.lines[0].get_xdata(), ds["x_ref"].values[0])  # shared ref
    fig = robot.error_dynamics(ds, max_rows=1)
    assert len(fig.axes) == 2 and "(first 1 of 2 members)" in fig._suptitle.get_text()
    np.testing.assert_allclose(fig.axes[1].lines[2].get_ydata(), ds["traction_margin3"].values[0])
    # A failed member is labelled as failed, its panels say there is no trajectory.
    bad = ds.copy()
    bad["status"] = bad["status"].copy(data=np.array([0, 5], dtype=np.int16))
    bad["status"].attrs.update(flag_values=[0, 5], flag_meanings="successful max_steps_reached")
    fig = robot.error_dynamics(bad, member_labels=["a", "b"])
    assert fig.axes[2].get_title() == "b (failed: max_steps_reached): Lyapunov bound (eq. (21))"
    assert fig.axes[2].texts[0].get_text() == "solve failed: no trajectory"


def _tune_result():
    from jaxslip.identification.tuning import TuneResult

    kp, kv = np.array([1.0, 2.0, 4.0]), np.array([2.0, 2.5, 3.0])
    h = {"loss": np.array([3.0, 1.0, 0.5]), "gains": {"controller.kp": kp, "controller.kv": kv}}
    return TuneResult(None, {"controller.kp": 4.0, "controller.kv": 3.0},
                      {"controller.kp": 1.0, "controller.kv": 2.0}, 0.5, 3.0, h, "converged",
                      "", 12, 2, (), ())  # fmt: skip


def test_tuning_figures_draw_the_history_and_the_grid_surface():
    from jaxslip.plot import tuning

    res = _tune_result()
    fig = tuning.loss(res, grid_losses=np.array([[0.6, np.nan], [0.8, 2.0]]), risk="mean")
    ax = fig.axes[0]
    np.testing.assert_allclose(ax.lines[0].get_ydata(), [3.0, 1.0, 0.5])
    assert ax.lines[2].get_ydata()[0] == 0.6 and ax.get_ylabel() == "loss (mean over the scenarios)"
    fig = tuning.gains(res)
    assert [line.get_label() for line in fig.axes[0].lines] == ["kp", "kv"]
    axes = {"controller.kp": [1.0, 4.0], "controller.kv": [2.0, 3.0]}
    fig = tuning.grid(res, axes, [[0.6, np.nan], [0.8, 2.0]])
    ax = fig.axes[0]
    (best,) = [line for line in ax.lines if line.get_label() == "grid best"]
    assert (best.get_xdata()[0], best.get_ydata()[0]) == (1.0, 2.0)
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("kp", "kv")
    with pytest.raises(ValueError, match="grid draws a search over two gains, got 1"):
        tuning.grid(res, {"controller.kp": [1.0]}, [[1.0]])
    run = {k: np.zeros((2, 5)) for k in ("X", "Y", "x_ref", "y_ref")}
    fig = tuning.paths(run, run, scenario_labels=["mu 0.3", "mu 0.8"])
    assert [ax.get_title() for ax in fig.axes] == ["mu 0.3", "mu 0.8"]
    assert fig.axes[0].get_xlabel() == "x (m)"


def test_sonar_rates_draw_each_schedule_with_its_standard_error():
    from jaxslip.plot import sonar
    from jaxslip.sensing.sonar import RateSweep, TrialStats

    rng = np.random.default_rng(0)

    def stats(scale):  # 3 rates x 4 trials
        firings = np.full((3, 4), 100.0)
        errors = np.round(scale * rng.uniform(0, 10, (3, 4)))
        return TrialStats(firings, 2 * errors, errors, firings - errors, firings / 2,
                          errors / 2, errors, errors, errors)  # fmt: skip

    sweep = RateSweep(np.array([0.5, 0.2, 0.1]), {"conventional": stats(3.0), "eeruf": stats(0.2)})
    fig = sonar.rates(sweep, title="rates")
    ax1, ax2 = fig.axes
    assert ax1.get_xlabel() == "firing rate per sensor 1/T_p (Hz)"
    p, se = sweep.rate("eeruf", "errors")
    bars = ax1.containers[1]  # eeruf's error bar container
    np.testing.assert_allclose(bars.lines[0].get_ydata(), p)
    np.testing.assert_allclose(bars.lines[0].get_xdata(), [2.0, 5.0, 10.0])
    assert ax1.lines[-1].get_label() == "eeruf: before the T_delta test"


def test_loader_figures_pick_the_rides_of_one_road():
    from jaxslip.identification.loader_opt import RideBatch
    from jaxslip.plot import loader

    index = [{"speed_kmh": 20.0, "payload_kg": p, "realisation": r}
             for r in (-1, 7) for p in (0.0, 500.0)]  # fmt: skip
    batch = RideBatch(None, index, 10.0)
    ts = np.linspace(0.0, 1.0, 11)
    outs = {f"p{i}": np.outer(np.arange(4) + i, np.ones(11)) for i in (1, 2, 3, 4)}
    fig = loader.pressures(batch, ts, outs, ["p2", "p4"], realisation=7)
    ax = fig.axes[0]
    assert [line.get_label() for line in ax.lines[:2]] == ["20 km/h, bucket 0 kg",
                                                           "20 km/h, bucket 500 kg"]  # fmt: skip
    np.testing.assert_allclose(ax.lines[1].get_ydata(), outs["p2"][3])  # ride 3: road 7, loaded
    assert ax.get_ylabel() == "p2 = N / N_static (1)"
    fig = loader.speed(batch, ts, np.full((4, 11), 4.0), [5.0, 4.0, 2.0, 2.0], realisation=7)
    np.testing.assert_allclose(fig.axes[0].lines[1].get_ydata(), 1.0)  # over its smooth twin
    table = [{"speed_kmh": v, "payload_kg": p, "liftoff_rear": v / 100, "liftoff_front": 0.0,
              "speed_loss_pct": v / 10} for v in (10.0, 30.0) for p in (0.0, 500.0)]  # fmt: skip
    fig = loader.speed_sweep(table, "liftoff")
    assert fig.axes[0].get_xlabel() == "target speed (km/h)"
    with pytest.raises(ValueError, match="quantity must be 'liftoff' or 'speed_loss'"):
        loader.speed_sweep(table, "pitch")


def test_tir_fits_have_one_legend_and_each_panel_its_rmse():
    from jaxslip.identification.tire_fit import fit_tir
    from jaxslip.plot import tir

    res = fit_tir(
        ["335_65R22_5_G275MSA_60psi"],
        load_factors=[0.5, 1.0],
        curves=["piecewise_linear", "magic_formula"],
        num_slips=21,
    )
    fig = tir.fits(res)
    assert isinstance(fig, Figure) and len(fig.legends) == 1
    panels = [ax for ax in fig.axes if ax.get_visible()]
    assert len(panels) == 2 and all(ax.get_legend() is None for ax in panels)
    for ax, case in zip(panels, res.cases_of(res.files[0]), strict=True):
        texts = [t.get_text() for t in ax.texts]
        assert texts[-1] == "rmse x1e3"
        assert texts[0] == f"{1e3 * case.fits['piecewise_linear'].rmse:.0f}"
    assert panels[0].get_xlabel() == "braking slip s = -kappa (1)"
    assert panels[0].get_ylabel() == "mu = -Fx0 / Fz (1)"
