"""``jaxslip run`` of the fitting kinds (fit_curve, fit_dynamics, fit_tir), ``--data``, and
the located errors of bad data files (jaxslip.io.tables)."""

import json
import shutil
import textwrap
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
import yaml

import jaxslip
from jaxslip.cli import main
from jaxslip.cli.yaml_loader import ConfigLoader
from jaxslip.io.store import RESOLVED, SUMMARY, TRAJECTORIES
from jaxslip.io.tables import DataFileError, read_table

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text))
    return path


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def summary(out: Path) -> dict:
    return json.loads((out / SUMMARY).read_text())


def resolved(out: Path) -> dict:
    return yaml.load((out / RESOLVED).read_text(), Loader=ConfigLoader)


def write_csv(path: Path, header: str, rows, comment: str = "synthetic") -> Path:
    lines = [f"# {comment}", header] + [",".join(f"{x:.12g}" for x in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


# --------------------------------------------------------------------------------------
# fit_curve

BURCKHARDT = {"c1": 1.2, "c2": 25.0, "c3": 0.5}

CURVE_CONFIG = """\
name: curve_test
experiment: fit_curve
data: {file: samples.csv}
curve: {model: burckhardt, c1: 0.9, c2: 15.0, c3: 0.3}
params: [c1, c2, c3]
bounds: {c2: [1.0, 200.0]}
output: {plots: [fit], dpi: 40}
"""


def burckhardt_samples(n=40, noise=1e-3, seed=0):
    s = np.linspace(0.0, 0.8, n)
    mu = np.asarray(jaxslip.Burckhardt(**BURCKHARDT)(s))
    return s, mu + noise * np.random.default_rng(seed).standard_normal(n)


@pytest.fixture(scope="module")
def curve_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fit_curve")
    s, mu = burckhardt_samples()
    write_csv(tmp / "samples.csv", "slip,mu", zip(s, mu, strict=True))
    config = write(tmp / "config.yaml", CURVE_CONFIG)
    out = tmp / "out"
    code = main(["run", str(config), "--out", str(out), "--quiet"])
    return tmp, out, code


def test_fit_curve_recovers_parameters(curve_run):
    tmp, out, code = curve_run
    assert code == 0
    s = summary(out)
    assert s["status"] == "success" and s["experiment"] == "fit_curve"
    m = s["members"][0]
    fit = m["fit"]
    assert fit["status"] == "successful"
    for k, true in BURCKHARDT.items():
        assert abs(fit["values"][k] / true - 1) < 0.02, (k, fit["values"])
        assert 0 < fit["standard_errors"][k] < 0.05 * true
        assert m["metrics"][k] == fit["values"][k]
    assert m["metrics"]["rmse"] < 2e-3
    assert fit["correlation"]["c1"]["c1"] == 1.0 and -1 <= fit["correlation"]["c1"]["c3"] <= 1
    assert fit["condition_number"] > 1 and fit["identifiability_warnings"] == []
    assert fit["start"] == {"c1": 0.9, "c2": 15.0, "c3": 0.3}
    assert m["fitted_curve"]["model"] == "burckhardt"
    assert "time" not in s and s["solver"]["method"] == "levenberg_marquardt"
    assert s["data"]["file"] == str((tmp / "samples.csv").resolve())
    assert s["data"]["n_rows"] == 40 and s["data"]["from_command_line"] is False
    assert (out / "fit.png").read_bytes()[:8] == PNG_MAGIC
    ds = xr.open_zarr(out / TRAJECTORIES)
    assert dict(ds.sizes) == {"member": 1, "sample": 40, "param": 3}
    np.testing.assert_allclose(ds["residual"].values[0], ds["mu_fit"].values[0] - ds["mu"].values)


def test_fit_curve_resolved_config_records_data_and_runs_again(curve_run, capsys):
    tmp, out, _ = curve_run
    r = resolved(out)
    assert "time" not in r and "solver" not in r  # fit_curve takes neither
    assert r["data"]["file"] == str((tmp / "samples.csv").resolve())
    data = (tmp / "samples.csv").read_bytes()
    assert r["data"]["sha256"] == jaxslip.io.tables.sha256_of(data)
    assert r["data"]["mu_column"] == "mu" and r["params"] == ["c1", "c2", "c3"]
    # The resolved config validates as it is; once the data change, its sha256 refuses them.
    code, _, err = run_cli(capsys, "validate", out / RESOLVED)
    assert code == 0, err
    copy = tmp / "changed" / "config.yaml"
    copy.parent.mkdir()
    shutil.copy(out / RESOLVED, copy)
    (tmp / "samples.csv").write_bytes(data + b"0.9,0.8\n")
    try:
        code, _, err = run_cli(capsys, "validate", copy)
    finally:
        (tmp / "samples.csv").write_bytes(data)
    assert code == 2 and "data.sha256" in err and "changed" in err and "Traceback" not in err


def test_fit_curve_data_override_with_force_and_load(curve_run, tmp_path, capsys, monkeypatch):
    tmp, _, _ = curve_run
    s, mu = burckhardt_samples(n=30, seed=1)
    load = np.linspace(1000.0, 3000.0, s.size)
    write_csv(tmp_path / "fz.csv", "slip,force,load", zip(s, mu * load, load, strict=True))
    monkeypatch.chdir(tmp_path)  # --data is relative to the current folder
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "run", tmp / "config.yaml", "--out", out, "--data", "fz.csv")
    assert code == 0, err
    r = resolved(out)
    assert r["data"]["file"] == str(tmp_path / "fz.csv")
    assert r["data"]["force_column"] == "force" and r["data"]["mu_column"] is None
    assert "--data fz.csv" in (out / RESOLVED).read_text()  # in the header comment
    s_ = summary(out)
    assert s_["data"]["from_command_line"] is True and s_["data"]["n_rows"] == 30
    for k, true in BURCKHARDT.items():
        assert abs(s_["members"][0]["fit"]["values"][k] / true - 1) < 0.03


def test_fit_curve_identifiability_warning(tmp_path, capsys):
    # Samples only before the peak: the post-peak slope of eq. (23) is not in the data.
    s = np.linspace(0.0, 0.1, 12)
    write_csv(tmp_path / "samples.csv", "slip,mu", zip(s, 0.8 / 0.15 * s, strict=True))
    config = write(
        tmp_path / "config.yaml",
        """\
        name: unidentifiable
        experiment: fit_curve
        data: {file: samples.csv}
        curve: {model: piecewise_linear, mu_peak: 0.7, lambda_peak: 0.2, full_slip_ratio: 0.5}
        params: [lambda_peak, full_slip_ratio]
        bounds: {lambda_peak: [0.11, 0.9], full_slip_ratio: [0.0, 1.0]}
        output: {plots: []}
        """,
    )
    code, _, err = run_cli(capsys, "run", config, "--out", tmp_path / "out", "-q")
    fit = summary(tmp_path / "out")["members"][0]["fit"]
    assert fit["identifiability_warnings"], fit
    assert fit["identifiable"]["full_slip_ratio"] is False


# --------------------------------------------------------------------------------------
# fit_dynamics: the shipped config on a copy of its data (via --data). All 401 samples: the
# fit then has the shapes of test_identify's wheel fit (same model, solver and parameters),
# so one of the two files compiles the Levenberg-Marquardt program and the other finds it
# in JAX's persistent cache.


def reduced_csv(src: Path, dst: Path, step: int) -> Path:
    """Every ``step``-th data row of ``src`` (comments and header kept) into ``dst``."""
    lines = src.read_text().splitlines()
    comments = [ln for ln in lines if ln.startswith("#")]
    header, rows = lines[len(comments)], lines[len(comments) + 1 :]
    dst.write_text("\n".join([*comments, header, *rows[::step]]) + "\n")
    return dst


@pytest.fixture(scope="module")
def dynamics_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fit_dynamics")
    reduced = reduced_csv(CONFIGS / "data" / "wheel_run.csv", tmp / "reduced.csv", 1)
    out = tmp / "out"
    code = main(
        [
            "run",
            str(CONFIGS / "fit_dynamics_wheel.yaml"),
            "--out",
            str(out),
            "--data",
            str(reduced),
            "--quiet",
        ]
    )
    return reduced, out, code


def test_fit_dynamics_recovers_the_traction_curve(dynamics_run):
    reduced, out, code = dynamics_run
    assert code == 0
    s = summary(out)
    m = s["members"][0]
    assert m["status"] == "successful"
    true = {"curve.mu_peak": 0.8, "curve.lambda_peak": 0.15}  # experiments/make_wheel_data.py
    for p, v in true.items():
        got = m["metrics"][p]
        assert abs(got / v - 1) < 0.03, (p, got)
        assert 0 < m["metrics"][f"{p}_se"] < 0.03 * v
        assert m["fit"]["start"][p] == pytest.approx(1.5 * v)  # the config starts 50 % off
    assert m["metrics"]["cost"] < 0.1 * m["metrics"]["initial_cost"]
    assert set(m["fit"]["rmse"]) == {"v", "thetadot"}
    assert s["time"]["n_save"] == 401 and s["time"]["t1_s"] == 2.5  # the data's time span
    assert s["solver"]["ode"]["name"] == "Rodas4" and s["solver"]["method"] == "single"
    assert (out / "fit.png").read_bytes()[:8] == PNG_MAGIC
    ds = xr.open_zarr(out / TRAJECTORIES)
    assert ds.sizes["time"] == 401
    for name in ("data_v", "data_thetadot", "v", "thetadot", "slip", "start_v"):
        assert name in ds
    rms = float(np.sqrt(np.mean((ds["v"].values[0] - ds["data_v"].values) ** 2)))
    assert rms == pytest.approx(m["metrics"]["rmse_v"], rel=1e-3)


def test_fit_dynamics_data_override_is_recorded(dynamics_run):
    reduced, out, _ = dynamics_run
    r = resolved(out)
    assert r["data"]["file"] == str(reduced.resolve())
    assert r["data"]["sha256"] == jaxslip.io.tables.sha256_of(reduced.read_bytes())
    assert r["data"]["time_column"] == "t" and "time" not in r
    assert summary(out)["data"]["from_command_line"] is True


@pytest.mark.slow
def test_fit_dynamics_wheel_torque_from_a_data_column(tmp_path, capsys):
    # The shipped wheel fit with its trapezoid torque given as a data column instead: the
    # corners lie on the sample grid, so the linear input is the same torque.
    lines = (CONFIGS / "data" / "wheel_run.csv").read_text().splitlines()
    comments = [ln for ln in lines if ln.startswith("#")]
    header, rows = lines[len(comments)], lines[len(comments) + 1 :]
    torque = jaxslip.Trapezoid(peak=9.0, t_start=0.1, t_rise=1.0, t_hold=0.2, t_fall=0.5)
    t = np.asarray([float(r.split(",")[0]) for r in rows])
    tau = np.asarray(torque(t))
    rows = [f"{r},{x:.12g}" for r, x in zip(rows, tau, strict=True)]
    (tmp_path / "run.csv").write_text("\n".join([*comments, header + ",tau", *rows]) + "\n")
    text = (CONFIGS / "fit_dynamics_wheel.yaml").read_text()
    text = text.replace("  torque: {signal: trapezoid", "  # torque: {signal: trapezoid")
    text = text.replace("  time_column: t ", "  inputs: {torque: tau}\n  time_column: t ")
    text = text.replace("data/wheel_run.csv", "run.csv").replace("plots: [fit]", "plots: []")
    config = write(tmp_path / "config.yaml", text)
    code, _, err = run_cli(capsys, "run", config, "--out", tmp_path / "out", "-q")
    assert code == 0, err
    s = summary(tmp_path / "out")
    m = s["members"][0]
    assert m["status"] == "successful" and s["data"]["inputs"] == {"torque": "tau"}
    for p, v in {"curve.mu_peak": 0.8, "curve.lambda_peak": 0.15}.items():
        assert abs(m["metrics"][p] / v - 1) < 0.02, (p, m["metrics"][p])
    assert resolved(tmp_path / "out")["model"]["torque"] is None


# --------------------------------------------------------------------------------------
# fit_dynamics of the open-loop omni robot: the shipped config on every 5th sample of its
# data (dt = 0.1 s keeps the torque pulses' corners on the grid: the linear inputs stay
# exact)

ROBOT_TRUE = {"curve.mu_peak": 0.3, "curve.lambda_peak": 0.15}  # experiments/make_robot_data.py
ROBOT_STATES = ("X", "Y", "psi", "V1", "V2", "psidot", "thetadot1", "thetadot2", "thetadot3")


@pytest.fixture(scope="module")
def robot_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fit_robot")
    reduced = reduced_csv(CONFIGS / "data" / "robot_run.csv", tmp / "reduced.csv", 5)
    text = (CONFIGS / "fit_dynamics_robot.yaml").read_text().replace("dpi: 90", "dpi: 40")
    config = write(tmp / "config.yaml", text)
    out = tmp / "out"
    code = main(["run", str(config), "--out", str(out), "--data", str(reduced), "--quiet"])
    return tmp, reduced, out, code


@pytest.mark.slow
def test_fit_dynamics_robot_recovers_the_traction_curve(robot_run, capsys):
    tmp, reduced, out, code = robot_run
    assert code == 0
    s = summary(out)
    m = s["members"][0]
    assert m["status"] == "successful" and s["vehicle"] == "omni_robot"
    for p, v in ROBOT_TRUE.items():
        assert abs(m["metrics"][p] / v - 1) < 0.02, (p, m["metrics"][p])
        assert 0 < m["metrics"][f"{p}_se"] < 0.01 * v
        assert m["fit"]["start"][p] == pytest.approx(1.5 * v)  # the config starts 50 % off
    assert m["metrics"]["cost"] < 1e-3 * m["metrics"]["initial_cost"]
    assert set(m["fit"]["rmse"]) == {"V1", "V2", "psidot", "thetadot1", "thetadot2", "thetadot3"}
    assert m["initial_state"] == dict.fromkeys(ROBOT_STATES, 0.0)
    assert s["data"]["inputs"] == {"torques.0": "tau1", "torques.1": "tau2", "torques.2": "tau3"}
    assert s["data"]["input_interpolation"] == "linear" and s["time"]["n_save"] == 41
    ds = xr.open_zarr(out / TRAJECTORIES)
    assert ds.sizes["time"] == 41 and ds.attrs["vehicle_model"] == "omni_robot"
    taus = read_table(reduced, ["tau1", "tau2", "tau3"])
    for i in range(3):
        np.testing.assert_array_equal(ds[f"input_torques_{i}"].values, taus[f"tau{i + 1}"])
        # the excitation drives every wheel well past the peak slip
        assert np.abs(ds[f"slip{i + 1}"].values[0]).max() > 2 * ROBOT_TRUE["curve.lambda_peak"]
    for name in ("data_V1", "V1", "start_thetadot3", "traction3", "kinetic_energy", "X"):
        assert name in ds
    assert ds["traction1"].attrs["units"] == "N" and ds["V1"].attrs["units"] == "m/s"
    assert (out / "fit.png").read_bytes()[:8] == PNG_MAGIC
    r = resolved(out)
    assert r["model"]["vehicle"] == "omni_robot" and r["model"]["plant"] == "slip"
    assert r["data"]["inputs"] == {"torques": ["tau1", "tau2", "tau3"]}
    assert r["initial_state"] == dict.fromkeys(ROBOT_STATES, 0.0)
    code, _, err = run_cli(capsys, "validate", out / RESOLVED)
    assert code == 0, err


@pytest.mark.slow
def test_fit_dynamics_robot_uses_the_input_columns(robot_run, capsys):
    # Two torque columns swapped: driven by the wrong torques, the model matches the data
    # at no traction curve. (Compiled by the fixture's fit: same shapes, so this is quick.)
    tmp, reduced, out, _ = robot_run
    text = (tmp / "config.yaml").read_text().replace("[tau1, tau2, tau3]", "[tau2, tau1, tau3]")
    config = write(tmp / "swapped.yaml", text.replace("plots: [fit]", "plots: []"))
    code, _, err = run_cli(capsys, "run", config, "--out", tmp / "swapped", "--data", reduced, "-q")
    assert code == 0, err
    good = summary(out)["members"][0]["metrics"]
    bad = summary(tmp / "swapped")["members"][0]["metrics"]
    assert bad["cost"] > 1e4 * good["cost"], (bad["cost"], good["cost"])


@pytest.mark.slow
def test_fit_dynamics_robot_shipped_config(tmp_path):
    out = tmp_path / "out"
    code = main(["run", str(CONFIGS / "fit_dynamics_robot.yaml"), "--out", str(out), "-q"])
    assert code == 0
    m = summary(out)["members"][0]
    assert m["status"] == "successful"
    for p, v in ROBOT_TRUE.items():
        assert abs(m["metrics"][p] / v - 1) < 0.02, (p, m["metrics"][p])


def robot_plan(**changes):
    """The shipped robot config, with top-level sections replaced, validated."""
    from jaxslip.cli.plan import validate_config

    raw = yaml.load((CONFIGS / "fit_dynamics_robot.yaml").read_text(), Loader=ConfigLoader)
    return validate_config({**raw, **changes}, base_dir=CONFIGS)


def test_fit_dynamics_robot_plant_and_initial_state():
    plan = robot_plan()
    plant = plan.config.plant
    assert isinstance(plant, jaxslip.OmniRobot) and plant.state_names == ROBOT_STATES
    table = read_table(CONFIGS / "data" / "robot_run.csv", ["t", "tau1", "tau2", "tau3"])
    for i, sig in enumerate(plant.torques):
        assert isinstance(sig, jaxslip.Sampled) and sig.method == "linear"
        np.testing.assert_array_equal(sig.times, table["t"])
        np.testing.assert_array_equal(sig.values, table[f"tau{i + 1}"])
    np.testing.assert_array_equal(plan.config.y0, np.zeros(9))
    # from_data: the measured states at the first sample, the others 0 or as given.
    data = plan.config.data.series()
    plan = robot_plan(initial_state="from_data")
    expected = [data[n][0] if n in data else 0.0 for n in ROBOT_STATES]
    np.testing.assert_array_equal(plan.config.y0, expected)
    assert plan.resolved()["initial_state"] == {"X": 0.0, "Y": 0.0, "psi": 0.0, "from_data": True}
    plan = robot_plan(initial_state={"from_data": True, "psi": 0.5})
    assert plan.config.y0[2] == 0.5 and plan.config.y0[3] == data["V1"][0]
    # The cubic interpolation of the same columns.
    raw_data = yaml.load((CONFIGS / "fit_dynamics_robot.yaml").read_text(), Loader=ConfigLoader)
    plan = robot_plan(data={**raw_data["data"], "input_interpolation": "cubic"})
    assert all(s.method == "cubic" for s in plan.config.plant.torques)


ROBOT_CONFIG = """\
name: robot_test
experiment: fit_dynamics
model:
  vehicle: omni_robot
  wheel_angles: false
  traction: {model: piecewise_linear, mu_peak: 0.5}
data:
  file: run.csv
  time_column: t
  inputs: {torques: [tau1, tau2, tau3]}
params: [curve.mu_peak]
"""
ROBOT_CSV = "t,tau1,tau2,tau3,V1\n0,0,0,0,0\n0.1,1,-1,1,0.01\n0.2,2,-2,2,0.02\n"


@pytest.mark.parametrize(
    "old, new, parts",
    [
        (
            "inputs: {torques: [tau1, tau2, tau3]}",
            "inputs: {torque: tau1}",
            (
                "data.inputs.torque: unknown input target 'torque' of the omni robot; allowed: "
                "torques.0, torques.1, torques.2 (or torques: [COLUMN, ...])",
            ),
        ),
        (
            "[tau1, tau2, tau3]",
            "[tau1, tau9, tau3]",
            ("data.inputs.torques[1]:", "run.csv: no column 'tau9'; columns are: t, tau1, tau2"),
        ),
        (
            "inputs: {torques: [tau1, tau2, tau3]}",
            "inputs: {torques: [tau1, tau2, tau3], torques.1: tau1}",
            ("data.inputs['torques.1']: input target 'torques.1' is given twice",),
        ),
        ("[tau1, tau2, tau3]", "[tau1, 2.0]", ("data.inputs.torques[1]: must be a column name",)),
        (
            "time_column: t\n",
            "time_column: t\n  input_interpolation: spline\n",
            ("data.input_interpolation: unknown value 'spline'; allowed: linear, cubic",),
        ),
        (
            "params: [curve.mu_peak]",
            "params: [torques.0.values]",
            ("params[0]: 'torques.0.values' is an input from the data (data.inputs)",),
        ),
        (
            "params: [curve.mu_peak]",
            "params: [curve.mu_peak]\ninitial_state: {x: 1.0, theta1: 0.5}",
            (
                "initial_state.x: 'x' is not a state of the omni robot",
                "initial_state.theta1: 'theta1' is not a state of the omni robot (the wheel "
                "angles are dropped: wheel_angles is false)",
            ),
        ),
        (
            "params: [curve.mu_peak]",
            "params: [curve.mu_peak]\ninitial_state: {from_data: true, V1: 0.5}",
            ("initial_state.V1: V1 is a data channel, which from_data starts at its first",),
        ),
        (
            "params: [curve.mu_peak]",
            "params: [curve.mu_peak]\ninitial_state: rest",
            ("initial_state: must be a mapping of state names to values, or from_data",),
        ),
        (
            "vehicle: omni_robot",
            "vehicle: car",
            ("model.vehicle: unknown vehicle 'car'; allowed: single_wheel, omni_robot",),
        ),
        (
            "vehicle: omni_robot",
            "vehicle: omni_robot\n  plant: ideal",
            ("model.plant: unknown value 'ideal'; allowed: slip",),
        ),
        (
            "vehicle: omni_robot",
            "vehicle: omni_robot\n  torque: {signal: constant}",
            ("model.torque: unknown key 'torque'; allowed keys: plant, L, radius",),
        ),
        (
            "time_column: t\n",
            "time_column: t\n  channels: {x: V1}\n",
            ("data.channels.x: channel 'x' is not a channel of the omni robot: states X, Y",),
        ),
    ],
)
def test_fit_dynamics_robot_config_errors(tmp_path, capsys, old, new, parts):
    (tmp_path / "run.csv").write_text(ROBOT_CSV)
    assert old in ROBOT_CONFIG
    config = write(tmp_path / "config.yaml", ROBOT_CONFIG.replace(old, new))
    code, _, err = run_cli(capsys, "validate", config)
    assert code == 2 and "Traceback" not in err
    assert all(p in err for p in parts), (parts, err)
    config.write_text(ROBOT_CONFIG)
    code, _, err = run_cli(capsys, "validate", config)
    assert code == 0, err


def test_fit_dynamics_wheel_torque_sources(tmp_path, capsys):
    (tmp_path / "run.csv").write_text("t,v,tau\n0,0,0\n0.1,1,1\n0.2,2,2\n")
    with_data = DYN_CONFIG.replace("time_column: t}", "time_column: t, inputs: {torque: tau}}")
    config = write(tmp_path / "config.yaml", with_data)
    code, _, err = run_cli(capsys, "validate", config)
    assert code == 2
    assert "data.inputs.torque: the torque is given by model.torque too; give one" in err
    config.write_text(with_data.replace("  torque: {signal: trapezoid, peak: 2.0}\n", ""))
    code, out, err = run_cli(capsys, "validate", "--print-resolved", config)
    assert code == 0, err
    r = yaml.load(out, Loader=ConfigLoader)
    assert r["model"]["vehicle"] == "single_wheel" and r["model"]["torque"] is None
    assert r["data"]["inputs"] == {"torque": "tau"} and r["data"]["channels"] == {"v": "v"}
    config.write_text(DYN_CONFIG.replace("  torque: {signal: trapezoid, peak: 2.0}\n", ""))
    code, _, err = run_cli(capsys, "validate", config)
    assert code == 2 and "model.torque: missing: the axle torque" in err
    config.write_text(with_data.replace("inputs: {torque: tau}", "inputs: {torques: [tau]}"))
    code, _, err = run_cli(capsys, "validate", config)
    assert code == 2
    assert "data.inputs.torques[0]: unknown input target 'torques.0' of the single wheel" in err
    assert "allowed: torque" in err


# --------------------------------------------------------------------------------------
# fit_tir: one built-in file at one load, and a file given by path


def test_fit_tir_runs_and_writes_the_table(tmp_path, capsys):
    stem = "335_65R22_5_G275MSA_60psi"
    (tmp_path / "tires").mkdir()
    shutil.copy(jaxslip.tires.tir.builtin_tir(stem), tmp_path / "tires" / "copy_60psi.tir")
    config = write(
        tmp_path / "config.yaml",
        f"""\
        name: tir_test
        experiment: fit_tir
        tir_files: [{stem}, tires/copy_60psi.tir]
        loads: [1.0]
        curves: [piecewise_linear, magic_formula]
        num_slips: 41
        output: {{dpi: 40}}
        """,
    )
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "run", config, "--out", out, "-q")
    assert code == 0, err
    s = summary(out)
    assert s["status"] == "success" and s["tables"] == {
        "markdown": "fit_tir.md",
        "csv": "fit_tir.csv",
    }
    rows = s["table"]
    assert len(rows) == 4  # 2 files x 1 load x 2 curves
    by = {(r["file"], r["curve"]): r for r in rows}
    for f in (stem, "copy_60psi"):
        mf = by[(f, "magic_formula")]
        # At a fixed load the MF 5.2 Fx0 is a 4-parameter Magic Formula: an exact fit.
        assert mf["rmse"] < 1e-8 and abs(mf["peak_mu_error"]) < 1e-6
        pwl = by[(f, "piecewise_linear")]
        assert 0.005 < pwl["rmse"] < 0.05 and pwl["load_N"] == pytest.approx(21674.0)
        assert pwl["pressure_psi"] == 60.0
    assert by[(stem, "piecewise_linear")]["rmse"] == by[("copy_60psi", "piecewise_linear")]["rmse"]
    md = (out / "fit_tir.md").read_text()
    assert "| 60 psi | 21674 |" in md and "piecewise_linear" in md
    csv_lines = (out / "fit_tir.csv").read_text().splitlines()
    assert csv_lines[0].startswith("file,pressure_psi,load_factor,load_N") and len(csv_lines) == 5
    for plot in ("fits.png", "peaks.png"):
        assert (out / plot).read_bytes()[:8] == PNG_MAGIC
    r = resolved(out)
    assert r["tir_files"] == [stem, str((tmp_path / "tires" / "copy_60psi.tir").resolve())]
    assert "time" not in r and "solver" not in r and "sweep" not in r
    assert len(s["tir_files"][1]["sha256"]) == 64
    ds = xr.open_zarr(out / TRAJECTORIES)
    assert dict(ds.sizes) == {"case": 2, "curve": 2, "sample": 41}
    code, _, err = run_cli(capsys, "validate", out / RESOLVED)
    assert code == 0, err


