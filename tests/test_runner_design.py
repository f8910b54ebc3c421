"""``jaxslip design`` / ``jaxslip run`` of the ``design`` kind: config errors, candidates
from a diagnosis's summary, and a design end to end."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from jaxslip.cli import main
from jaxslip.io.store import SUMMARY

pytestmark = pytest.mark.usefixtures("release_compiled_programs")

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
TEXT = (CONFIGS / "design_wheel.yaml").read_text()


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def write(tmp_path, text):
    p = tmp_path / "design.yaml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("name", ["design_wheel", "design_robot"])
def test_the_shipped_configs_validate(capsys, name):
    code, out, err = run_cli(capsys, "validate", CONFIGS / f"{name}.yaml")
    assert code == 0, err
    assert "experiment design" in out


def test_the_robot_config_builds_three_inputs(tmp_path, capsys):
    from jaxslip.cli.runner import Reporter, load_plan

    plan, _ = load_plan(CONFIGS / "design_robot.yaml", Reporter(quiet=True))
    limits = plan.config.input_limits
    assert limits.n_inputs == 3 and limits.knot_shape == (3, 7)
    np.testing.assert_array_equal(limits.torque_maxes(), [20.0, 20.0, 10.0])
    assert limits.position_max == 1.0
    assert [c.num_inputs for c in plan.config.built_candidates] == [3, 3]
    text = (CONFIGS / "design_robot.yaml").read_text()
    for old, new, part in [
        ("torque_max: [20.0, 20.0, 10.0]", "torque_max: [20.0, 10.0]",
         "torque_max must be one number or one per input (3), got 2"),
        ("torque_max: [20.0, 20.0, 10.0]", "torque_max: [20.0, -1, 10.0]",
         "limits.torque_max: must be a finite number > 0 N m, or a list of them"),
        ("position_max: 1.0", "position_max: 0", "limits.position_max"),
    ]:  # fmt: skip
        assert old in text
        code, _, err = run_cli(capsys, "validate", write(tmp_path, text.replace(old, new)))
        assert code != 0 and part in err, err


def test_the_designed_inputs_follow_the_inputs_key(tmp_path, capsys):
    from jaxslip.cli.runner import Reporter, load_plan

    plan, _ = load_plan(CONFIGS / "design_wheel.yaml", Reporter(quiet=True))
    assert plan.config.input_limits.n_inputs == 1  # the torque only (not the load change)
    assert [c.num_inputs for c in plan.config.built_candidates] == [1, 1]
    text = TEXT.replace("criterion: discriminate", "inputs: [torque, load_change]\n"
                        "criterion: discriminate").replace(
        "torque_max: 9.0, torque_rate_max: 30.0",
        "torque_max: [9.0, 5.0], torque_rate_max: [30.0, 10.0]")  # fmt: skip
    plan, _ = load_plan(write(tmp_path, text), Reporter(quiet=True))
    assert plan.config.input_limits.knot_shape == (2, 21)
    assert [c.input_paths for c in plan.config.built_candidates] == [
        ("base.torque", "base.load_change")] * 2  # fmt: skip
    code, _, err = run_cli(capsys, "validate", write(tmp_path, text.replace(
        "inputs: [torque, load_change]", "inputs: [torque, load]")))  # fmt: skip
    assert code != 0 and "inputs" in err and "allowed torque, load_change" in err, err


@pytest.mark.parametrize(
    "old, new, parts",
    [
        ("torque_max: 9.0", "torque_max: -9.0",
         ["limits.torque_max", "must be a finite number > 0"]),
        ("{effect: rolling_resistance, values: {c_rr: 0.03}}", "{effect: rolling_drag}",
         ["candidates", "unknown effect 'rolling_drag'", "allowed: none,"]),
        ("criterion: discriminate", "criterion: a_optimal", ["criterion", "discriminate"]),
        ("  effects:\n", "  from_diagnosis: nowhere/summary.json\n  effects:\n",
         ["candidates.from_diagnosis", "file not found"]),
        ("sigma: {v: 0.01, thetadot: 0.03}", "sigma: {v: 0.0}", ["sigma.v", "> 0"]),
        ("criterion: discriminate", "criterion: d_optimal",
         ["candidates", "pins the parameters of one candidate, got 2"]),
    ],
)  # fmt: skip
def test_config_errors_name_the_field(tmp_path, capsys, old, new, parts):
    assert old in TEXT
    code, _, err = run_cli(capsys, "validate", write(tmp_path, TEXT.replace(old, new)))
    assert code != 0
    for p in parts:
        assert p in err, err


def test_candidates_from_a_diagnosis_summary(tmp_path, capsys):
    # The ambiguous finding of a diagnosis: its named effect and each alternative.
    named = [{"id": "coulomb_drivetrain_friction", "label": "coulomb_drivetrain_friction",
              "parameters": {"T_c": {"value": 0.18, "standard_error": 0.001}},
              "alternatives": [{"id": "stribeck_friction", "label": "stribeck_friction",
                                "parameters": {"T_c": 0.17, "T_s": 0.05, "w_s": 1.0, "b": 0.0}}]},
             {"id": "actuator_lag", "label": "actuator_lag",
              "parameters": {"T": {"value": 0.15, "standard_error": 0.001}},
              "alternatives": []}]  # fmt: skip
    (tmp_path / "summary.json").write_text(json.dumps({"named_effects": named}))
    a, b = TEXT.index("  effects:\n"), TEXT.index("params:")
    text = TEXT[:a] + "  from_diagnosis: summary.json\n" + TEXT[b:]
    assert "from_diagnosis" in text
    from jaxslip.cli.runner import Reporter, load_plan

    plan, _ = load_plan(write(tmp_path, text), Reporter(quiet=True))
    cands = plan.config.built_candidates
    assert [c.name for c in cands] == ["coulomb_drivetrain_friction", "stribeck_friction"]
    m = cands[1].model
    assert [type(e).__name__ for e in m.effects] == ["ActuatorLag", "StribeckFriction"]
    assert float(m.effects[0].T) == 0.15 and float(m.effects[1].T_s) == 0.05
    assert cands[1].free == ("effects.1.T_c", "effects.1.T_s", "effects.1.w_s", "effects.1.b",
                             "base.curve.mu_peak")  # fmt: skip
    (tmp_path / "summary.json").write_text(json.dumps({"named_effects": named[1:]}))
    code, _, err = run_cli(capsys, "validate", write(tmp_path, text))
    assert code != 0 and "reports no ambiguous finding" in err, err


def test_a_prior_fit_adds_the_users_runs_to_a_fisher_design(tmp_path, capsys):
    names = ["curve.mu_peak", "curve.lambda_peak"]
    corr = {a: {b: 1.0 if a == b else 0.5 for b in names} for a in names}
    fit = {"values": {"curve.mu_peak": 0.8, "curve.lambda_peak": 0.15},
           "standard_errors": {"curve.mu_peak": 0.01, "curve.lambda_peak": 0.004},
           "correlation": corr}  # fmt: skip
    (tmp_path / "fit.json").write_text(json.dumps({"members": [{"fit": fit}]}))
    a, b = TEXT.index("  effects:\n"), TEXT.index("params:")
    text = (
        (TEXT[:a] + "  effects: [{effect: none}]\n" + TEXT[b:])
        .replace(
            "params: [curve.mu_peak]",
            "params: [curve.mu_peak, curve.lambda_peak]\nprior_fit: fit.json",
        )
        .replace("criterion: discriminate", "criterion: d_optimal")
    )
    from jaxslip.cli.runner import Reporter, load_plan

    plan, _ = load_plan(write(tmp_path, text), Reporter(quiet=True))
    F = plan.config._prior
    assert F.shape == (2, 2) and F[0, 0] > 0 and F[0, 1] < 0  # positively correlated errors
    code, _, err = run_cli(capsys, "validate", write(tmp_path, text.replace(
        "criterion: d_optimal", "criterion: discriminate")))  # fmt: skip
    assert code != 0 and "prior_fit" in err


def test_design_refuses_another_kind(capsys):
    code, _, err = run_cli(capsys, "design", CONFIGS / "diagnose_wheel.yaml", "--out", "x")
    assert code != 0 and "`jaxslip design` runs configs with experiment: design" in err


@pytest.mark.slow
def test_the_shipped_design_separates_the_candidates_within_the_limits(tmp_path, capsys):
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "design", CONFIGS / "design_wheel.yaml", "--out", out, "-q")
    assert code == 0, err
    s = json.loads((out / SUMMARY).read_text())
    m = s["members"][0]["metrics"] if "metrics" in s["members"][0] else s["metrics"][0]
    assert s["design"]["limits_ok"] and s["design"]["status"] == "successful"
    assert m["smallest_separation_chi2"] > 2 * m["reference_smallest_separation_chi2"]
    assert m["checked_smallest_separation_chi2"] > 0.5 * m["smallest_separation_chi2"]
    rows = list(csv.reader((out / "input.csv").open()))
    assert rows[0] == ["t", "torque"] and len(rows) == 1002
    torque = np.array([float(r[1]) for r in rows[1:]])
    assert np.max(np.abs(torque)) <= 9.0 + 1e-9
    assert np.max(np.abs(np.diff(torque))) * 100 <= 30.0 + 1e-6
    for p in ("torque", "predicted", "history"):
        assert (out / f"{p}.png").exists()
