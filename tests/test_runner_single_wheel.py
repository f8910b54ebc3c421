"""``jaxslip run`` of the single-wheel experiment: outputs, their contents, failures."""

import contextlib
import io
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import xarray as xr

import jaxslip
from jaxslip.cli import main
from jaxslip.cli.experiments import single_wheel
from jaxslip.io import store
from jaxslip.io.store import RESOLVED, SUMMARY, TRAJECTORIES
from jaxslip.simulation.metrics import WHEEL_METRIC_DEFINITIONS

# Short and coarse, with an explicit solver: cheap to compile and to solve.
CONFIG = """\
name: runner_test
experiment: single_wheel
model:
  mass: 2.0
  radius: 0.3
  traction: {model: piecewise_linear, mu_peak: 0.3}
  torque: {signal: trapezoid, peak: 2.0, t_start: 0.1, t_rise: 0.2, t_hold: 0.2, t_fall: 0.2}
time: {t0: 0.0, t1: 1.0, n_save: 11}
solver: {name: Tsit5, rtol: 1e-6, atol: 1e-8, max_steps: 4096}
sweep:
  grid: {model.traction.mu_peak: [0.1, 0.8]}
output: {plots: [fig4], dpi: 40}
"""
MU = [0.1, 0.8]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def write(tmp_path, text=CONFIG, name="config.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def temp_leftovers(out):
    return [p.name for p in out.iterdir() if p.name.startswith(".")]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """One quiet run shared by the tests that only read its outputs."""
    tmp = tmp_path_factory.mktemp("run")
    out = tmp / "out"
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(["run", str(write(tmp)), "--out", str(out), "--quiet"])
    return out, code, err.getvalue()


def test_run_writes_every_output(run_dir):
    out, code, err = run_dir
    assert code == 0, err
    assert err == ""  # --quiet
    assert (out / RESOLVED).is_file() and (out / SUMMARY).is_file()
    assert (out / TRAJECTORIES).is_dir()
    assert (out / "fig4.png").read_bytes()[:8] == PNG_MAGIC
    assert temp_leftovers(out) == []


def test_trajectories_zarr(run_dir):
    out, _, _ = run_dir
    ds = xr.open_zarr(out / TRAJECTORIES)
    assert dict(ds.sizes) == {"member": 2, "time": 11}
    np.testing.assert_allclose(ds["time"].values, np.linspace(0.0, 1.0, 11))
    np.testing.assert_array_equal(ds["mu_peak"].values, MU)
    assert ds["mu_peak"].attrs["config_path"] == "model.traction.mu_peak"
    for name in (
        "x",
        "v",
        "theta",
        "thetadot",
        "slip",
        "mu",
        "traction_force",
        "torque",
        "v_over_r",
    ):
        assert ds[name].dims == ("member", "time"), name
        assert np.all(np.isfinite(ds[name].values)), name
    assert ds["v"].attrs["units"] == "m/s" and ds["traction_force"].attrs["units"] == "N"
    assert ds["status"].dims == ("member",)
    np.testing.assert_array_equal(ds["status"].values, [0, 0])
    assert ds["status"].attrs["flag_meanings"] == "successful"
    assert ds.attrs["status"] == "success" and "mu_peak" in ds.attrs["config_yaml"]


def test_trajectories_match_the_library(run_dir):
    out, _, _ = run_dir
    ds = xr.open_zarr(out / TRAJECTORIES)
    torque = jaxslip.Trapezoid(peak=2.0, t_start=0.1, t_rise=0.2, t_hold=0.2, t_fall=0.2)
    wheels = [
        jaxslip.SingleWheel(curve=jaxslip.PiecewiseLinear(mu_peak=mu), torque=torque) for mu in MU
    ]
    sol = jaxslip.simulate_batch(
        jaxslip.stack_models(wheels),
        np.zeros(4),
        t1=1.0,
        n_save=11,
        config=jaxslip.SolverConfig(solver="Tsit5", rtol=1e-6, atol=1e-8, max_steps=4096),
    )
    for i, name in enumerate(sol.state_names):
        np.testing.assert_allclose(ds[name].values, np.asarray(sol.ys[..., i]), rtol=1e-12)
    for k, wheel in enumerate(wheels):
        with jaxslip.float64_mode():
            outs = wheel.evaluate_outputs(sol.ts[k], sol.ys[k])
        for name, values in outs.items():
            np.testing.assert_allclose(ds[name].values[k], np.asarray(values), rtol=1e-12)


def test_summary(run_dir):
    out, _, _ = run_dir
    summary = json.loads((out / SUMMARY).read_text())
    assert summary["status"] == "success" and summary["n_failed"] == 0
    for pkg in ("jaxslip", "jax", "diffrax", "equinox", "numpy", "python"):
        assert summary["versions"][pkg], pkg
    assert summary["sweep"] == {"mu_peak": {"path": "model.traction.mu_peak", "values": MU}}
    assert summary["files"]["plots"] == ["fig4.png"] and summary["plots_error"] is None
    assert summary["wall_time_s"]["solve"] > 0 and summary["wall_time_s"]["total"] > 0
    assert "save grid" in summary["metric_definitions"]["time_beyond_peak_s"]
    assert summary["time"]["dt_s"] == pytest.approx(0.1)
    members = summary["members"]
    assert [m["parameters"] for m in members] == [{"mu_peak": mu} for mu in MU]
    assert [m["status"] for m in members] == ["successful"] * 2
    assert all(m["ok"] and m["num_steps"] > 0 for m in members)
    assert members[0]["effective_parameters"]["inertia_kg_m2"] == pytest.approx(0.09)
    assert members[0]["effective_parameters"]["normal_load_N"] == pytest.approx(2 * 9.80665)
    assert set(members[0]["metrics"]) == set(WHEEL_METRIC_DEFINITIONS)


def test_summary_metrics_match_the_data(run_dir):
    out, _, _ = run_dir
    ds = xr.open_zarr(out / TRAJECTORIES).load()
    members = json.loads((out / SUMMARY).read_text())["members"]
    t = ds["time"].values
    for k, member in enumerate(members):
        m = member["metrics"]
        slip = ds["slip"].values[k]
        thetadot, v = ds["thetadot"].values[k], ds["v"].values[k]
        assert m["peak_abs_slip"] == pytest.approx(np.abs(slip).max(), rel=1e-12)
        assert m["final_v_over_r_thetadot"] == pytest.approx(v[-1] / (0.3 * thetadot[-1]))
        deviation = np.abs(thetadot - v / 0.3).max()
        assert m["max_deviation_from_rolling_rad_s"] == pytest.approx(deviation)
        beyond = np.abs(slip) > 0.15
        assert m["time_beyond_peak_s"] == pytest.approx(np.trapezoid(beyond.astype(float), t))
        assert m["curve_peak_slip"] == pytest.approx(0.15)
    # Low adhesion slips past the peak, high adhesion does not.
    assert members[0]["metrics"]["time_beyond_peak_s"] > 0
    assert members[1]["metrics"]["time_beyond_peak_s"] == 0


def test_resolved_config_runs_as_is(run_dir, capsys):
    out, _, _ = run_dir
    assert main(["validate", str(out / RESOLVED)]) == 0
    assert "2 members" in capsys.readouterr().out


def test_plot_failure_loses_nothing(tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "fig4.png").write_bytes(b"stale plot of an earlier run")

    def broken(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(single_wheel, "plot_fig4", broken)
    code = main(["run", str(write(tmp_path)), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 1
    assert "boom" in err and "Traceback" not in err
    # Stage messages with timings (not --quiet).
    assert "solving 2 members in one vmapped call" in err and "done in" in err
    summary = json.loads((out / SUMMARY).read_text())
    assert summary["status"] == "success"
    assert "RuntimeError: boom" in summary["plots_error"]
    assert summary["files"]["plots"] == []
    ds = xr.open_zarr(out / TRAJECTORIES)
    assert np.all(np.isfinite(ds["x"].values))
    assert (out / RESOLVED).is_file()
    assert not (out / "fig4.png").exists()  # neither a stale nor a half-written plot
    assert temp_leftovers(out) == []


def test_partial_failure(tmp_path, capsys):
    # With 40 steps the driven member runs out of steps, the unforced one does not.
    text = CONFIG.replace("max_steps: 4096", "max_steps: 40").replace(
        "grid: {model.traction.mu_peak: [0.1, 0.8]}", "grid: {model.torque.peak: [2.0, 0.0]}"
    )
    out = tmp_path / "out"
    code = main(["run", str(write(tmp_path, text)), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 1
    assert "member 0 (peak = 2) failed: max_steps_reached" in err
    summary = json.loads((out / SUMMARY).read_text())
    assert summary["status"] == "partial" and summary["n_failed"] == 1
    assert [m["status"] for m in summary["members"]] == ["max_steps_reached", "successful"]
    assert summary["failures"][0]["member"] == 0
    assert "max_steps" in summary["failures"][0]["message"]
    assert summary["members"][0]["metrics"]["peak_abs_slip"] is None
    ds = xr.open_zarr(out / TRAJECTORIES)
    np.testing.assert_array_equal(ds["status"].values, [1, 0])
    assert "max_steps_reached" in ds["status"].attrs["flag_meanings"]
    assert np.all(np.isnan(ds["x"].values[0])) and np.all(np.isfinite(ds["x"].values[1]))
    # The input torque is known even for the failed member.
    assert ds["torque"].values[0].max() == pytest.approx(2.0)
    assert (out / "fig4.png").is_file()  # plots are still drawn


def test_atomic_summary_keeps_the_old_file_on_failure(tmp_path, monkeypatch):
    path = tmp_path / SUMMARY
    path.write_text('{"old": true}')

    def failing_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(store.os, "replace", failing_replace)
    with pytest.raises(OSError, match="disk full"):
        store.atomic_write_json(path, {"new": True})
    assert json.loads(path.read_text()) == {"old": True}
    assert [p.name for p in tmp_path.iterdir()] == [SUMMARY]  # no temporary file left


def test_atomic_write_goes_through_a_temporary_file_in_the_same_folder(tmp_path, monkeypatch):
    calls = []
    real_replace = os.replace

    def recording_replace(src, dst):
        calls.append((src, dst))
        real_replace(src, dst)

    monkeypatch.setattr(store.os, "replace", recording_replace)
    store.atomic_write_json(tmp_path / SUMMARY, {"x": float("nan"), "y": np.float64(2.0)})
    ((src, dst),) = calls
    assert os.path.dirname(src) == str(tmp_path) and dst == tmp_path / SUMMARY
    assert json.loads((tmp_path / SUMMARY).read_text()) == {"x": None, "y": 2.0}


@pytest.mark.slow  # 19 s (a new process imports and traces everything again); by default
# the console script is run in a subprocess by test_cli's validate test and `run` in process
# by run_dir here
def test_console_script_run_subprocess(tmp_path):
    exe = os.path.join(os.path.dirname(sys.executable), "jaxslip")
    cmd = [exe] if os.path.exists(exe) else [sys.executable, "-m", "jaxslip.cli.main"]
    # The module's config: the subprocess finds the programs that run_dir compiled in JAX's
    # persistent cache (the suite's cache folder, passed on through JAX_* variables).
    out = tmp_path / "out"
    proc = subprocess.run(
        [*cmd, "run", str(write(tmp_path)), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr and "success: 2/2 members solved" in proc.stderr
    summary = json.loads((out / SUMMARY).read_text())
    assert summary["status"] == "success" and summary["files"]["plots"] == ["fig4.png"]
    assert xr.open_zarr(out / TRAJECTORIES).sizes["time"] == 11


def test_a_run_is_read_back_with_the_library(run_dir):
    out, _, _ = run_dir
    res = jaxslip.io.open_results(out)
    assert res.status == "success" and [m["label"] for m in res.members] == [
        m["label"] for m in json.loads((out / SUMMARY).read_text())["members"]
    ]
    assert res.failures == []
    assert res.config["model"]["traction"]["mu_peak"] == 0.3  # the resolved config
    ds = res.dataset
    assert ds["v"].attrs["units"] == "m/s"
    np.testing.assert_array_equal(ds["mu_peak"].values, MU)
    table = res.metrics()
    assert list(table.index) == [0, 1] and list(table["mu_peak"]) == MU


@pytest.mark.parametrize("fmt, magic", [("svg", b"<?xml"), ("pdf", b"%PDF")])
def test_plots_as_vector_files(tmp_path, fmt, magic):
    cfg = CONFIG.replace(
        "output: {plots: [fig4], dpi: 40}", f"output: {{plots: [fig4], format: {fmt}}}"
    )
    out = tmp_path / "out"
    assert main(["run", str(write(tmp_path, cfg)), "--out", str(out), "--quiet"]) == 0
    assert (out / f"fig4.{fmt}").read_bytes().startswith(magic) and not (out / "fig4.png").exists()
    summary = json.loads((out / SUMMARY).read_text())
    assert summary["files"]["plots"] == [f"fig4.{fmt}"]