def test_fit_tir_defaults(tmp_path, capsys):
    config = write(tmp_path / "config.yaml", "name: d\nexperiment: fit_tir\nsweep: null\n")
    code, out, err = run_cli(capsys, "validate", "--print-resolved", config)
    assert code == 0, err
    r = yaml.load(out, Loader=ConfigLoader)
    assert r["tir_files"] == list(jaxslip.tires.tir.BUILTIN_TIR_FILES)
    assert r["loads"] == [0.5, 1.0, 1.5] and r["num_slips"] == 81
    assert (
        r["curves"] == list(jaxslip.identification.tire_fit.DEFAULT_CURVES)
        and len(r["curves"]) == 5
    )


def test_fit_tir_config_errors(tmp_path, capsys):
    config = write(
        tmp_path / "config.yaml",
        """\
        name: tir_bad
        experiment: fit_tir
        tir_files: [nope.tir]
        loads: [1.0, -0.5]
        curves: [piecewise_linear, dugoff]
        time: {t1: 1.0}
        """,
    )
    code, _, err = run_cli(capsys, "validate", config)
    assert code == 2 and "Traceback" not in err
    assert "time: not used by experiment fit_tir" in err
    config.write_text(config.read_text().replace("time: {t1: 1.0}\n", ""))
    code, _, err = run_cli(capsys, "validate", config)
    assert code == 2
    assert "tir_files[0]" in err and "nope.tir: file not found" in err
    assert "loads[1]: must be a finite number > 0" in err
    assert "curves[1]: no start recipe for curve 'dugoff'" in err
    code, _, err = run_cli(capsys, "validate", config, "--data", config)
    assert code == 2 and "reads no data file" in err


