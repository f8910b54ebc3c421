"""Synthetic measured runs (jaxslip.simulation.synthetic) and the hidden-effect generator."""

import json
import runpy
import sys
from pathlib import Path

import numpy as np
import pytest

import jaxslip as js
from jaxslip.simulation.synthetic import noise_sigma, synthetic_run
from jaxslip.vehicles import effects as fx

EXPERIMENTS = Path(__file__).resolve().parent.parent / "experiments"
TORQUE = js.Trapezoid(peak=2.0, t_start=0.1, t_rise=0.5, t_hold=0.5, t_fall=0.5)
TS = np.linspace(0.0, 2.0, 41)


def wheel():
    return js.SingleWheel(curve=js.SmoothPiecewiseLinear(mu_peak=0.8), torque=TORQUE)


def test_noise_sigma_is_relative_with_a_floor():
    y = np.array([0.0, -1.0, 10.0])
    np.testing.assert_allclose(noise_sigma(y, 0.01, 0.01), [0.001, 0.01, 0.1])


def test_noise_free_run_is_the_solve_and_seeds_reproduce():
    exact = synthetic_run(wheel(), TS, ["v", "slip"], noise=0.0)
    sol = js.simulate(wheel(), ts=TS, t1=2.0, config=js.SolverConfig("Rodas4", 1e-8, 1e-10))
    np.testing.assert_allclose(exact.data["v"], sol.state("v"), rtol=1e-12, atol=1e-14)
    a = synthetic_run(wheel(), TS, ["v"], seed=3)
    b = synthetic_run(wheel(), TS, ["v"], seed=3)
    c = synthetic_run(wheel(), TS, ["v"], seed=4)
    np.testing.assert_array_equal(a.data["v"], b.data["v"])
    assert not np.array_equal(a.data["v"], c.data["v"])
    z = (a.data["v"] - a.truth["v"]) / a.sigma["v"]
    assert abs(z.mean()) < 0.6 and 0.5 < z.std() < 1.5
    assert list(a.columns()) == ["t", "v", "sigma_v"]


def test_sensor_effects_are_in_the_measurement():
    m = js.AugmentedWheel(wheel(), (fx.SensorBias(bias=0.1, channel="v"),))
    run = synthetic_run(m, TS, ["v", "thetadot"], noise=0.0)
    ref = synthetic_run(wheel(), TS, ["v", "thetadot"], noise=0.0)
    np.testing.assert_allclose(run.data["v"], ref.data["v"] + 0.1, atol=1e-12)
    np.testing.assert_allclose(run.data["thetadot"], ref.data["thetadot"], atol=1e-12)


def test_unknown_channel():
    with pytest.raises(ValueError, match="unknown channels \\['w'\\]"):
        synthetic_run(wheel(), TS, ["w"])


@pytest.mark.slow
def test_hidden_effect_generator_writes_runs_and_truth(tmp_path, monkeypatch):
    monkeypatch.setattr(
        sys,
        "argv",
        [
            "hidden_effects.py",
            "--effects",
            "rolling_resistance",
            "--seed",
            "2",
            "--out",
            str(tmp_path),
        ],
    )
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    runpy.run_path(str(EXPERIMENTS / "hidden_effects.py"), run_name="__main__")
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert truth["effects"] == [{"id": "rolling_resistance", "c_rr": 0.03}]
    from jaxslip.io.tables import read_table

    for name in truth["runs"]:
        table = read_table(
            tmp_path / f"{name}.csv", ["t", "torque", "v", "thetadot"], time_column="t"
        )
        assert table.n_rows > 100
