"""Screening candidate effects against a run with a hidden effect (jaxslip.diagnose)."""

import numpy as np
import pytest

import jaxslip as js
from jaxslip import effects as fx
from jaxslip.diagnose import candidate_effects, screen_effects
from jaxslip.synthetic import synthetic_run

TORQUE = js.Trapezoid(peak=9.0, t_start=0.1, t_rise=1.0, t_hold=0.2, t_fall=0.5)
TS = np.linspace(0.0, 2.5, 126)
TRUE_CURVE = js.SmoothPiecewiseLinear(mu_peak=0.8, lambda_peak=0.15)
PARAMS = ["curve.mu_peak", "curve.lambda_peak"]


def measured(effects, seed=0):
    truth = js.AugmentedWheel(js.SingleWheel(curve=TRUE_CURVE, torque=TORQUE), tuple(effects))
    return synthetic_run(truth, TS, ["v", "thetadot"], seed=seed)


def start():
    # The baseline starts away from the truth; its traction parameters are refitted.
    return js.SingleWheel(
        curve=js.SmoothPiecewiseLinear(mu_peak=1.0, lambda_peak=0.2), torque=TORQUE
    )


def pick(model, *ids):
    return [c for c in candidate_effects(model, ["v", "thetadot"]) if fx.effect_id(c) in ids]


def test_candidates_start_neutral_with_the_models_mass():
    cands = candidate_effects(start(), ["v", "thetadot"])
    ids = [fx.effect_id(c) for c in cands]
    assert ids.count("sensor_bias") == 2 and "load_transfer" in ids
    rr = next(c for c in cands if fx.effect_id(c) == "rolling_resistance")
    assert float(rr.c_rr) == 0.0
    lt = next(c for c in cands if fx.effect_id(c) == "load_transfer")
    assert float(lt.mass) == 2.0 and float(lt.k) == 0.0
    robot_ids = [fx.effect_id(c) for c in candidate_effects(js.OmniRobot(), ["V1"])]
    assert "load_transfer" not in robot_ids


def test_hidden_rolling_resistance_is_named_and_the_gap_closes():
    run = measured([fx.RollingResistance(c_rr=0.03)])
    s = screen_effects(
        start(),
        run.ts,
        run.data,
        sigma=run.sigma,
        params=PARAMS,
        candidates=pick(start(), "rolling_resistance", "quadratic_drag"),
    )
    print(s.table())
    assert not s.baseline.at_noise_floor
    assert s.best is not None and s.best.effect == "rolling_resistance"
    assert s.best.at_noise_floor
    assert s.best.values["effects.0.c_rr"] == pytest.approx(0.03, rel=0.05)
    assert "rolling_resistance" in s.verdict


@pytest.mark.slow
@pytest.mark.parametrize(
    "hidden, name",
    [
        (fx.SensorBias(bias=0.05, channel="v"), "sensor_bias:v"),
        (fx.ActuatorLag(T=0.15), "actuator_lag"),
        (fx.QuadraticDrag(c_d=0.3), "quadratic_drag"),
    ],
)
def test_other_hidden_effects(hidden, name):
    run = measured([hidden])
    cands = pick(start(), "rolling_resistance", "quadratic_drag", "actuator_lag", "sensor_bias")
    s = screen_effects(start(), run.ts, run.data, sigma=run.sigma, params=PARAMS, candidates=cands)
    print(s.table())
    assert s.best is not None and s.best.effect == name and s.best.at_noise_floor


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_no_hidden_effect_no_false_positive(seed):
    run = measured([], seed=seed)
    cands = pick(start(), "rolling_resistance", "quadratic_drag", "actuator_lag", "sensor_bias")
    s = screen_effects(start(), run.ts, run.data, sigma=run.sigma, params=PARAMS, candidates=cands)
    assert s.baseline.at_noise_floor and s.best is None, s.table()


def test_errors():
    run = measured([])
    with pytest.raises(TypeError, match="SingleWheel or an OmniRobot"):
        screen_effects(js.IdealRollingWheel(), run.ts, run.data, sigma=run.sigma, params=PARAMS)
    with pytest.raises(ValueError, match="sigma"):
        screen_effects(start(), run.ts, run.data, sigma=None, params=PARAMS)