# --------------------------------------------------------------------------------------
# Bad data files: exit status 2, one line naming file, row and column, no traceback

DYN_CONFIG = """\
name: dyn_test
experiment: fit_dynamics
model:
  traction: {model: piecewise_linear, mu_peak: 0.5}
  torque: {signal: trapezoid, peak: 2.0}
data: {file: run.csv, time_column: t}
params: [curve.mu_peak]
"""


@pytest.mark.parametrize(
    "csv_text, parts",
    [
        # missing column (the config's time column): the columns there are are listed
        (
            "time,v\n0,0\n0.1,1\n0.2,2\n",
            ("data.time_column", "run.csv", "no column 't'", "columns are: time, v"),
        ),
        # a NaN cell: file:line, data row, column
        (
            "t,v\n0,0\n0.1,nan\n0.2,2\n",
            ("data.file", "run.csv:3", "data row 2", "column 'v'", "must be finite, got nan"),
        ),
        (
            "t,v\n0,0\n# a comment\n\n0.1,1\n0.2,inf\n",
            ("data.file", "run.csv:6", "data row 3", "column 'v'", "got inf"),
        ),
        # time not increasing
        (
            "t,v\n0,0\n0.1,1\n0.1,2\n",
            ("data.file", "run.csv:4", "data row 3", "column 't'", "times must increase strictly"),
        ),
        # not a number
        (
            "t,v\n0,0\n0.1,abc\n0.2,2\n",
            ("data.file", "run.csv:3", "data row 2", "column 'v'", "not a number: 'abc'"),
        ),
        (
            "t,v\n0,0\n0.1\n0.2,2\n",
            ("data.file", "run.csv:3", "data row 2", "column 'v'", "not a number"),
        ),
        # too few rows
        ("t,v\n0,0\n0.1,1\n", ("data.file", "needs at least 3 data rows, got 2")),
        # a column that is no channel of the model
        (
            "t,v,speed\n0,0,0\n0.1,1,1\n0.2,2,2\n",
            ("data.file", "column 'speed'", "not a channel of the single wheel"),
        ),
    ],
)
def test_bad_data_file(tmp_path, capsys, csv_text, parts):
    (tmp_path / "run.csv").write_text(csv_text)
    config = write(tmp_path / "config.yaml", DYN_CONFIG)
    code, _, err = run_cli(capsys, "validate", config)
    assert code == 2 and "Traceback" not in err
    lines = err.strip().splitlines()
    assert lines[0].startswith("jaxslip: error:") and len(lines) == 2, err
    assert all(p in lines[1] for p in parts), (parts, lines[1])
    # `jaxslip run` refuses it the same way, before writing anything.
    code, _, err2 = run_cli(capsys, "run", config, "--out", tmp_path / "out", "-q")
    assert code == 2 and err2 == err and not (tmp_path / "out").exists()


