"""The scripts in examples/ run as a user runs them, and print and draw what they say."""

import runpy
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def run_example(name, *argv, monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", [str(EXAMPLES / name), *map(str, argv)])
    runpy.run_path(str(EXAMPLES / name), run_name="__main__")
    return capsys.readouterr().out


def test_every_example_is_short_and_tested():
    tested = {"wheel_two_adhesions.py", "adhesion_sweep.py", "gradient_check.py",
              "fit_tir_curve.py", "diagnose_measured_runs.py"}  # fmt: skip
    scripts = {p.name for p in EXAMPLES.glob("*.py")}
    assert scripts == tested
    for p in EXAMPLES.glob("*.py"):
        assert len(p.read_text().splitlines()) <= 40, p.name


def test_wheel_two_adhesions(tmp_path, monkeypatch, capsys):
    out = run_example("wheel_two_adhesions.py", tmp_path / "w.png", monkeypatch=monkeypatch,
                      capsys=capsys)  # fmt: skip
    assert "both solves succeeded" in out and "mu_peak 0.3: top speed" in out
    assert (tmp_path / "w.png").read_bytes()[:4] == b"\x89PNG"


def test_adhesion_sweep(tmp_path, monkeypatch, capsys):
    out = run_example("adhesion_sweep.py", tmp_path / "s.png", monkeypatch=monkeypatch,
                      capsys=capsys)  # fmt: skip
    assert "54 of 54 members solved" in out
    assert (tmp_path / "s.png").read_bytes()[:4] == b"\x89PNG"


def test_gradient_check(monkeypatch, capsys):
    out = run_example("gradient_check.py", monkeypatch=monkeypatch, capsys=capsys)
    gap = float(out.rsplit("relative gap", 1)[1])
    assert gap < 1e-5, out


def test_fit_tir_curve(tmp_path, monkeypatch, capsys):
    out = run_example("fit_tir_curve.py", tmp_path / "t.png", monkeypatch=monkeypatch,
                      capsys=capsys)  # fmt: skip
    assert "Burckhardt, RMSE" in out and "+-" in out
    assert (tmp_path / "t.png").read_bytes()[:4] == b"\x89PNG"


def test_diagnose_measured_runs_within_a_time_budget(tmp_path, monkeypatch, capsys):
    # A budget of 0 s: the diagnosis calibrates the baseline, stops cleanly and still
    # reports and draws (the whole diagnosis is the slow suite's config test).
    out = run_example("diagnose_measured_runs.py", tmp_path, 0, monkeypatch=monkeypatch,
                      capsys=capsys)  # fmt: skip
    assert out.startswith("stopped - "), out
    for f in ("fit.png", "residuals.png"):
        assert (tmp_path / f).read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "diagnosis.zarr").is_dir()


@pytest.mark.slow
def test_diagnose_measured_runs_names_the_hidden_effects(tmp_path, monkeypatch, capsys):
    import json

    out = run_example("diagnose_measured_runs.py", tmp_path, monkeypatch=monkeypatch,
                      capsys=capsys)  # fmt: skip
    assert out.split(" - ")[0] in ("explained", "ambiguous"), out
    truth = EXAMPLES.parent / "configs" / "data" / "diagnose_wheel" / "truth.json"
    for e in json.loads(truth.read_text())["effects"]:
        assert e["id"] in out, out
