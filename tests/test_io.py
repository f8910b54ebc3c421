"""jaxslip.io: measured runs read from CSV files (the same rules and messages as the CLI's
data sections), and results to xarray with units."""

import numpy as np
import pytest

import jaxslip
from jaxslip.io import DataFileError, RunFormatError, read_run


def _write_wheel_csv(path, n=50, *, extra=""):
    # Written with plain NumPy: a torque ramp and made-up channels (the reader does not
    # care what physics wrote them).
    t = np.linspace(0.0, 2.0, n)
    tau = 2.0 * t
    v = 0.3 * t
    w = 0.3 * t / 0.2 * 1.05
    lines = ["# a run of the single wheel", "time,tau,v,thetadot,sd_v" + extra]
    lines += [
        f"{a:.17g},{b:.17g},{c:.17g},{d:.17g},0.01" + (",1" if extra else "")
        for a, b, c, d in zip(t, tau, v, w, strict=True)
    ]
    path.write_text("\n".join(lines) + "\n")
    return t, tau, v, w


def test_a_run_is_read_into_a_measured_run_with_its_inputs_in_place(tmp_path):
    f = tmp_path / "run1.csv"
    t, tau, v, w = _write_wheel_csv(f)
    run = read_run(
        f,
        jaxslip.SingleWheel(),
        channels={"v": "v", "thetadot": "thetadot"},
        sigma_columns={"v": "sd_v"},
        sigma={"thetadot": 0.05},
        inputs={"torque": "tau"},
        initial={"from_data": True, "x": 1.5},
        role="validate",
    )
    assert isinstance(run, jaxslip.MeasuredRun)
    assert run.name == "run1" and run.role == "validate"
    np.testing.assert_array_equal(run.ts, t)
    np.testing.assert_array_equal(run.data["v"], v)
    np.testing.assert_array_equal(run.sigma["v"], np.full(t.shape, 0.01))
    assert run.sigma["thetadot"] == 0.05
    assert isinstance(run.model.torque, jaxslip.Sampled)
    np.testing.assert_array_equal(run.model.torque.values, tau)
    names = run.model.state_names
    y0 = dict(zip(names, run.y0, strict=True))
    assert y0 == {"x": 1.5, "v": v[0], "theta": 0.0, "thetadot": w[0]}


def test_a_load_schedule_is_an_input_column(tmp_path):
    # A rig that changes the wheel's normal load: the column goes to SingleWheel.load_change
    # and the traction follows N(t) = normal_load + load_change(t).
    f = tmp_path / "loaded.csv"
    t = np.linspace(0, 1, 11)
    rows = ["time,tau,dN,v"] + [f"{x},1.0,{5 * x},0.0" for x in t]
    f.write_text("\n".join(rows) + "\n")
    run = read_run(f, jaxslip.SingleWheel(), inputs={"torque": "tau", "load_change": "dN"},
                   sigma=0.01)  # fmt: skip
    np.testing.assert_array_equal(run.model.load_change.values, 5 * t)
    m = run.model
    y = np.array([0.0, 0.0, 0.0, 1.0])  # spinning at rest: slip 1
    F0, F1 = m.traction_force(0.0, y), m.traction_force(1.0, y)
    np.testing.assert_allclose(F1 / F0, (float(m.normal_load) + 5.0) / float(m.normal_load))


def test_a_list_of_input_columns_fills_the_robots_torques(tmp_path):
    f = tmp_path / "robot.csv"
    t = np.linspace(0, 1, 10)
    rows = ["time,t1,t2,t3,V1"] + [f"{x},{x},{-x},0.5,{0.1 * x}" for x in t]
    f.write_text("\n".join(rows) + "\n")
    run = read_run(f, jaxslip.OmniRobot(), inputs={"torques": ["t1", "t2", "t3"]}, sigma=0.01)
    assert list(run.data) == ["V1"]
    np.testing.assert_array_equal(run.model.torques[1].values, -t)
    np.testing.assert_array_equal(run.model.torques[2].values, np.full(10, 0.5))