def test_bad_data_file_via_override(tmp_path, capsys):
    (tmp_path / "run.csv").write_text("t,v\n0,0\n0.1,1\n0.2,2\n")
    (tmp_path / "bad.csv").write_text("t,v\n0,0\n0.1,x\n0.2,2\n")
    config = write(tmp_path / "config.yaml", DYN_CONFIG)
    code, _, err = run_cli(capsys, "validate", config, "--data", tmp_path / "bad.csv")
    assert code == 2 and "Traceback" not in err
    assert "bad.csv:3 (data row 2), column 'v': not a number: 'x'" in err
    assert "(the file given by --data)" in err


def test_missing_data_file(tmp_path, capsys):
    config = write(tmp_path / "config.yaml", DYN_CONFIG)
    code, _, err = run_cli(capsys, "validate", config)
    assert code == 2 and "Traceback" not in err
    assert "data.file" in err and "file not found" in err and "run.csv" in err
    code, _, err = run_cli(capsys, "run", config, "--out", tmp_path / "o", "--data", "nope.csv")
    assert code == 2 and "--data nope.csv: file not found" in err and "Traceback" not in err
    # No data section at all, and no --data.
    config.write_text(DYN_CONFIG.replace("data: {file: run.csv, time_column: t}\n", ""))
    code, _, err = run_cli(capsys, "validate", config)
    assert code == 2 and "data: missing required key" in err


