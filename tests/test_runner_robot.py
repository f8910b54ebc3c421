"""``jaxslip run`` of the robot experiment: config errors, outputs, resume, failures.

The runs are short (t1 = 2 s, 21 saves) and share one solver set-up and chunk size, so
most of them reuse one compiled chunk solve (the builder carries the config's numbers as
array inputs, not constants).
"""

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import xarray as xr

import jaxslip
from jaxslip.cli import main
from jaxslip.cli.experiments import robot
from jaxslip.cli.plan import validate_config
from jaxslip.cli.yaml_loader import load_yaml
from jaxslip.io.store import RESOLVED, SUMMARY, TRAJECTORIES

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

# Table I in miniature: three members (zip), kv = 2 sqrt(kp), 2 s of the first lap.
TABLE1 = """\
name: table1_test
experiment: robot
model:
  traction: {model: piecewise_linear, mu_peak: 0.8}
controller: {law: model_based, kp: 2.0, kv: null}
reference: {path: circle, radius: 2.0, period: 20.0}
initial_state: {start: rest}
compare:
  table: table1
  source: Balakrishna & Ghosal (1995), Table I
  paper: {max_radial_error_m: [0.15, 0.58, 1.71]}
time: {t1: 2.0, n_save: 21}
solver: {max_steps: 400}
sweep:
  zip:
    model.traction.mu_peak: [0.80, 0.20, 0.08]
    controller.kp: [2.0, 1.0, 2.0]
  chunk_size: 2
output: {plots: [xy_time, paths, error_dynamics], dpi: 40}
"""

# A 2 x 2 grid in 2 chunks (for resuming and the heatmap).
GRID = """\
name: grid_test
experiment: robot
model:
  traction: {model: piecewise_linear, mu_peak: 0.8}
controller: {law: model_based, kp: 2.0}
reference: {path: circle, radius: 2.0, period: 20.0}
time: {t1: 2.0, n_save: 21}
solver: {max_steps: 400}
sweep:
  grid:
    model.traction.mu_peak: [0.8, 0.2]
    controller.kp: [1.0, 2.0]
  chunk_size: 2
output: {dpi: 40}
"""