def test_every_problem_with_the_arguments_is_named_with_what_is_allowed(tmp_path):
    f = tmp_path / "run.csv"
    _write_wheel_csv(f)
    with pytest.raises(RunFormatError) as e:
        read_run(
            f,
            jaxslip.SingleWheel(),
            channels={"v": "v", "speed": "thetadot"},
            inputs={"torques": "tau"},
            initial={"omega": 1.0},
        )
    keys = [p.key for p in e.value.problems]
    assert ("inputs", "torques") in keys
    assert ("channels", "speed") in keys
    assert ("initial_state", "omega") in keys
    text = str(e.value)
    assert "unknown input target 'torques' of the single wheel; allowed: torque" in text
    assert "channel 'speed' is not a channel of the single wheel" in text
    assert "'omega' is not a state of the single wheel; states: x, v, theta, thetadot" in text
    # No noise level is a problem of its own once the rest is right.
    with pytest.raises(RunFormatError, match=r"no noise level for channels \['thetadot'\]"):
        read_run(f, jaxslip.SingleWheel(), channels={"v": "v", "thetadot": "thetadot"},
                 sigma_columns={"v": "sd_v"}, inputs={"torque": "tau"})  # fmt: skip


def test_a_problem_with_the_file_is_located_at_its_line_row_and_column(tmp_path):
    f = tmp_path / "run.csv"
    _write_wheel_csv(f)
    lines = f.read_text().splitlines()
    lines[5] = lines[5].replace("0.01", "zero")
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataFileError) as e:
        read_run(f, jaxslip.SingleWheel(), channels={"v": "v"}, sigma_columns={"v": "sd_v"},
                 inputs={"torque": "tau"})  # fmt: skip
    assert (e.value.line, e.value.row, e.value.column) == (6, 4, "sd_v")
    assert "not a number: 'zero'" in str(e.value)
    with pytest.raises(DataFileError, match="no column 'torque'; columns are: time, tau") as e:
        read_run(f, jaxslip.SingleWheel(), inputs={"torque": "torque"}, sigma=0.1)
    assert e.value.key == ("inputs", "torque")
    with pytest.raises(ValueError, match="input_interpolation must be one of linear, cubic"):
        read_run(f, jaxslip.SingleWheel(), input_interpolation="spline")


def test_a_solution_goes_to_xarray_with_units_outputs_and_status():
    with jaxslip.float64_mode():
        models = jaxslip.stack_models(
            [jaxslip.SingleWheel(curve=jaxslip.PiecewiseLinear(mu_peak=m)) for m in (0.3, 0.8)]
        )
        sol = jaxslip.simulate_batch(models, t0=0.0, t1=1.0, n_save=11)
    ds = sol.to_xarray(models)
    assert ds["v"].dims == ("member", "time")
    assert ds["v"].attrs["units"] == "m/s" and ds["time"].attrs["units"] == "s"
    np.testing.assert_array_equal(ds["thetadot"].values, np.asarray(sol.ys)[..., 3])
    assert "slip" in ds and ds["slip"].shape == (2, 11)
    assert ds["status"].values.tolist() == [0, 0]
    assert ds["member"].values.tolist() == [0, 1]
    bare = sol.to_xarray()
    assert "slip" not in bare and "units" not in bare["v"].attrs
    with pytest.raises(ValueError, match="the model's states"):
        sol.to_xarray(jaxslip.OmniRobot())


def test_results_written_by_the_store_are_read_back_whole(tmp_path):
    import warnings

    import xarray as xr

    from jaxslip.io import store

    ds = xr.Dataset(
        {"v": (("member", "time"), np.ones((2, 3)), {"units": "m/s"})},
        coords={"member": np.arange(2), "time": ("time", np.arange(3.0), {"units": "s"})},
    )
    store.write_zarr(ds, tmp_path / store.TRAJECTORIES)
    store.atomic_write_json(
        tmp_path / store.SUMMARY,
        {"status": "partial", "members": [{"member": 0, "ok": True}, {"member": 1, "ok": False}]},
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # consolidated metadata: no warning on opening
        res = jaxslip.io.open_results(tmp_path)
        back = res.dataset.load()
    assert res.config is None and res.status == "partial"
    assert [m["member"] for m in res.failures] == [1]
    assert back["v"].attrs["units"] == "m/s" and back["time"].attrs["units"] == "s"
    np.testing.assert_array_equal(back["v"].values, ds["v"].values)


def test_a_folder_without_a_run_is_refused_with_what_it_holds(tmp_path):
    from jaxslip.io import ResultsError, open_results

    with pytest.raises(ResultsError, match="no such output folder"):
        open_results(tmp_path / "nowhere")
    (tmp_path / "config.resolved.yaml").write_text("name: x\n")
    with pytest.raises(ResultsError, match=r"no summary.json .*holds config.resolved.yaml"):
        open_results(tmp_path)
    (tmp_path / "summary.json").write_text('{"status": ')
    with pytest.raises(ResultsError, match="summary.json: not a readable summary"):
        open_results(tmp_path)