def test_data_override_on_a_kind_without_data(tmp_path, capsys):
    (tmp_path / "run.csv").write_text("t,v\n0,0\n1,1\n")
    config = write(
        tmp_path / "config.yaml",
        """\
        name: w
        experiment: single_wheel
        model:
          traction: {model: piecewise_linear, mu_peak: 0.3}
          torque: {signal: trapezoid, peak: 2.0}
        time: {t1: 1.0}
        """,
    )
    code, _, err = run_cli(capsys, "validate", config, "--data", tmp_path / "run.csv")
    assert code == 2 and "experiment kind 'single_wheel' reads no data file" in err
    assert "fit_curve, fit_dynamics" in err and "Traceback" not in err


def test_fit_dynamics_config_errors(tmp_path, capsys):
    (tmp_path / "run.csv").write_text("t,v,sv\n0,0,0.1\n0.1,1,0.1\n0.2,2,-1\n")
    config = write(
        tmp_path / "config.yaml",
        DYN_CONFIG.replace("params: [curve.mu_peak]", "params: [curve.mu_pk, mass]")
        + "bounds: {mass: [3.0, 4.0]}\nsigma: {thetadot: 0.1}\nmethod: multiple\n"
        "n_segments: 5\n",
    )
    code, _, err = run_cli(capsys, "validate", config)
    assert code == 2 and "Traceback" not in err
    assert "params[0]: unknown parameter path 'curve.mu_pk'" in err and "curve.mu_peak" in err
    assert "bounds.mass: the start value mass = 2 must lie strictly inside" in err
    assert "sigma.thetadot: 'thetadot' is not a data channel" in err
    assert "n_segments: must be <= samples - 1 = 2" in err
    # A sigma column must hold positive numbers; the error names its row.
    config.write_text(
        DYN_CONFIG.replace("time_column: t}", "time_column: t, sigma_columns: {v: sv}}")
    )
    code, _, err = run_cli(capsys, "validate", config)
    assert (
        code == 2 and "data.sigma_columns" in err and "run.csv:4 (data row 3), column 'sv'" in err
    )


