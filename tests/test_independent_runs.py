"""The diagnosis benchmark's independent test-data generator (experiments/independent_runs.py).

Not the diagnosis: the generator's cases, its agreement with jaxslip where both model the
same physics (two implementations written apart), the size of each hidden effect against
the noise, its hard limits and its noise models."""

import ast
import functools
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

import jaxslip as js
from jaxslip.vehicles import effects as fx

SOURCE = Path(__file__).resolve().parent.parent / "experiments" / "independent_runs.py"


def _load():
    if "independent_runs" in sys.modules:
        return sys.modules["independent_runs"]
    spec = importlib.util.spec_from_file_location("independent_runs", SOURCE)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["independent_runs"] = mod  # dataclasses look their module up by name
    spec.loader.exec_module(mod)
    return mod


ir = _load()
SMALL = (50, 2)  # samples per run, runs: every case (short runs are the dense ones)
FULL = 2000  # the benchmark's default run, where the effect sizes are stated


@functools.cache
def full_run(vehicle: str, case: str):
    """Run 0 of a case at the benchmark's size (shared by the tests below), solved at rtol
    1e-6 to keep the tests fast: its solver error (0.04 of the noise, measured against rtol
    1e-9) is far below what they check (effects of several sigma, exact limits)."""
    tol = ir.RTOL, ir.ATOL
    ir.RTOL, ir.ATOL = 1e-6, 1e-8
    try:
        return ir.make_case(vehicle, case, FULL, 1)[0]
    finally:
        ir.RTOL, ir.ATOL = tol


def _effect_cases(vehicle):
    return [c for c in ir.cases(vehicle) if not c.startswith("none")]


