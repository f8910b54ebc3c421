"""``jaxslip validate`` / ``jaxslip run`` of the sonar kinds (``sonar_rates``, ``sonar_course``):
the shipped configs validate, bad input is located, and tiny versions run end to end."""

import contextlib
import io
import json
import textwrap
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from jaxslip.cli import main
from jaxslip.io.store import RESOLVED, SUMMARY, TRAJECTORIES

CONFIGS = Path(__file__).parent.parent / "configs"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

# 1 seed x 24 rooms x 20 periods at two periods: the shapes of test_sonar's sweep, so its
# compiled Monte Carlo is reused (through JAX's persistent cache across workers).
RATES = """\
name: tiny_rates
experiment: sonar_rates
ring: {n_sensors: 24, beam_width_deg: 25.0, max_range: 3.0}
noise: {noise_rate: 0.5, foreign_exposure: 0.1}
timing: {T_p: [0.5, 0.05], T_delta: 1.0e-3, stride: 7}
room: {n_poles: 12, pole_diameter: [0.008, 0.1]}
monte_carlo: {seeds: [0], trials: 24, periods: 20}
output: {plots: [rates], dpi: 30}
"""

# Tiny: one set-up, one member, one short course seed, 4 control steps; an explicit solver
# (cheaper to compile than the shipped Kvaerno5).
COURSE = """\
name: tiny_course
experiment: sonar_course
model: {traction: {model: smooth_piecewise_linear, mu_peak: 0.8, lambda_peak: 0.15},
        wheel_angles: false}
setups: [{label: eeruf_50ms, schedule: eeruf, T_p: 0.05}]
avoidance: {goal: [3.0, 0.0]}
course: {seeds: [0], rows: 1}
time: {t1: 0.2, dt: 0.05}
solver: {name: Tsit5, rtol: 1.0e-4, atol: 1.0e-6}
output: {plots: [paths], dpi: 30}
"""


def run(tmp_path, text, *extra):
    path = tmp_path / "config.yaml"
    path.write_text(textwrap.dedent(text))
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        if extra[:1] == ("validate",):
            code = main(["validate", str(path)])
        else:
            code = main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"])
    return code, err.getvalue()


@pytest.mark.parametrize("name", ["sonar_rates", "sonar_course"])
def test_shipped_configs_validate(name):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["validate", str(CONFIGS / f"{name}.yaml")])
    assert code == 0, err.getvalue()


@pytest.mark.parametrize(
    "change, where, allowed",
    [
        (("T_p: [0.5, 0.05]", "T_p: [0.5, 0.02]"), "timing.T_p[1]", ">= T_wind"),
        (("beam_width_deg: 25.0", "beam_width_deg: 200"), "ring.beam_width_deg", "< 180"),
        (("n_sensors: 24", "n_sensors: 2"), "ring.n_sensors", ">= 3"),
        (("foreign_exposure: 0.1", "foreign_exposure: 1.5"), "noise.foreign_exposure", "<= 1"),
        (("noise_rate: 0.5", "noise_rate: -1"), "noise.noise_rate", ">= 0"),
        (("T_delta: 1.0e-3", "T_delta: 0"), "timing.T_delta", "> 0"),
        (("stride: 7", "stride: 6"), "timing.stride", "coprime"),
        (("stride: 7", "T_wait_a: [0.0, 0.001]"), "timing.T_wait_a", "24 values"),
        (("trials: 24", "trials: 1"), "monte_carlo.trials", ">= 2"),
        (
            ("pole_diameter: [0.008, 0.1]", "pole_diameter: [0.1, 0.008]"),
            "room.pole_diameter",
            "min <= max",
        ),  # fmt: skip
        (("max_range: 3.0", "max_range: 3.0, T_wind: 0.02"), "ring.T_wind", "not both"),
        (("beam_width_deg: 25.0", "beam_wdth_deg: 25.0"), "ring.beam_wdth_deg", "allowed keys"),
        (("monte_carlo:", "time: {t1: 1.0}\nmonte_carlo:"), "time", "not used"),
    ],
)
def test_bad_rates_input_is_located(tmp_path, change, where, allowed):
    assert change[0] in RATES
    code, err = run(tmp_path, RATES.replace(*change), "validate")
    assert code == 2, err
    assert where in err and allowed in err, err


@pytest.mark.parametrize(
    "change, where, allowed",
    [
        (("T_p: 0.05}]", "T_p: 0.07}]"), "setups[0].T_p", "whole number of control steps"),
        (("T_p: 0.05}]", "T_p: 0.02}]"), "setups[0].T_p", ">= T_wind"),
        (("schedule: eeruf", "schedule: rapid"), "setups[0].schedule", "eeruf, conventional"),
        (("t1: 0.2", "t1: 0.22"), "time.t1", "whole number"),
        (("wheel_angles: false", "wheel_angles: false, plant: ideal"), "model.plant", "slip"),
        (("goal: [3.0, 0.0]", "goal: [3.0]"), "avoidance.goal", "2 finite numbers"),
        (("rows: 1", "rows: 0"), "course.rows", ">= 1"),
        (("atol: 1.0e-6}", "atol: 1.0e-6, adjoint: direct}"), "solver.adjoint", "forward"),
        (("output:", "sweep: {grid: {ring.n_sensors: [12, 24]}}\noutput:"), "sweep", "model"),
    ],
)
def test_bad_course_input_is_located(tmp_path, change, where, allowed):
    assert change[0] in COURSE
    code, err = run(tmp_path, COURSE.replace(*change), "validate")
    assert code == 2, err
    assert where in err and allowed in err, err