def test_fit_curve_config_errors(tmp_path, capsys):
    write_csv(tmp_path / "samples.csv", "s,f,n", [(0.0, 0.0, 100.0), (0.1, 50.0, 0.0)])
    config = write(
        tmp_path / "config.yaml",
        """\
        name: c
        experiment: fit_curve
        data: {file: samples.csv, slip_column: s, force_column: f}
        curve: {model: burckhardt}
        solver: {name: Tsit5}
        """,
    )
    code, _, err = run_cli(capsys, "validate", config)
    assert code == 2 and "solver: not used by experiment fit_curve" in err
    config.write_text(config.read_text().replace("solver: {name: Tsit5}\n", ""))
    code, _, err = run_cli(capsys, "validate", config)
    assert code == 2 and "data.load_column: required with force_column" in err
    config.write_text(
        config.read_text().replace("force_column: f}", "force_column: f, load_column: n}")
    )
    code, _, err = run_cli(capsys, "validate", config)
    assert code == 2 and "samples.csv:4 (data row 2), column 'n': the load must be > 0" in err
    write_csv(tmp_path / "samples.csv", "s,f,n", [(0.0, 0.0, 100.0), (0.1, 50.0, 100.0)])
    text = config.read_text()
    code, _, err = run_cli(capsys, "validate", config)
    assert code == 2 and "params: 2 samples cannot determine 3 parameters" in err
    write_csv(tmp_path / "samples.csv", "s,f,n", [(0.1 * i, 40.0 * i, 100.0) for i in range(4)])
    config.write_text(text + "method: newton\n")
    code, _, err = run_cli(capsys, "validate", config)
    assert code == 2 and "method: unknown method 'newton'" in err and "gauss_newton" in err
    config.write_text(text + "method: adam\n")  # any optax optimiser
    code, _, err = run_cli(capsys, "validate", config)
    assert code == 0, err
    config.write_text(text + "params: [c1, c9]\nbounds: {c1: [2.0, 3.0], c3: [0, 1]}\n")
    code, _, err = run_cli(capsys, "validate", config)
    assert code == 2 and "Traceback" not in err
    assert "params[1]: unknown parameter 'c9' of Burckhardt; fittable: c1, c2, c3" in err
    assert "bounds.c1: the start value curve.c1 = 1.2801 must lie strictly inside" in err
    assert "bounds.c3: 'c3' is not fitted" in err


