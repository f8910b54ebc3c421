"""``jaxslip diagnose`` / ``jaxslip run`` of the ``diagnose`` kind: config and data-file
errors, and a small diagnosis end to end."""

import json
import shutil
import sys
import textwrap
from pathlib import Path

import pytest

from jaxslip.cli import main
from jaxslip.io.store import SUMMARY

pytestmark = pytest.mark.usefixtures("release_compiled_programs")

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
WHEEL_DATA = CONFIGS / "data" / "diagnose_wheel"

CONFIG = """\
name: diag_test
experiment: diagnose
model:
  vehicle: single_wheel
  mass: 2.0
  radius: 0.3
  traction: {model: smooth_piecewise_linear, mu_peak: 1.0, lambda_peak: 0.2}
initial_state: {x: 0.0, v: 0.0, theta: 0.0, thetadot: 0.0}
params: [curve.mu_peak, curve.lambda_peak]
data:
  time_column: t
  inputs: {torque: torque}
  channels: {v: v, thetadot: thetadot}
  sigma_columns: {v: sigma_v, thetadot: sigma_thetadot}
runs:
  - {file: spin.csv, role: train}
  - {file: cruise.csv, role: validate}
candidates: [rolling_resistance, quadratic_drag, actuator_lag]
max_effects: 1
prescreen: null
sparse_fallback: false
output: {plots: [fit, residuals, ranking, conditions], dpi: 50}
"""


def setup_dir(tmp_path: Path, text: str = CONFIG, **replace) -> Path:
    for f in ("spin.csv", "cruise.csv", "reverse.csv"):
        shutil.copy(WHEEL_DATA / f, tmp_path / f)
    for old, new in replace.items():
        text = text.replace(old, new)
    cfg = tmp_path / "diag.yaml"
    cfg.write_text(textwrap.dedent(text))
    return cfg


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_configs_validate(capsys):
    for name in ("diagnose_wheel.yaml", "diagnose_robot.yaml"):
        code, out, err = run_cli(capsys, "validate", CONFIGS / name)
        assert code == 0, err
        assert "experiment diagnose" in out


@pytest.mark.parametrize(
    "old, new, parts",
    [
        ("{file: cruise.csv, role: validate}", "{file: nothere.csv, role: validate}",
         ["runs[1].file", "nothere.csv"]),
        ("role: train}", "role: validate}", ["runs", "role: train"]),
        ("[rolling_resistance, quadratic_drag, actuator_lag]", "[rolling_resistance, warp_drive]",
         ["candidates", "warp_drive", "rolling_resistance"]),
        ("[rolling_resistance, quadratic_drag, actuator_lag]",
         "[rolling_resistance, local_adhesion]",
         ["candidates", "local_adhesion", "is a local effect", "time window"]),
        ("channels: {v: v, thetadot: thetadot}", "channels: {v: v, thetadot: omega}",
         ["omega", "run 0"]),
        ("  sigma_columns: {v: sigma_v, thetadot: sigma_thetadot}\n", "",
         ["sigma", "no noise level"]),
        ("max_effects: 1", "max_effects: 9", ["max_effects"]),
        ("  time_column: t\n", "  time_column: t\n  file: spin.csv\n", ["data.file", "runs"]),
        ("sparse_fallback: false", "sparse_fallback: false\nexecutor: {kind: dask, address: here}",
         ["executor", "address", "scheduler address"]),
    ],
)  # fmt: skip
def test_config_errors_are_located(tmp_path, capsys, old, new, parts):
    cfg = setup_dir(tmp_path, CONFIG.replace(old, new))
    code, _, err = run_cli(capsys, "validate", cfg)
    assert code == 2, err
    for p in parts:
        assert p in err, err
    assert "Traceback" not in err


def test_bad_data_file_names_run_line_and_column(tmp_path, capsys):
    cfg = setup_dir(tmp_path)
    lines = (tmp_path / "cruise.csv").read_text().splitlines()
    cells = lines[10].split(",")
    cells[2] = "oops"  # the v column of data row 9
    lines[10] = ",".join(cells)
    (tmp_path / "cruise.csv").write_text("\n".join(lines) + "\n")
    code, _, err = run_cli(capsys, "validate", cfg)
    assert code == 2
    assert "cruise.csv" in err and ":11" in err and "'v'" in err, err


def test_diagnose_command_refuses_other_kinds(capsys, tmp_path):
    code, _, err = run_cli(capsys, "diagnose", CONFIGS / "fit_dynamics_wheel.yaml", "--out",
                           tmp_path / "o")  # fmt: skip
    assert code == 2 and "experiment: diagnose" in err


def test_diagnose_takes_an_executor(tmp_path):
    """The candidate fits can run through an executor (``executor:`` or ``--executor``)."""
    from jaxslip.cli.runner import load_plan
    from jaxslip.simulation.executors import ProcessExecutor

    cfg = setup_dir(tmp_path)
    plan, _ = load_plan(cfg, executor="processes:2")
    ex = plan.config.executor.make()
    assert isinstance(ex, ProcessExecutor) and ex.workers == 2