def test_duplicate_setup_labels(tmp_path):
    text = COURSE.replace(
        "setups: [{label: eeruf_50ms, schedule: eeruf, T_p: 0.05}]",
        "setups: [{label: a, schedule: eeruf, T_p: 0.05}, {label: a, schedule: conventional}]",
    )
    code, err = run(tmp_path, text, "validate")
    assert code == 2 and "setups[1].label" in err and "duplicate" in err, err


@pytest.mark.slow
def test_tiny_rates_run(tmp_path):
    code, err = run(tmp_path, RATES)
    assert code == 0, err
    out = tmp_path / "out"
    summary = json.loads((out / SUMMARY).read_text())
    assert summary["status"] == "success" and summary["members"][0]["ok"]
    m = summary["members"][0]["metrics"]
    for s in ("conventional", "eeruf"):
        for q in ("error_rate", "missed_rate"):
            for tag in ("Tp_0.5s", "Tp_0.05s"):
                assert 0.0 <= m[f"{s}_{q}_{tag}"] <= 1.0
                assert m[f"{s}_{q}_se_{tag}"] >= 0.0
                assert f"{s}_{q}_{tag}" in summary["metric_definitions"]
    # Crosstalk at 20 Hz: conventional firing passes on erroneous readings, EERUF fewer.
    assert m["conventional_error_rate_Tp_0.05s"] > m["eeruf_error_rate_Tp_0.05s"]
    assert summary["effective"]["T_wind_s"] == pytest.approx(2 * 3.0 / 343.0)
    assert len(summary["table"]) == 2 and "time" not in summary  # no empty keys
    assert (out / "rates.png").read_bytes()[:8] == PNG_MAGIC
    assert "EERUF errors" in (out / "rates.md").read_text()
    ds = xr.open_zarr(out / TRAJECTORIES)
    # RATES: 1 seed x 24 rooms, 20 periods of which the first 2 are dropped, 24 sensors.
    assert dict(ds.sizes) == {"member": 1, "schedule": 2, "rate": 2, "trial": 24}
    assert np.allclose(ds["T_p"].values, [0.5, 0.05])
    assert float(ds["firings"].values[0, 0, 0]) == (20 - 2) * 24
    assert list(ds["seed"].values) == [0] * 24 and ds["firing_rate"].attrs["units"] == "Hz"
    # The resolved config is accepted as it is.
    code = main(["validate", str(out / RESOLVED)])
    assert code == 0


@pytest.mark.slow
def test_tiny_course_run(tmp_path):
    code, err = run(tmp_path, COURSE)
    assert code == 0, err
    out = tmp_path / "out"
    summary = json.loads((out / SUMMARY).read_text())
    member = summary["members"][0]
    assert member["ok"] and member["status"] == "successful" and member["failed_steps"] == 0
    m = member["metrics"]
    for k in ("poles_touched", "max_lateral_deviation_m", "time_to_goal_s", "path_length_m",
              "accepted_erroneous_readings", "min_clearance_m"):  # fmt: skip
        assert f"eeruf_50ms.{k}" in m and f"eeruf_50ms.{k}" in summary["metric_definitions"]
    assert m["eeruf_50ms.time_to_goal_s"] is None  # 0.2 s: the goal is 3 m away
    assert m["eeruf_50ms.poles_touched"] == 0.0
    assert summary["time"] == {"t1_s": 0.2, "dt_s": 0.05, "n_steps": 4}
    assert (out / "paths.png").read_bytes()[:8] == PNG_MAGIC
    ds = xr.open_zarr(out / TRAJECTORIES)
    assert dict(ds.sizes) == {"member": 1, "setup": 1, "seed": 1, "step": 4}
    assert int(ds["status"].values[0]) == 0 and np.all(ds["result"].values == 0)
    assert ds["X"].values[0, 0, 0, -1] > 0.0  # it set off toward the goal
    code = main(["validate", str(out / RESOLVED)])
    assert code == 0


@pytest.mark.slow
def test_course_sweep_both_schedules(tmp_path):
    """Two members (mu_peak) x two schedules x two course seeds, 2 s."""
    text = (
        COURSE.replace(
            "setups: [{label: eeruf_50ms, schedule: eeruf, T_p: 0.05}]",
            "setups: [{label: eeruf_50ms, schedule: eeruf, T_p: 0.05},\n"
            "         {label: conventional_safe, schedule: conventional, T_p: null}]",
        )
        .replace("seeds: [0]", "seeds: [0, 1]")
        .replace("t1: 0.2", "t1: 2.0")
    )
    text += "sweep: {grid: {model.traction.mu_peak: [0.8, 0.1]}}\n"
    code, err = run(tmp_path, text)
    assert code == 0, err
    out = tmp_path / "out"
    summary = json.loads((out / SUMMARY).read_text())
    assert summary["n_members"] == 2
    assert summary["effective"]["setups_T_p_s"]["conventional_safe"] == pytest.approx(1.0)
    ds = xr.open_zarr(out / TRAJECTORIES)
    assert dict(ds.sizes) == {"member": 2, "setup": 2, "seed": 2, "step": 40}
    assert list(ds["mu_peak"].values) == [0.8, 0.1]
    assert (out / "paths.png").read_bytes()[:8] == PNG_MAGIC