# --------------------------------------------------------------------------------------
# The reader itself


def test_read_table_skips_comments_and_blank_lines(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("# head\n\n t , x ,label\n# c\n0,1.5,a\n\n1, 2e3 ,b\n")
    table = read_table(path, ["x"], time_column="t")
    np.testing.assert_array_equal(table["t"], [0.0, 1.0])
    np.testing.assert_array_equal(table["x"], [1.5, 2000.0])
    np.testing.assert_array_equal(table.lines, [5, 7])
    assert table.header == ("t", "x", "label") and len(table.sha256) == 64
    with pytest.raises(DataFileError, match=r"t.csv:5 \(data row 1\), column 'label': not a"):
        read_table(path)  # every column, and `label` is text


@pytest.mark.parametrize(
    "text, match",
    [
        ("", "is empty"),
        ("# only a comment\n", "is empty"),
        ("t,x,t\n0,1,2\n1,2,3\n", r":1: column 't' appears 2 times in the header"),
        ("t,,x\n0,1,2\n", r":1: the header row has an empty column name \(cell 2\)"),
        ("t,x\n0,1,5\n1,2\n", r":2 \(data row 1\): 3 cells, but the header names 2 columns"),
        ("t,x\n0,1\n", "needs at least 2 data rows, got 1"),
        ("t,x\n0,1\n-1,2\n", r"column 't': times must increase strictly, got -1 after 0"),
    ],
)
def test_read_table_errors(tmp_path, text, match):
    path = tmp_path / "t.csv"
    path.write_text(text)
    with pytest.raises(DataFileError, match=match) as info:
        read_table(path, ["t", "x"], time_column="t")
    assert str(path) in str(info.value)


def test_read_table_file_errors(tmp_path):
    with pytest.raises(DataFileError, match="file not found"):
        read_table(tmp_path / "nope.csv")
    with pytest.raises(DataFileError, match="is a directory"):
        read_table(tmp_path)
    (tmp_path / "latin.csv").write_bytes(b"t,x\n0,1\n1,\xe9\n")
    with pytest.raises(DataFileError, match=r"latin.csv:3: not UTF-8"):
        read_table(tmp_path / "latin.csv")