def test_the_generator_imports_neither_jaxslip_nor_jax():
    tree = ast.parse(SOURCE.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            names.add((node.module or "").split(".")[0])
    assert not names & {"jaxslip", "jax", "diffrax", "equinox"}, names


def test_case_tables_name_library_effects():
    ids = {e["id"] for e in fx.list_effects()}
    wheel, robot = ir.WHEEL_CASES, ir.ROBOT_CASES
    effect = [c for c, s in wheel.items() if s["hidden"] or not s["in_library"]]
    assert len(effect) >= 20 and len(wheel) - len(effect) >= 10 and len(robot) >= 6
    for table in (wheel, robot):
        for case, spec in table.items():
            assert spec["in_library"] or not spec["hidden"], case
            for group in spec["require"]:
                assert group and all(lab.split(":")[0] in ids for lab in group), (case, group)
                assert all(lab.split(":")[0] in spec["hidden"] for lab in group), (case, group)


@pytest.mark.parametrize(
    "vehicle,case", [("wheel", c) for c in ir.WHEEL_CASES] + [("robot", c) for c in ir.ROBOT_CASES]
)
def test_every_case_generates(vehicle, case):
    n, k = SMALL
    runs = ir.make_case(vehicle, case, n, k)
    channels = ir.WHEEL_CHANNELS if vehicle == "wheel" else ir.ROBOT_CHANNELS
    assert [r["name"] for r in runs] == ["run0", "run1"]
    for r in runs:
        np.testing.assert_allclose(np.diff(r["ts"]), 0.01, rtol=0, atol=1e-12)
        assert r["torque"].shape == ((n,) if vehicle == "wheel" else (3, n))
        assert set(r["data"]) == set(r["sigma"]) == set(r["truth"]["clean"]) == set(channels)
        for c in channels:
            assert r["data"][c].shape == (n,) and np.all(np.isfinite(r["data"][c]))
            assert np.all(np.asarray(r["sigma"][c]) > 0)
    assert not np.array_equal(runs[0]["torque"], runs[1]["torque"])  # each run its own


def test_runs_reproduce_and_share_inputs_across_cases():
    a, b = ir.wheel_case("quadratic_drag", 50, 1)[0], ir.wheel_case("quadratic_drag", 50, 1)[0]
    np.testing.assert_array_equal(a["data"]["v"], b["data"]["v"])
    c = ir.wheel_case("none:0", 50, 1)[0]
    np.testing.assert_array_equal(a["torque"], c["torque"])  # the effect is all that differs
    assert not np.array_equal(c["torque"], ir.wheel_case("none:0", 50, 1, seed=1)[0]["torque"])


def test_no_effect_wheel_agrees_with_jaxslip():
    """Two implementations of eq. (1)-(4), (23) written apart: the generator's SciPy solve and
    jaxslip's SingleWheel under the same Sampled torque agree far inside the noise."""
    run = ir.wheel_case("none:0", 400, 1)[0]
    wheel = js.SingleWheel(
        curve=js.PiecewiseLinear(mu_peak=0.8, lambda_peak=0.15),
        torque=js.Sampled(times=run["ts"], values=run["torque"]),
        slip_eps=ir.W_EPS,
    )
    sol = js.simulate(
        wheel,
        ts=run["ts"],
        t1=float(run["ts"][-1]),
        config=js.SolverConfig("Kvaerno5", rtol=1e-9, atol=1e-11),
    )
    assert sol.ok
    assert run["truth"]["max_slip"] > 0.15  # past the traction peak (its kink) in 4 s
    for c in ir.WHEEL_CHANNELS:
        err = np.max(np.abs(np.asarray(sol.state(c)) - run["truth"]["clean"][c]))
        assert err < 1e-4 * ir.WHEEL_SIGMA[c], (c, err / ir.WHEEL_SIGMA[c])  # measured 2e-6
    z = (run["data"]["v"] - run["truth"]["clean"]["v"]) / run["sigma"]["v"]
    assert abs(z.mean()) < 0.3 and 0.8 < z.std() < 1.2


# Every case at the benchmark's size is a slow test (about 15 s in all); these stay fast.
_FAST_SIZES = {("wheel", "rolling_resistance"), ("wheel", "torque_clip"), ("robot", "actuator_lag")}


def _sized(vehicle, case):
    marks = () if (vehicle, case) in _FAST_SIZES else (pytest.mark.slow,)
    return pytest.param(vehicle, case, marks=marks)


@pytest.mark.parametrize(
    "vehicle,case",
    [_sized("wheel", c) for c in _effect_cases("wheel")]
    + [_sized("robot", c) for c in _effect_cases("robot")],
)
def test_each_effect_is_several_times_the_noise(vehicle, case):
    ref, run = full_run(vehicle, "none:0"), full_run(vehicle, case)
    np.testing.assert_array_equal(ref["torque"], run["torque"])  # the same inputs
    worst = max(
        np.max(np.abs(run["truth"]["clean"][c] - ref["truth"]["clean"][c]) / run["sigma"][c])
        for c in run["data"]
    )
    assert worst > 3.0, worst


def test_clean_spins_past_the_peak():
    wheel, robot = full_run("wheel", "none:0"), full_run("robot", "none:0")
    assert wheel["truth"]["max_slip"] > 2 * ir.LAMBDA_PEAK
    assert max(robot["truth"]["max_slip"]) > 2 * ir.LAMBDA_PEAK
    assert np.all(np.diff(wheel["torque"]) != 0)  # the command changes at every sample


def test_hard_limits_hold():
    clip = full_run("wheel", "torque_clip")
    limit = ir.WHEEL_CASES["torque_clip"]["physics"]["clip"]
    assert np.max(np.abs(clip["torque"])) > 1.2 * limit  # the clip acts
    assert np.max(np.abs(clip["truth"]["axle_torque"])) <= limit * (1 + 1e-12)
    slew = full_run("wheel", "rate_limit")
    rate = ir.WHEEL_CASES["rate_limit"]["physics"]["rate"]
    assert np.max(np.abs(np.diff(slew["torque"]))) / ir.DT > 5 * rate
    assert np.max(np.abs(np.diff(slew["truth"]["axle_torque"]))) / ir.DT <= rate * (1 + 1e-9)


def test_piecewise_linear_maps_are_exact():
    T, Y = np.array([0.0, 1.0, 2.0, 3.0]), np.array([0.0, 4.0, -4.0, 0.0])
    T2, Y2 = ir.pl_clip(T, Y, 2.0)
    np.testing.assert_allclose(T2, [0, 0.5, 1, 1.25, 1.75, 2, 2.5, 3])
    np.testing.assert_allclose(Y2, [0, 2, 2, 2, -2, -2, -2, 0])
    T3, Y3 = ir.pl_deadband(T, Y, 1.0)
    np.testing.assert_allclose(np.interp(0.75, T3, Y3), 2.0)  # 3 - 1
    np.testing.assert_allclose(np.interp(1.5, T3, Y3), 0.0)  # inside the band
    # A step of 1 in 0.01 s, limited to 10/s: a ramp over 0.1 s, then tracking.
    T4, Y4 = ir.pl_rate_limit(np.array([0.0, 0.01, 1.0]), np.array([0.0, 1.0, 1.0]), 10.0)
    np.testing.assert_allclose(np.interp([0.05, 0.1, 0.5], T4, Y4), [0.5, 1.0, 1.0], atol=1e-12)


def test_hard_coulomb_friction_sticks():
    run = full_run("wheel", "coulomb_hard")
    tc = ir.WHEEL_CASES["coulomb_hard"]["physics"]["coulomb"]
    w = run["truth"]["clean"]["thetadot"]
    first = np.argmax(np.abs(run["torque"]) > tc)  # break-away: the command exceeds T_c
    assert first > 2 and np.all(w[:first] == 0.0) and w[first] != 0.0


def test_noise_models():
    s0 = ir.WHEEL_SIGMA
    ar = full_run("wheel", "none_ar1:0")
    e = (ar["data"]["v"] - ar["truth"]["clean"]["v"]) / s0["v"]
    assert abs(np.corrcoef(e[1:], e[:-1])[0, 1] - ir.AR1_PHI) < 0.1 and 0.8 < e.std() < 1.2
    q = full_run("wheel", "none_quant:0")
    qv = s0["v"] * np.sqrt(12.0)
    np.testing.assert_allclose(q["data"]["v"] / qv, np.round(q["data"]["v"] / qv), atol=1e-9)
    e = q["data"]["thetadot"] - q["truth"]["clean"]["thetadot"]
    assert 0.7 < e.std() / s0["thetadot"] < 1.4
    rel = full_run("wheel", "none_relative:0")
    sig = rel["sigma"]["thetadot"]
    assert sig.shape == (FULL,) and 0.5 * s0["thetadot"] <= sig.min() < sig.max() <= 1.5 * s0[
        "thetadot"
    ] * (1 + 1e-12)


@pytest.mark.slow
def test_a_load_schedule_agrees_with_jaxslip_and_parts_friction_from_rolling_moment():
    """The rig's normal load changing in time (N(t) = M g + dN(t)): the generator's solve and
    jaxslip's SingleWheel(load_change=...) agree far inside the noise, with a rolling moment
    (which scales with N) as well; and the load change moves the rolling moment's run
    against a Coulomb friction of the same size at the static load, which it does not
    move (at a constant load the two are the same torque)."""
    n = 400
    ts = np.arange(n) / ir.FS
    load = 9.0 * np.sin(2 * np.pi * 0.5 * ts) * np.minimum(ts, 1.0)  # N, from 0, N0 = 19.6 N
    tau = ir.wheel_case("none:0", n, 1)[0]["torque"]
    moment = ir.wheel_run("rolling_moment", tau, load=load)
    plain = ir.wheel_run("none:0", tau, load=load)
    assert np.array_equal(plain["load_change"], load)
    cfg = js.SolverConfig("Kvaerno5", rtol=1e-9, atol=1e-11)
    base = js.SingleWheel(
        curve=js.PiecewiseLinear(mu_peak=0.8, lambda_peak=0.15),
        torque=js.Sampled(times=ts, values=tau),
        slip_eps=ir.W_EPS,
        load_change=js.Sampled(times=ts, values=load),
    )
    f = moment["truth"]["physics"]["f"]
    with_moment = js.AugmentedWheel(base, (fx.RollingResistanceMoment(f=f),))
    # the moment's smooth sign is w / sqrt(w^2 + s^2) there, tanh(w / s) here: 1e-3 sd apart
    for run, model, tol in ((plain, base, 1e-4), (moment, with_moment, 1e-2)):
        sol = js.simulate(model, ts=ts, t1=float(ts[-1]), config=cfg)
        assert sol.ok
        for c in ir.WHEEL_CHANNELS:
            err = np.max(np.abs(np.asarray(sol.state(c)) - run["truth"]["clean"][c]))
            assert err < tol * ir.WHEEL_SIGMA[c], (c, err / ir.WHEEL_SIGMA[c])  # 2e-6, 1e-3
    # Coulomb friction of the rolling moment's size at the static load: the same runs at a
    # constant load, apart under the schedule (by many noise sds).
    coulomb = js.AugmentedWheel(
        base, (fx.CoulombDrivetrainFriction(T_c=f * ir.W_LOAD * ir.W_RADIUS),)
    )  # fmt: skip
    steady = js.AugmentedWheel(
        js.SingleWheel(curve=base.curve, torque=base.torque, slip_eps=ir.W_EPS),
        (fx.RollingResistanceMoment(f=f),),
    )
    chi2 = {}
    for name, model in (("coulomb", coulomb), ("steady", steady)):
        sol = js.simulate(model, ts=ts, t1=float(ts[-1]), config=cfg)
        chi2[name] = sum(
            float(np.sum(((np.asarray(sol.state(c)) - moment["truth"]["clean"][c])
                          / ir.WHEEL_SIGMA[c]) ** 2))
            for c in ir.WHEEL_CHANNELS
        )  # fmt: skip
    # chi-square over 400 samples: 12.8 (measured), 9 = three noise sds accumulated
    assert chi2["coulomb"] > 9 and chi2["steady"] > 25