@pytest.mark.slow
def test_small_diagnosis_end_to_end(tmp_path, capsys):
    """Hidden rolling resistance + actuator lag (the config data); one effect allowed: no
    single effect brings the residuals to the noise floor, so the verdict is partial (never
    a forced name): the lag is reported as a partial finding, the part it explains; the
    report and the saved rounds are written."""
    cfg = setup_dir(tmp_path)
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "diagnose", cfg, "--out", out, "--quiet")
    assert code in (0, 1), err
    s = json.loads((out / SUMMARY).read_text())
    for key in ("named_effects", "gap_before", "gap_after", "verdict", "rounds"):
        assert key in s
    assert [n["id"] for n in s["named_effects"]] == ["actuator_lag"], s["verdict"]
    assert s["verdict"].startswith("partial: actuator_lag explains part of the misfit")
    (lag,) = [c for c in s["rounds"][0]["candidates"] if c["model"] == "actuator_lag"]
    assert max(lag["gap"].values()) < max(s["gap_before"].values()) / 3
    assert (out / "report.md").read_text().startswith("# Diagnosis: diag_test")
    rounds = (out / "rounds.jsonl").read_text().splitlines()
    assert len(rounds) == len(s["rounds"]) and json.loads(rounds[0])["round"] == 1
    for p in ("fit", "residuals", "ranking", "conditions"):
        assert (out / f"{p}.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_config_diagnoses_both_hidden_effects(tmp_path, capsys):
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "diagnose", CONFIGS / "diagnose_wheel.yaml", "--out", out, "-q")
    assert code == 0, err
    s = json.loads((out / SUMMARY).read_text())
    truth = json.loads((WHEEL_DATA / "truth.json").read_text())
    assert sorted(n["id"] for n in s["named_effects"]) == sorted(e["id"] for e in truth["effects"])
    assert max(s["gap_after"].values()) < 1.5


def test_a_killed_diagnosis_leaves_a_readable_summary(tmp_path, capsys, monkeypatch):
    """summary.json is written (atomically, status running) after every round, so a
    diagnosis killed in its second round leaves the first one readable."""
    from jaxslip.identification import diagnosis as dg

    def row(effect, delta_bic):
        return dg.CandidateFit(effect, {}, {}, 100.0, 90, 100, 2, 0.0, delta_bic, 5.0, True,
                               "ok", gap={"v": 2.0})  # fmt: skip

    def killed(*args, on_round, **kwargs):
        on_round(1, dg.Screening(baseline=row("baseline", 0.0), candidates=[row("x", -3.0)]))
        raise KeyboardInterrupt  # the user's Ctrl-C, or a kill, in round 2

    monkeypatch.setattr(dg, "diagnose", killed)
    out = tmp_path / "out"
    code, _, _ = run_cli(capsys, "diagnose", setup_dir(tmp_path), "--out", out, "-q")
    assert code == 130
    s = json.loads((out / SUMMARY).read_text())
    assert s["status"] == "running" and "1 round(s) finished" in s["message"]
    assert [r["round"] for r in s["rounds"]] == [1] and s["rounds"][0]["candidates"][0][
        "model"
    ] == "x"
    assert (out / "rounds.jsonl").read_text().count("\n") == 1


def test_max_time_flag_sets_the_budget(tmp_path):
    from jaxslip.cli.runner import load_plan

    plan, _ = load_plan(setup_dir(tmp_path), overrides={"max_time": 30.0})
    assert plan.config.max_time == 30.0
    assert load_plan(setup_dir(tmp_path))[0].config.max_time is None


@pytest.mark.slow  # about 3 min: two diagnoses of two rounds and a killed one; the fast
# test of the same behaviour is test_diagnose's resume from a checkpoint
def test_a_diagnosis_killed_in_its_second_round_resumes_to_the_same_result(tmp_path, capsys):
    import os
    import signal
    import subprocess
    import time

    cfg = setup_dir(tmp_path, **{"max_effects: 1": "max_effects: 2"})
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "jaxslip.cli.main", "diagnose", str(cfg), "--out", str(out), "-q"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )
    try:
        deadline = time.monotonic() + 400
        while not (out / "rounds.jsonl").is_file() and proc.poll() is None:
            assert time.monotonic() < deadline, "no round finished within 400 s"
            time.sleep(0.2)
        assert proc.poll() is None, proc.stderr.read().decode()
        os.kill(proc.pid, signal.SIGKILL)  # in round 1's refit or round 2's screening
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()
    assert (out / "diagnosis.ckpt").is_file()
    assert json.loads((out / SUMMARY).read_text())["status"] == "running"
    code, _, err = run_cli(capsys, "diagnose", cfg, "--out", out, "--resume")
    assert "continuing the unfinished diagnosis" in err
    whole = tmp_path / "whole"
    code_whole, _, _ = run_cli(capsys, "diagnose", cfg, "--out", whole, "-q")
    assert code == code_whole
    a, b = (json.loads((d / SUMMARY).read_text()) for d in (out, whole))
    assert a["verdict"] == b["verdict"] and a["named_effects"] == b["named_effects"]
    assert a["gap_after"] == b["gap_after"] and a["status"] == b["status"]
    assert len(a["rounds"]) == len(b["rounds"]) >= 1
    assert (out / "rounds.jsonl").read_text() == (whole / "rounds.jsonl").read_text()
    assert not (out / "diagnosis.ckpt").exists()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-v"]))
