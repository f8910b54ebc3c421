"""The YAML/CLI layer: loading, validation messages and exit codes (nothing is solved here
except in the one subprocess test of the real console script)."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import yaml
from pydantic import create_model

import jaxslip
from jaxslip.cli import main
from jaxslip.cli.plan import validate_config
from jaxslip.cli.specs import module_spec, registry_field
from jaxslip.cli.yaml_loader import ConfigLoader, load_yaml_text

BASE = """\
name: test
experiment: single_wheel
model:
  mass: 2.0
  radius: 0.3
  traction: {model: piecewise_linear, mu_peak: 0.3}
  torque: {signal: trapezoid, peak: 2.0, t_start: 0.1, t_rise: 0.2, t_hold: 0.2, t_fall: 0.2}
time: {t0: 0.0, t1: 1.0, n_save: 11}
solver: {name: Tsit5, rtol: 1e-6, atol: 1e-8}
"""


def write(tmp_path, text, name="config.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def problem_lines(err):
    """The per-problem lines of an error report (the first line is a header)."""
    lines = err.strip().splitlines()
    assert lines[0].startswith("jaxslip: error:"), err
    return lines[1:]


# --------------------------------------------------------------------------------------
# YAML


@pytest.mark.parametrize(
    "text, value",
    [
        ("1e-6", 1e-6),
        ("1E+3", 1e3),
        (".5", 0.5),
        ("-2e3", -2e3),
        ("+1e3", 1e3),
        ("-.5", -0.5),
        ("1.", 1.0),
        ("1.5e-3", 1.5e-3),
        ("1_000.5", 1000.5),
        ("0.30", 0.3),
    ],
)
def test_yaml_floats(text, value):
    data, _ = load_yaml_text(f"x: {text}")
    assert isinstance(data["x"], float)
    assert data["x"] == value


def test_plain_safeloader_reads_exponents_as_strings():
    # The reason for ConfigLoader: YAML 1.1 requires a dot in a float.
    assert yaml.safe_load("x: 1e-6")["x"] == "1e-6"
    assert yaml.load("x: 1e-6", Loader=ConfigLoader)["x"] == 1e-6


def test_yaml_other_scalars_unchanged():
    data, _ = load_yaml_text(
        "a: 12\nb: 1e3x\nc: abc\nd: .inf\ne: .nan\nf: -.inf\ng: 0x1F\nh: yes\n"
    )
    assert data["a"] == 12 and isinstance(data["a"], int)
    assert data["b"] == "1e3x" and data["c"] == "abc"
    assert data["d"] == np.inf and np.isnan(data["e"]) and data["f"] == -np.inf
    assert data["g"] == 31 and data["h"] is True


def test_yaml_records_lines():
    _, lines = load_yaml_text("a:\n  b: 1\n  c: [1, 2]\n")
    assert lines[("a",)] == 1 and lines[("a", "b")] == 2 and lines[("a", "c", 1)] == 3


def test_yaml_syntax_error_gives_file_and_line(tmp_path, capsys):
    path = write(tmp_path, "name: x\nexperiment: single_wheel\nmodel: [1, 2\ntime: {}\n")
    code, _, err = run_cli(capsys, "validate", path)
    assert code == 2
    assert f"{path}:4:" in err and "YAML syntax error" in err
    assert "Traceback" not in err


def test_yaml_duplicate_key_is_an_error(tmp_path, capsys):
    path = write(tmp_path, BASE + "name: again\n")
    code, _, err = run_cli(capsys, "validate", path)
    assert code == 2
    assert "duplicate key 'name'" in err and "line 1" in err


# --------------------------------------------------------------------------------------
# validate: success and the shape of its reports


def test_validate_ok(tmp_path, capsys):
    path = write(tmp_path, BASE)
    code, out, err = run_cli(capsys, "validate", path)
    assert code == 0, err
    assert "OK" in out and "1 member" in out


def test_validate_print_resolved_round_trips(tmp_path, capsys):
    path = write(tmp_path, BASE + "sweep: {grid: {model.traction.mu_peak: [0.1, 0.8]}}\n")
    code, out, err = run_cli(capsys, "validate", "--print-resolved", path)
    assert code == 0, err
    resolved = yaml.load(out, Loader=ConfigLoader)
    # Every default is filled in ...
    assert resolved["model"]["traction"]["lambda_peak"] == 0.15
    assert resolved["model"]["inertia"] is None
    assert resolved["solver"]["rtol"] == 1e-6 and resolved["solver"]["max_steps"] == 16384
    assert resolved["output"]["plots"] == ["fig4"]
    # ... and it validates to the same config.
    again = write(tmp_path, out, "resolved.yaml")
    code, out2, _ = run_cli(capsys, "validate", "--print-resolved", again)
    assert code == 0 and out2 == out


def test_validate_builds_the_members(tmp_path):
    path = write(
        tmp_path,
        BASE + "sweep: {grid: {model.traction.mu_peak: [0.1, 0.8], model.mass: [1.0, 2.0, 3.0]}}\n",
    )
    data, lines = load_yaml_text(path.read_text())
    plan = validate_config(data, source=path, lines=lines)
    assert len(plan.members) == 6
    wheels = [m.config.model.module for m in plan.members]
    assert all(isinstance(w, jaxslip.SingleWheel) for w in wheels)
    assert [float(w.curve.mu_peak) for w in wheels] == [0.1, 0.1, 0.1, 0.8, 0.8, 0.8]
    assert [float(w.mass) for w in wheels] == [1.0, 2.0, 3.0] * 2
    assert plan.coord_names == {"model.traction.mu_peak": "mu_peak", "model.mass": "mass"}
    assert plan.config.solver.config == jaxslip.SolverConfig(solver="Tsit5", rtol=1e-6, atol=1e-8)


def test_zip_sweep_and_coordinate_names(tmp_path):
    # "initial_state.v" keeps its prefix: "v" is already a state variable of the data.
    text = BASE + "sweep: {zip: {model.traction.mu_peak: [0.1, 0.8], initial_state.v: [0, 1]}}\n"
    data, _ = load_yaml_text(text)
    plan = validate_config(data)
    assert len(plan.members) == 2
    assert plan.coord_names["initial_state.v"] == "initial_state.v"
    assert [m.config.initial_state.vector()[1] for m in plan.members] == [0.0, 1.0]


def test_swept_required_key_needs_no_base_value(tmp_path, capsys):
    text = BASE.replace("mu_peak: 0.3", "lambda_peak: 0.2")
    path = write(tmp_path, text + "sweep: {grid: {model.traction.mu_peak: [0.1, 0.8]}}\n")
    code, out, err = run_cli(capsys, "validate", path)
    assert code == 0, err


# --------------------------------------------------------------------------------------
# Config errors: exit status 2, one line per problem with its dotted path, no traceback


def check_problems(capsys, path, *expected):
    """Validate ``path``; each expected tuple of substrings must match one problem line."""
    code, _, err = run_cli(capsys, "validate", path)
    assert code == 2
    assert "Traceback" not in err
    lines = problem_lines(err)
    for parts in expected:
        hits = [ln for ln in lines if all(p in ln for p in parts)]
        assert len(hits) == 1, (parts, lines)
    return lines


def test_unknown_key(tmp_path, capsys):
    path = write(tmp_path, BASE.replace("mass: 2.0", "mass: 2.0\n  colour: red"))
    lines = check_problems(capsys, path, ("model.colour", "unknown key", "allowed keys: mass"))
    assert len(lines) == 1
    assert f"{path}:5:" in lines[0]  # the line where the key is written


def test_unknown_key_in_a_curve_lists_its_parameters(tmp_path, capsys):
    path = write(tmp_path, BASE.replace("mu_peak: 0.3", "mu_peek: 0.3"))
    check_problems(
        capsys,
        path,
        ("model.traction.mu_peek", "unknown key", "mu_peak", "lambda_peak"),
        ("model.traction.mu_peak", "missing required key"),
    )


def test_unknown_top_level_key(tmp_path, capsys):
    path = write(tmp_path, BASE + "solvr: {}\n")
    check_problems(capsys, path, ("solvr", "unknown key", "solver", "sweep"))


def test_wrong_type(tmp_path, capsys):
    path = write(
        tmp_path, BASE.replace("mass: 2.0", "mass: heavy").replace("n_save: 11", "n_save: 11.5")
    )
    check_problems(
        capsys,
        path,
        ("model.mass", "must be a finite number > 0 kg", "'heavy'"),
        ("time.n_save", "must be an integer >= 2", "11.5"),
    )


def test_wrong_type_of_section(tmp_path, capsys):
    path = write(tmp_path, BASE.replace("time: {t0: 0.0, t1: 1.0, n_save: 11}", "time: 5"))
    check_problems(capsys, path, ("time", "must be a mapping", "t0, t1, n_save"))


def test_negative_time(tmp_path, capsys):
    path = write(tmp_path, BASE.replace("t0: 0.0", "t0: -1.0"))
    check_problems(capsys, path, ("time.t0", "must be a finite number >= 0 s", "-1.0"))


def test_end_before_start(tmp_path, capsys):
    path = write(tmp_path, BASE.replace("t0: 0.0", "t0: 2.0"))
    check_problems(capsys, path, ("time.t1", "must be > t0 = 2 s"))


@pytest.mark.parametrize("value, shown", [(".nan", "nan"), (".inf", "inf"), ("-.inf", "-inf")])
def test_nan_and_inf(tmp_path, capsys, value, shown):
    path = write(tmp_path, BASE.replace("mu_peak: 0.3", f"mu_peak: {value}"))
    check_problems(capsys, path, ("model.traction.mu_peak", "must be a finite number", shown))


def test_unknown_model_names(tmp_path, capsys):
    text = BASE.replace("piecewise_linear", "piecewise_linaer").replace("trapezoid", "trapez")
    path = write(tmp_path, text)
    check_problems(
        capsys,
        path,
        ("model.traction.model", "unknown traction curve 'piecewise_linaer'", "magic_formula"),
        ("model.torque.signal", "unknown signal 'trapez'", "trapezoid", "sampled"),
    )


def test_unknown_experiment_kind(tmp_path, capsys):
    path = write(tmp_path, BASE.replace("experiment: single_wheel", "experiment: tricycle"))
    check_problems(
        capsys, path, ("experiment", "unknown experiment kind 'tricycle'", "single_wheel")
    )


def test_unknown_solver_maps_to_solver_name(tmp_path, capsys):
    path = write(tmp_path, BASE.replace("name: Tsit5", "name: RK45"))
    check_problems(capsys, path, ("solver.name", "'RK45'", "Kvaerno5", "Tsit5"))


def test_constant_step_solver_needs_dt0(tmp_path, capsys):
    path = write(tmp_path, BASE.replace("name: Tsit5", "name: Euler"))
    check_problems(capsys, path, ("solver.dt0", "required", "Euler"))


def test_module_check_errors_map_to_their_field(tmp_path, capsys):
    # Range checks of the library modules' __check_init__, located at their fields.
    text = BASE.replace("mu_peak: 0.3", "mu_peak: 0.3, lambda_peak: 1.5").replace(
        "t_rise: 0.2", "t_rise: 0.0"
    )
    path = write(tmp_path, text)
    check_problems(
        capsys,
        path,
        ("model.traction.lambda_peak", "must lie in (0.0, 1.0)", "1.5"),
        ("model.torque.t_rise", "must be finite and > 0", "0.0"),
    )


def test_unknown_sweep_path(tmp_path, capsys):
    path = write(tmp_path, BASE + "sweep: {grid: {model.traction.mu_peek: [0.1, 0.2]}}\n")
    check_problems(
        capsys,
        path,
        (
            "sweep.grid['model.traction.mu_peek']",
            "unknown sweep path",
            "allowed keys: model, mu_peak",
        ),
    )


def test_sweep_path_outside_sweepable_sections(tmp_path, capsys):
    path = write(tmp_path, BASE + "sweep: {grid: {time.t1: [1.0, 2.0]}}\n")
    check_problems(
        capsys, path, ("sweep.grid['time.t1']", "cannot be swept", "model, initial_state")
    )


def test_bad_sweep_values_are_located_at_the_value(tmp_path, capsys):
    path = write(tmp_path, BASE + "sweep: {grid: {model.traction.mu_peak: [0.1, -0.3, .nan]}}\n")
    check_problems(
        capsys,
        path,
        ("sweep.grid['model.traction.mu_peak'][1]", "must be finite and > 0", "-0.3"),
        ("sweep.grid['model.traction.mu_peak'][2]", "must be a finite number", "nan"),
    )


def test_sweep_that_changes_structure(tmp_path, capsys):
    text = BASE.replace(
        "torque: {signal: trapezoid, peak: 2.0, t_start: 0.1, t_rise: 0.2, t_hold: 0.2, "
        "t_fall: 0.2}",
        "torque: {signal: sampled, times: [0, 1], values: [0, 1]}",
    )
    path = write(tmp_path, text + "sweep: {grid: {model.torque.method: [linear, cubic]}}\n")
    check_problems(capsys, path, ("sweep", "one vmapped call", "structure"))


def test_several_problems_at_once(tmp_path, capsys):
    text = """\
    name: bad
    experiment: single_wheel
    model:
      mass: heavy
      radius: -0.3
      colour: red
      traction: {model: piecewise_linear, mu_peak: .nan}
      torque: {signal: trapezoid, peak: .inf}
    initial_state: {x: 0, v: yes}
    time: {t0: -1.0, t1: 2.0}
    solver: {name: Kvaerno55}
    sweep:
      grid: {model.traction.mu_peek: [0.1], time.t1: [1, 2]}
    output: {plots: [fig5]}
    """
    path = write(tmp_path, text)
    lines = check_problems(
        capsys,
        path,
        ("model.mass",),
        ("model.radius", "> 0 m"),
        ("model.colour", "unknown key"),
        ("model.traction.mu_peak", "nan"),
        ("model.torque.peak", "inf"),
        ("initial_state.v", "true"),
        ("time.t0", ">= 0"),
        ("solver.name", "Kvaerno55"),
        ("sweep.grid['model.traction.mu_peek']",),
        ("sweep.grid['time.t1']",),
        ("output.plots[0]", "fig5", "fig4"),
    )
    assert len(lines) == 11
    # In file order, each located at its line.
    numbers = [int(ln.split(":")[1]) for ln in lines]
    assert numbers == sorted(numbers)


def test_config_must_be_a_mapping(tmp_path, capsys):
    code, _, err = run_cli(capsys, "validate", write(tmp_path, ""))
    assert code == 2 and "empty file" in err
    code, _, err = run_cli(capsys, "validate", write(tmp_path, "- 1\n- 2\n"))
    assert code == 2 and "must be a mapping" in err


# --------------------------------------------------------------------------------------
# Sampled signals from CSV files


def sampled_config(tmp_path, csv_text, value_column="tau"):
    (tmp_path / "torque.csv").write_text(csv_text)
    torque = f"{{signal: sampled, file: torque.csv, time_column: t, value_column: {value_column}}}"
    text = BASE.replace(
        "{signal: trapezoid, peak: 2.0, t_start: 0.1, t_rise: 0.2, t_hold: 0.2, t_fall: 0.2}",
        torque,
    )
    return write(tmp_path, text)


def test_sampled_from_csv(tmp_path, capsys):
    path = sampled_config(tmp_path, "t,tau\n# a comment\n0.0,0.0\n0.5,1.5\n1.0,0.0\n")
    data, lines = load_yaml_text(path.read_text())
    plan = validate_config(data, source=path, lines=lines)
    torque = plan.members[0].config.model.module.torque
    assert isinstance(torque, jaxslip.Sampled)
    np.testing.assert_array_equal(torque.times, [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(torque.values, [0.0, 1.5, 0.0])
    # The resolved config embeds the samples, so it is self-contained.
    resolved = plan.resolved()["model"]["torque"]
    assert resolved == {
        "signal": "sampled",
        "times": [0.0, 0.5, 1.0],
        "values": [0.0, 1.5, 0.0],
        "method": "linear",
    }


@pytest.mark.parametrize(
    "csv_text, column, parts",
    [
        (
            "t,tau\n0,0\n1,1\n",
            "torque",
            ("model.torque.value_column", "no column 'torque'", "t, tau"),
        ),
        (
            "t,tau\n0,0\n0.5,nan\n",
            "tau",
            ("model.torque.file", "torque.csv:3", "row 2", "'tau'", "nan"),
        ),
        ("t,tau\n0,0\n0.5,abc\n", "tau", ("model.torque.file", "row 2", "not a number", "'abc'")),
        ("t,tau\n0,0\n0.5,1\n0.5,2\n", "tau", ("model.torque.file", "row 3", "'t'", "increase")),
        ("t,tau\n0,0\n", "tau", ("model.torque.file", "at least 2 data rows")),
    ],
)
def test_sampled_csv_errors(tmp_path, capsys, csv_text, column, parts):
    path = sampled_config(tmp_path, csv_text, column)
    check_problems(capsys, path, parts)


def test_sampled_csv_missing_file(tmp_path, capsys):
    path = sampled_config(tmp_path, "t,tau\n0,0\n1,1\n")
    (tmp_path / "torque.csv").unlink()
    check_problems(capsys, path, ("model.torque.file", "file not found", "torque.csv"))


# --------------------------------------------------------------------------------------
# Generic specs: any registered curve or signal is configurable


@pytest.mark.parametrize("name", jaxslip.TRACTION_CURVES.names())
def test_every_curve_is_configurable(name):
    cls = jaxslip.TRACTION_CURVES[name]
    spec = module_spec(cls, "model", name)
    required = {k: 0.5 for k, f in spec.model_fields.items() if f.is_required()}
    curve = spec.model_validate({"model": name, **required}).module
    assert isinstance(curve, cls)


@pytest.mark.parametrize("name", jaxslip.SIGNALS.names())
def test_every_signal_is_configurable(name):
    cls = jaxslip.SIGNALS[name]
    spec = module_spec(cls, "signal", name)
    values = {k: [0.0, 1.0] for k, f in spec.model_fields.items() if f.is_required()}
    signal = spec.model_validate({"signal": name, **values}).module
    assert isinstance(signal, cls)


def test_a_newly_registered_curve_needs_no_cli_change():
    registry = jaxslip.Registry("toy curve")

    @registry.register("toy")
    class Toy(jaxslip.AbstractTractionCurve):
        """A toy curve.

        Fields:
            gain: slope, dimensionless.
        """

        gain: jaxslip._fields.ScalarLike = jaxslip._fields.param(2.0)

        def __check_init__(self):
            jaxslip._fields.check_positive("Toy", gain=self.gain)

        def __call__(self, slip):
            return self.gain * slip

    Holder = create_model("Holder", curve=(registry_field(registry, "model"), ...))
    held = Holder.model_validate({"curve": {"model": "toy", "gain": 3.0}})
    assert isinstance(held.curve.module, Toy) and float(held.curve.module.gain) == 3.0
    assert Holder.model_fields["curve"] is not None
    spec = module_spec(Toy, "model", "toy")
    assert spec.model_fields["gain"].description == "slope, dimensionless."
    with pytest.raises(Exception, match="gain") as info:
        Holder.model_validate({"curve": {"model": "toy", "gain": -1.0}})
    assert info.value.errors()[0]["loc"] == ("curve", "gain")


# --------------------------------------------------------------------------------------
# Usage errors and help


def test_missing_config_file(tmp_path, capsys):
    code, _, err = run_cli(capsys, "validate", tmp_path / "nope.yaml")
    assert code == 2 and "config file not found" in err and "Traceback" not in err
    code, _, err = run_cli(capsys, "run", tmp_path / "nope.yaml", "--out", tmp_path / "out")
    assert code == 2 and "config file not found" in err


def test_out_dir_unusable(tmp_path, capsys):
    path = write(tmp_path, BASE)
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    code, _, err = run_cli(capsys, "run", path, "--out", blocker)
    assert code == 2 and "not a directory" in err and "Traceback" not in err
    code, _, err = run_cli(capsys, "run", path, "--out", blocker / "sub")
    assert code == 2 and "cannot create" in err


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write anywhere")
def test_out_dir_not_writable(tmp_path, capsys):
    path = write(tmp_path, BASE)
    out = tmp_path / "ro"
    out.mkdir(mode=0o500)
    code, _, err = run_cli(capsys, "run", path, "--out", out)
    assert code == 2 and "not writable" in err


def test_usage_errors(capsys):
    assert (
        run_cli(
            capsys,
        )[0]
        == 2
    )
    code, _, err = run_cli(capsys, "frobnicate")
    assert code == 2 and "invalid choice" in err
    code, _, err = run_cli(capsys, "run", "config.yaml")
    assert code == 2 and "--out" in err


def test_help(capsys):
    code, out, _ = run_cli(capsys, "--help")
    assert code == 0
    for text in ("run", "validate", "exit status", "sweep", "1e-6"):
        assert text in out
    code, out, _ = run_cli(capsys, "run", "--help")
    assert code == 0
    for text in ("--out", "--quiet", "summary.json", "trajectories.zarr", "config.resolved.yaml"):
        assert text in out
    code, out, _ = run_cli(capsys, "validate", "--help")
    assert code == 0
    assert "jaxslip list WHAT" in out  # the names live in `jaxslip list` (test_cli_list.py)
    code, out, _ = run_cli(capsys, "list", "curves")
    for name in jaxslip.TRACTION_CURVES.names():
        assert name in out
    assert "lambda_peak: " in out and "default 0.15" in out


def test_python_dash_m_jaxslip_is_the_cli(capsys, monkeypatch):
    import runpy

    monkeypatch.setattr(sys, "argv", ["jaxslip", "--version"])
    with pytest.raises(SystemExit) as e:
        runpy.run_module("jaxslip", run_name="__main__")
    assert e.value.code == 0
    assert "jaxslip" in capsys.readouterr().out


def test_package_ships_its_license_and_type_marker():
    from pathlib import Path

    assert (Path(jaxslip.__file__).parent / "py.typed").is_file()  # package data
    assert (Path(__file__).parents[1] / "LICENSE").read_text().startswith("MIT License")


def test_console_script_validate_subprocess(tmp_path):
    path = write(tmp_path, BASE.replace("mass: 2.0", "mass: -2.0"))
    exe = os.path.join(os.path.dirname(sys.executable), "jaxslip")
    cmd = [exe] if os.path.exists(exe) else [sys.executable, "-m", "jaxslip.cli.main"]
    proc = subprocess.run(
        [*cmd, "validate", str(path)], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2
    assert "model.mass: must be a finite number > 0 kg, got -2.0" in proc.stderr
    assert "Traceback" not in proc.stderr
