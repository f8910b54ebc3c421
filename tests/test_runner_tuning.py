"""``jaxslip run`` of the tune_gains kind: outputs, grid comparison, config errors."""

import csv
import json
import textwrap
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from jaxslip.cli import main
from jaxslip.cli.experiments.tuning import HISTORY_CSV
from jaxslip.io.store import SUMMARY, TRAJECTORIES

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

# A reduced copy of configs/tune_gains.yaml: 6 s, two surfaces, 4 evaluations, a 3 x 3 grid.
CONFIG = """\
name: tune_test
experiment: tune_gains
model:
  wheel_angles: false
  traction: {model: smooth_piecewise_linear, mu_peak: 0.2, lambda_peak: 0.15}
controller: {law: model_based, kp: 0.5, kv: 5.0}
reference: {path: circle, radius: 2.0, period: 20.0, heading: tangent}
time: {t1: 6.0, n_save: 61}
tune:
  steps: 4
  learning_rate: 0.2
  loss: {effort_weight: 1.0e-3}
  scenarios: {mu_peak: [0.15, 0.3]}
grid:
  axes:
    kp: {low: 0.3, high: 3.0, n: 3}
    kv: {low: 0.5, high: 5.0, n: 3}
output: {dpi: 40}
"""


def write(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text))
    return path


@pytest.fixture(scope="module")
def tune_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tune")
    config = write(tmp / "config.yaml", CONFIG)
    out = tmp / "out"
    code = main(["run", str(config), "--out", str(out), "--quiet"])
    return out, code


@pytest.mark.slow
def test_outputs(tune_run):
    out, code = tune_run
    assert code == 0
    s = json.loads((out / SUMMARY).read_text())
    t = s["tuning"]
    assert t["status"] == "max_steps" and t["evaluations"] == 4
    assert t["num_simulations"] == 8 and t["scenario_members"] == 2
    assert t["loss"] < t["initial_loss"]
    assert t["initial_gains"] == {"controller.kp": 0.5, "controller.kv": 5.0}
    assert all(v > 0 for v in t["tuned_gains"].values())
    assert t["scenarios"] == {"plant.curve.mu_peak": [0.15, 0.3]}
    # history.csv: one row per evaluation, the same numbers as summary.json.
    rows = list(csv.DictReader((out / HISTORY_CSV).open()))
    assert len(rows) == 4
    np.testing.assert_allclose([float(r["loss"]) for r in rows], t["history"]["loss"])
    assert float(rows[0]["controller.kp"]) == 0.5
    # Before/after runs: 2 scenarios x (initial, tuned).
    ds = xr.open_zarr(out / TRAJECTORIES)
    assert list(ds["gains"].values) == ["initial", "initial", "tuned", "tuned"]
    np.testing.assert_allclose(ds["mu_peak"].values, [0.15, 0.3, 0.15, 0.3])
    assert ds["tracking_error"].dtype == np.float64  # computed in float64, as the tuning
    # The before/after runs reproduce the tuning losses (mean over the scenarios).
    runs = t["runs"]
    assert [r["gains"] for r in runs] == ["initial", "initial", "tuned", "tuned"]
    assert np.mean([r["loss"] for r in runs[:2]]) == pytest.approx(t["initial_loss"], rel=1e-6)
    assert np.mean([r["loss"] for r in runs[2:]]) == pytest.approx(t["loss"], rel=1e-6)
    assert s["status"] == "success" and s["members"][0]["metrics"]["loss"] == t["loss"]
    for name in ("loss", "gains", "paths", "grid"):
        assert (out / f"{name}.png").read_bytes()[:8] == PNG_MAGIC


@pytest.mark.slow
def test_grid_comparison(tune_run):
    out, _ = tune_run
    g = json.loads((out / SUMMARY).read_text())["grid"]
    assert g["num_points"] == 9 and g["num_simulations"] == 18
    assert g["num_failed_solves"] == 0
    assert g["best_gains"]["controller.kp"] in g["axes"]["kp"]
    assert g["tuned_over_grid_best"] == pytest.approx(g["tuned_loss"] / g["best_loss"])
    assert g["simulation_ratio"] == pytest.approx(8 / 18)