def write(tmp_path, text, name="config.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def run_quiet(config, out):
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(["run", str(config), "--out", str(out), "--quiet"])
    return code, err.getvalue()


def summary(out):
    return json.loads((out / SUMMARY).read_text())


def validate_errors(capsys, tmp_path, text):
    code = main(["validate", str(write(tmp_path, text, "bad.yaml"))])
    err = capsys.readouterr().err
    assert code == 2, err
    return err


# --------------------------------------------------------------------------- config errors


BAD = """\
name: bad
experiment: robot
model:
  masss: 3
  mass: -1
  wheel_loads: [1, 2]
  traction: {model: piecewise_linear, mu_peak: .nan}
controller: {law: model_based, kp: [1, 2], kv: "x"}
reference: {path: circle, periodd: 3}
initial_state: {start: moving, offset: [0, 0, .inf]}
time: {t1: 2}
solver: {rtol: -1}
sweep:
  grid: {time.t1: [1, 2]}
  chunk_size: 0
output: {keep_trajectories: 3}
compare: {table: members, paper: {max_err: [1]}}
"""


def test_config_errors_are_located(capsys, tmp_path):
    err = validate_errors(capsys, tmp_path, BAD)
    for path, text in [
        ("model.masss", "unknown key 'masss'; allowed keys: plant, L, radius, mass"),
        ("model.mass", "must be a finite number > 0 kg, got -1"),
        ("model.wheel_loads", "list of 3 finite numbers (>= 0 N), got a list of 2"),
        ("model.traction.mu_peak", "got nan"),
        ("controller.kp", "or a list of 3 such numbers (x, y, psi), got a list of 2"),
        ("controller.kv", "got 'x'"),
        ("reference.periodd", "allowed keys: path, radius, center, period"),
        ("initial_state.start", "allowed: rest, on_reference"),
        ("initial_state.offset[2]", "got inf"),
        ("solver.rtol", "must be a finite number > 0, got -1"),
        ("sweep.grid['time.t1']", "'time' cannot be swept"),
        ("sweep.chunk_size", "must be an integer >= 1"),
        ("output.keep_trajectories", "must be true, false or null, got 3"),
        ("compare.table", "a key summary.json already has"),
        ("compare.paper.max_err", "unknown metric 'max_err'; allowed: max_radial_error_m"),
    ]:
        assert f"{path}: " in err and text in err, (path, err)
    assert "Traceback" not in err


def test_config_errors_after_the_sections(capsys, tmp_path):
    """Problems that show up once the sections are valid: law/gain, values, plots."""
    err = validate_errors(
        capsys,
        tmp_path,
        """\
        name: bad
        experiment: robot
        model: {traction: {model: piecewise_linear, mu_peak: 0.5}}
        controller: {law: model_based, kp: 2, ki: 0.1}
        reference: {path: circle, radius: -2}
        time: {t1: 2}
        output: {plots: [nope]}
        """,
    )
    assert "controller.ki: must be null for law model_based" in err
    assert "reference.radius: must be finite and > 0, got -2.0" in err
    assert "output.plots[0]: unknown plot 'nope'" in err


def test_sweep_and_plot_errors(capsys, tmp_path):
    err = validate_errors(
        capsys,
        tmp_path,
        """\
        name: bad
        experiment: robot
        model: {traction: {model: piecewise_linear, mu_peak: 0.5}}
        controller: {law: pid, kp: 2}
        reference: {path: line}
        time: {t1: 2}
        sweep:
          zip: {model.plant: [slip, ideal], controller.kp: [1, 2]}
        output: {plots: [heatmap, error_dynamics]}
        compare: {paper: {rms_tracking_error_m: [1, 2, 3]}}
        """,
    )
    assert "sweep.zip['model.plant'][0]: must be a number, got 'slip'" in err
    assert "output.plots[0]: heatmap needs a sweep with exactly two grid axes" in err
    assert "output.plots[1]: error_dynamics needs controller.law: model_based" in err
    assert "compare.paper.rms_tracking_error_m: has 3 values but the run has 2 members" in err


def test_swept_value_errors_point_at_the_value(capsys, tmp_path):
    err = validate_errors(
        capsys,
        tmp_path,
        """\
        name: bad
        experiment: robot
        model: {traction: {model: piecewise_linear, mu_peak: 0.5}}
        controller: {law: model_based, kp: 2}
        reference: {path: circle}
        time: {t1: 2}
        sweep: {grid: {controller.kp: [1, -1], reference.period: [10, .nan]}}
        """,
    )
    assert "sweep.grid['controller.kp'][1]: must be a finite number > 0" in err
    assert "sweep.grid['reference.period'][1]: must be finite and > 0, got nan" in err


def test_defaults_and_default_plots(tmp_path):
    """Rodas5/gauss_jordan by default (also for a partial solver section); default plots only
    where they apply."""
    raw, lines = load_yaml(
        write(
            tmp_path,
            """\
            name: pid
            experiment: robot
            model: {traction: {model: piecewise_linear, mu_peak: 0.8}}
            controller: {law: pid, kp: 15, ki: 0.1}
            reference: {path: line, velocity: [0.5, 0.0]}
            time: {t1: 2}
            solver: {rtol: 1e-7}
            """,
        )
    )
    plan = validate_config(raw, lines=lines)
    plan.experiment.prepare(plan)
    cfg = plan.config
    assert (cfg.solver.name, cfg.solver.linear_solver, cfg.solver.rtol) == (
        "Rodas5",
        "gauss_jordan",
        1e-7,
    )
    assert cfg.solver.atol == 1e-8
    assert cfg.output.plots == ["xy_time", "paths"]  # no error dynamics (PID), no heatmap
    ctrl = cfg.controller.module
    assert isinstance(ctrl, jaxslip.CartesianPID)
    np.testing.assert_allclose(ctrl.kv, 2.0 * np.sqrt(15.0))


def test_builder_matches_the_validated_members(tmp_path, allclose):
    """The traced builder constructs what validation built for every member, derived
    values included (kv = 2 sqrt(kp) follows a swept kp)."""
    raw, lines = load_yaml(write(tmp_path, TABLE1))
    plan = validate_config(raw, lines=lines)
    prepared = plan.experiment.prepare(plan)
    params = prepared.grid.members()
    for k, member in enumerate(plan.members):
        c = member.config
        expected = jaxslip.ClosedLoop(c.model.module, c.controller.module, c.reference.module)
        got = prepared.builder.model({n: v[k] for n, v in params.items()})
        assert allclose(got, expected, rtol=1e-15, atol=0.0)
        np.testing.assert_allclose(got.controller.kv, 2.0 * np.sqrt(member.values["controller.kp"]))


# --------------------------------------------------------------------------- a run


@pytest.fixture(scope="module")
def table1_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("table1")
    out = tmp / "out"
    code, err = run_quiet(write(tmp, TABLE1), out)
    return out, code, err


@pytest.mark.slow
def test_a_run_computes_nothing_in_float32_outside_the_tests_x64(tmp_path):
    # The tests run with jax_enable_x64; a user's process does not. kv = 2 sqrt(kp) of
    # the error-dynamics outputs was traced in float32 there (JAX warns on truncation).
    cfg = write(tmp_path, TABLE1.replace("[xy_time, paths, error_dynamics]", "[]"))
    env = {**os.environ, "JAX_ENABLE_X64": "0"}
    p = subprocess.run(
        [sys.executable, "-W", "error::UserWarning", "-m", "jaxslip", "run", str(cfg),
         "--out", str(tmp_path / "out"), "--quiet", "--no-cache", "--debug"],
        capture_output=True, text=True, env=env, timeout=300,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr[-3000:]


def test_run_writes_every_output(table1_run):
    out, code, err = table1_run
    assert code == 0, err
    assert err == ""
    for f in (RESOLVED, SUMMARY, "xy_time.png", "paths.png", "error_dynamics.png"):
        assert (out / f).is_file(), f
    for f in ("xy_time.png", "paths.png", "error_dynamics.png"):
        assert (out / f).read_bytes()[:8] == PNG_MAGIC
    assert (out / robot.SWEEP_STORE / "zarr.json").is_file()
    assert (out / TRAJECTORIES).is_dir()
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == []


def test_summary_and_table1(table1_run):
    out, _, _ = table1_run
    s = summary(out)
    assert s["status"] == "success" and s["n_members"] == 3 and s["failures"] == []
    run = s["sweep_run"]
    assert (run["chunk_size"], run["n_chunks"], run["chunks_computed"]) == (2, 2, 2)
    assert run["keep_trajectories"] is True and run["members_as"] == "MemberList"
    store = xr.open_zarr(out / robot.SWEEP_STORE, consolidated=False)
    assert store["done"].values.all()
    for k, m in enumerate(s["members"]):
        assert m["status"] == "successful" and m["num_steps"] > 0
        assert set(m["metrics"]) == set(robot.METRIC_DEFINITIONS)
        assert m["metrics"]["max_radial_error_m"] == store["max_radial_error_m"].values[k]
        kp = m["parameters"]["kp"]
        assert m["effective_parameters"]["kv"] == pytest.approx(2.0 * np.sqrt(kp), rel=1e-15)
        ed = m["error_dynamics"]
        assert set(ed) == set(jaxslip.control.analysis.ERROR_DYNAMICS_FIGURES)
        assert ed["max_lyapunov_bound"] > 0 and 0.0 <= ed["fraction_negative_margin"] <= 1.0
    table = s["table1"]
    assert [(r["mu_peak"], r["kp"]) for r in table] == [(0.8, 2.0), (0.2, 1.0), (0.08, 2.0)]
    assert [r["paper_max_radial_error_m"] for r in table] == [0.15, 0.58, 1.71]
    for r, m in zip(table, s["members"], strict=True):
        assert r["max_radial_error_m"] == m["metrics"]["max_radial_error_m"] > 0
        assert r["kv"] == pytest.approx(2.0 * np.sqrt(r["kp"]))
    assert s["compare"]["table"] == "table1" and "Table I" in s["compare"]["source"]


def test_trajectories_dataset(table1_run):
    out, _, _ = table1_run
    ds = xr.open_zarr(out / TRAJECTORIES)
    assert dict(ds.sizes) == {"member": 3, "time": 21}
    np.testing.assert_allclose(ds["time"].values, np.linspace(0.0, 2.0, 21))
    np.testing.assert_array_equal(ds["mu_peak"].values, [0.8, 0.2, 0.08])
    assert ds["mu_peak"].attrs["config_path"] == "model.traction.mu_peak"
    for name in ("X", "Y", "psi", "thetadot3", "slip1", "tau2", "x_ref", "radial_error",
                 "lyapunov_bound", "error_norm", "traction_margin1"):  # fmt: skip
        assert ds[name].dims == ("member", "time") and np.isfinite(ds[name].values).all(), name
    # At rest at the reference's start (2, 0), moving off counter-clockwise.
    np.testing.assert_allclose(ds["X"].values[:, 0], 2.0)
    np.testing.assert_allclose(ds["Y"].values[:, 0], 0.0, atol=1e-15)
    np.testing.assert_allclose(
        ds["max_radial_error_m"].values, ds["radial_error"].values.max(axis=1), rtol=1e-12
    )
    store = xr.open_zarr(out / robot.SWEEP_STORE, consolidated=False)
    np.testing.assert_array_equal(ds["X"].values, store["ys"].values[..., 0])


# --------------------------------------------------------------------------- resume


_KILLABLE = """\
import sys, time
import jaxslip.simulation.sweeps as sweeps

_write = sweeps._write_chunk

def write_then_hang(ds, path, i, lo, hi, part):
    if i >= 1:  # chunk 0 is on disk, done flag included: wait to be killed
        time.sleep(600)
    _write(ds, path, i, lo, hi, part)

sweeps._write_chunk = write_then_hang
from jaxslip.cli import main
sys.exit(main(["run", sys.argv[1], "--out", sys.argv[2], "--quiet"]))
"""


def done_flags(store):
    try:
        return xr.open_zarr(store, consolidated=False)["done"].values
    except Exception:  # not created yet, or being written
        return None


@pytest.mark.slow
def test_resume_after_sigkill(tmp_path):
    config = write(tmp_path, GRID)
    out = tmp_path / "killed"
    script = write(tmp_path, _KILLABLE, "killable.py")
    proc = subprocess.Popen(
        [sys.executable, str(script), str(config), str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )
    try:
        deadline = time.monotonic() + 300
        while True:
            flags = done_flags(out / robot.SWEEP_STORE)
            if flags is not None and flags[0]:
                break
            if proc.poll() is not None:
                pytest.fail(f"the run ended early ({proc.returncode}): {proc.stderr.read()}")
            if time.monotonic() > deadline:
                pytest.fail("chunk 0 was never marked done")
            time.sleep(0.1)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    np.testing.assert_array_equal(done_flags(out / robot.SWEEP_STORE), [True, False])
    assert not (out / SUMMARY).exists()

    # Rerun on the same folder: only the unfinished chunk is computed.
    code, err = run_quiet(config, out)
    assert code == 0, err
    run = summary(out)["sweep_run"]
    assert (run["n_chunks"], run["chunks_computed"], run["chunks_resumed"]) == (2, 1, 1)

    # ... and the result is that of an uninterrupted run.
    fresh = tmp_path / "fresh"
    code, err = run_quiet(config, fresh)
    assert code == 0, err
    assert summary(fresh)["sweep_run"]["chunks_computed"] == 2
    for name in (robot.SWEEP_STORE, TRAJECTORIES):
        a = xr.open_zarr(out / name, consolidated=False).load()
        b = xr.open_zarr(fresh / name, consolidated=False).load()
        assert set(a.data_vars) == set(b.data_vars)
        for v in a.data_vars:
            np.testing.assert_array_equal(a[v].values, b[v].values, err_msg=f"{name}: {v}")
    assert summary(out)["members"] == summary(fresh)["members"]
    assert (out / "heatmap.png").read_bytes()[:8] == PNG_MAGIC  # a 2-D grid

    # The same folder with a different config is refused before anything is written.
    before = (out / RESOLVED).read_text()
    other = write(tmp_path, GRID.replace("t1: 2.0", "t1: 3.0"), "other.yaml")
    code, err = run_quiet(other, out)
    assert code == 2
    assert "belongs to a different config (differs in: time.t1)" in err
    assert (out / RESOLVED).read_text() == before


# --------------------------------------------------------------------------- failures

FAILING = """\
name: failing_test
experiment: robot
model:
  traction: {model: piecewise_linear, mu_peak: 0.8}
controller: {law: model_based, kp: 2.0}
reference: {path: circle, radius: 2.0, period: PERIOD}
time: {t1: 2.0, n_save: 21}
solver: {max_steps: 400}
SWEEP
output: {plots: [xy_time, paths, error_dynamics], dpi: 40}
"""


@pytest.mark.slow  # 36 s (four CLI runs); by default a failed member is reported by the CLI in
# test_runner_single_wheel::test_partial_failure and isolated in test_simulate
def test_failed_member_is_flagged_and_others_unaffected(tmp_path):
    """A member whose solve fails (a reference lapping every millisecond exhausts the
    step budget; an absurd gain such as kp = 1e12 does not: Rodas5 is L-stable) is
    reported with its index and diffrax result; the member sharing its chunk and the
    others have the metrics they have when run alone."""
    swept = FAILING.replace("PERIOD", "20.0").replace(
        "SWEEP", "sweep:\n  zip: {reference.period: [20.0, 0.001, 10.0]}\n  chunk_size: 2"
    )
    out = tmp_path / "sweep"
    code, err = run_quiet(write(tmp_path, swept), out)
    assert code == 1
    assert "member 1 (period = 0.001) failed: max_steps_reached" in err
    s = summary(out)
    assert s["status"] == "partial" and s["n_failed"] == 1
    (failure,) = s["failures"]
    assert failure["member"] == 1 and failure["status"] == "max_steps_reached"
    assert "maximum number of solver steps" in failure["message"]
    bad = s["members"][1]
    assert not bad["ok"] and bad["status"] == "max_steps_reached" and bad["num_steps"] == 400
    assert all(v is None for v in bad["metrics"].values())
    assert all(v is None for v in bad["error_dynamics"].values())
    ds = xr.open_zarr(out / TRAJECTORIES)
    assert np.isnan(ds["X"].values[1]).all() and np.isnan(ds["max_radial_error_m"].values[1])
    assert list(ds["status"].values) == [0, int(ds["status"].values[1]), 0]
    assert "max_steps_reached" in ds["status"].attrs["flag_meanings"]
    assert s["files"]["plots"] == ["xy_time.png", "paths.png", "error_dynamics.png"]

    for k, period in ((0, "20.0"), (2, "10.0")):
        alone = FAILING.replace("PERIOD", period).replace("SWEEP", "")
        out_k = tmp_path / f"alone{k}"
        code, err = run_quiet(write(tmp_path, alone, f"alone{k}.yaml"), out_k)
        assert code == 0, err
        s_k = summary(out_k)
        assert s_k["sweep_run"]["chunks_computed"] == 1  # one member, same path
        ours, theirs = s["members"][k]["metrics"], s_k["members"][0]["metrics"]
        assert ours.keys() == theirs.keys()
        for name in ours:
            assert ours[name] == pytest.approx(theirs[name], rel=1e-10, abs=1e-14), name
        assert s["members"][k]["num_steps"] == s_k["members"][0]["num_steps"]


def test_start_states(tmp_path):
    """speed_fraction 1 is start: on_reference; offsets add to the pose; it can be swept."""

    def y0(init, sweep=""):
        text = TABLE1.split("initial_state:")[0] + f"initial_state: {init}\n"
        text += "time: {t1: 2.0}\n" + sweep
        raw, lines = load_yaml(write(tmp_path, text))
        plan = validate_config(raw, lines=lines)
        prepared = plan.experiment.prepare(plan)
        params = prepared.grid.members()
        with jaxslip.float64_mode():
            return [
                np.asarray(prepared.builder({n: v[k] for n, v in params.items()})[1])
                for k in range(len(plan.members))
            ]

    (moving,) = y0("{start: on_reference}")
    (same,) = y0("{start: rest, speed_fraction: 1.0}")
    np.testing.assert_array_equal(moving, same)
    speed = 2.0 * np.pi * 2.0 / 20.0
    np.testing.assert_allclose(moving[:6], [2.0, 0.0, 0.0, 0.0, speed, 0.0], atol=1e-15)
    (shifted,) = y0("{start: rest, offset: [0.1, -0.2, 0.05]}")
    np.testing.assert_allclose(shifted[:6], [2.1, -0.2, 0.05, 0, 0, 0], atol=1e-15)
    half, full = y0("{}", "sweep: {grid: {initial_state.speed_fraction: [0.5, 1.0]}}\n")
    np.testing.assert_allclose(half[3:6], 0.5 * full[3:6], rtol=1e-15)
    np.testing.assert_allclose(full, moving, rtol=1e-15)