def test_shipped_config_validates(capsys):
    assert main(["validate", str(CONFIGS / "tune_gains.yaml")]) == 0


@pytest.mark.parametrize(
    "change, where, what",
    [
        ("tune:\n  gains: [kp, kd]\n", "tune.gains[1]", "unknown gain 'kd'"),
        ("tune:\n  gains: [ki]\n", "tune.gains", "only a gain of controller law pid"),
        ("tune:\n  risk: worst\n", "tune.risk", "mean"),
        ("tune:\n  scenarios: {mu_peak: [0.1, -0.2]}\n", "tune.scenarios", "mu_peak"),
        (
            "tune:\n  scenarios: {mu_peak: {distribution: uniform, low: 0.1, n: 4}}\n",
            "tune.scenarios.mu_peak.high",
            "missing",
        ),
        ("solver: {adjoint: sideways}\n", "solver.adjoint", "forward"),
        (
            "tune:\n  scenarios: {mu_peak: [0.1, 0.2], lambda_peak: [0.1]}\n",
            "tune.scenarios.lambda_peak",
            "must have equal lengths",
        ),
        ("grid:\n  axes: {kp: {low: 1, high: 2, n: 3}}\n", "grid.axes", "kv"),
        ("sweep: {grid: {model.mass: [40, 50]}}\n", "sweep", "tune.scenarios"),
    ],
)
def test_config_errors(tmp_path, capsys, change, where, what):
    base = {k: v for k, v in _sections(CONFIG).items()}
    key = change.split(":")[0]
    base[key] = change
    config = write(tmp_path / "c.yaml", "".join(base.values()))
    code = main(["validate", str(config)])
    err = capsys.readouterr().err
    assert code == 2
    assert where in err and what in err, err
    assert "Traceback" not in err


def test_distribution_scenarios(tmp_path, capsys):
    from jaxslip.cli.runner import load_plan

    base = _sections(CONFIG)
    base["tune"] = (
        "tune:\n  scenarios: {mu_peak: {distribution: uniform, low: 0.1, high: 0.5, n: 4}}\n"
    )
    config = write(tmp_path / "c.yaml", "".join(base.values()))
    plan, prepared = load_plan(config)
    np.testing.assert_allclose(prepared.scenarios["plant.curve.mu_peak"], [0.15, 0.25, 0.35, 0.45])
    # The resolved config keeps the distribution (and validates again as it is).
    assert main(["validate", str(config), "--print-resolved"]) == 0
    out = capsys.readouterr().out
    assert "distribution: uniform" in out
    again = write(tmp_path / "again.yaml", out)
    assert main(["validate", str(again)]) == 0


def _sections(text: str) -> dict[str, str]:
    """Top-level sections of a YAML text, in order (key -> its lines)."""
    out: dict[str, str] = {}
    key = None
    for line in text.splitlines(keepends=True):
        if line and not line[0].isspace():
            key = line.split(":")[0]
            out[key] = ""
        out[key] += line
    return out


def test_pid_per_axis_config_validates(tmp_path, capsys):
    from jaxslip.cli.runner import load_plan

    base = _sections(CONFIG)
    base["controller"] = "controller: {law: pid, kp: 5.0, kv: 3.0, ki: 0.1}\n"
    base["tune"] = "tune:\n  gains: [kp, kv, ki]\n  per_axis: [kp]\n  risk: cvar\n"
    base.pop("grid")
    config = write(tmp_path / "c.yaml", "".join(base.values()))
    plan, prepared = load_plan(config)
    assert prepared.params == ["controller.kp", "controller.kv", "controller.ki"]
    assert prepared.problem.shapes == ((3,), (), ())
    assert isinstance(prepared.model.controller, __import__("jaxslip").CartesianPID)
