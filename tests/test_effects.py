"""The physical-effect library (jaxslip.vehicles.effects) on the single wheel (AugmentedWheel)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxslip as js
from jaxslip.vehicles import effects as fx

G = 9.80665
TORQUE = js.Trapezoid(peak=2.0, t_start=0.1, t_rise=0.5, t_hold=1.0, t_fall=0.5)


def wheel(**kw):
    return js.SingleWheel(curve=js.SmoothPiecewiseLinear(mu_peak=0.8), torque=TORQUE, **kw)


def rate(effects, y, t=0.7, base=None):
    m = js.AugmentedWheel(wheel() if base is None else base, tuple(effects))
    return np.asarray(m.vector_field(jnp.asarray(t), jnp.asarray(y, dtype=float), None))


# A state rolling without slip at 1 m/s (v = r thetadot): no traction force acts.
ROLLING = [0.0, 1.0, 0.0, 1.0 / 0.3]


def test_library_lists_every_effect_with_description_and_parameters():
    infos = fx.list_effects()
    ids = [i["id"] for i in infos]
    assert len(ids) >= 17 and len(set(ids)) == len(ids)
    assert {"stribeck_friction", "actuator_rate_limit"} <= set(ids)
    for i in infos:
        assert i["description"] and "\n" not in i["description"]
        cls = fx.EFFECTS[i["id"]]
        for p in i["parameters"]:
            assert hasattr(cls(), p), (i["id"], p)
        assert fx.effect_id(cls()) == i["id"]


def test_no_effects_is_the_wheel_itself():
    base = wheel()
    aug = js.AugmentedWheel(base, ())
    y = jnp.array([0.1, 0.5, 0.2, 3.0])
    np.testing.assert_array_equal(aug.vector_field(0.7, y, None), base.vector_field(0.7, y, None))
    # The solve of test_actuator_lag_at_zero_is_exactly_absent's reference (one program).
    cfg = js.SolverConfig(solver="Rodas4", rtol=1e-9, atol=1e-11)
    ts = np.linspace(0.0, 1.0, 11)
    a = js.simulate(aug, ts=ts, t1=1.0, config=cfg)
    b = js.simulate(base, ts=ts, t1=1.0, config=cfg)
    np.testing.assert_allclose(a.ys, b.ys, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    "effect, dv, dw",
    [
        # Rolling at 1 m/s with no traction: only the effect's force/torque changes anything.
        (fx.RollingResistance(c_rr=0.02), -0.02 * 2.0 * G / 2.0, 0.0),
        (fx.QuadraticDrag(c_d=0.5), -0.5 * 1.0 * np.sqrt(1 + 1e-4) / 2.0, 0.0),
        (fx.LinearDrag(c_v=0.4), -0.4 * 1.0 / 2.0, 0.0),
        (fx.GroundSlope(angle=0.05, mass=2.0), -G * np.sin(0.05), 0.0),
        (fx.ViscousBearingFriction(b=0.01), 0.0, -0.01 * (1 / 0.3) / 0.09),
        (fx.CoulombDrivetrainFriction(T_c=0.1), 0.0, -0.1 * np.tanh((1 / 0.3) / 0.01) / 0.09),
        # My = f N r on the wheel (N = 2 G, r = 0.3, J = 0.09).
        (
            fx.RollingResistanceMoment(f=0.03),
            0.0,
            -0.03 * 2.0 * G * 0.3 * np.tanh((1 / 0.3) / 0.01) / 0.09,
        ),  # fmt: skip
    ],
)
def test_forces_and_torques_by_hand(effect, dv, dw):
    base = js.SingleWheel(curve=js.SmoothPiecewiseLinear(mu_peak=0.8), torque=js.Constant(0.0))
    d0 = rate([], ROLLING, base=base)
    d1 = rate([effect], ROLLING, base=base)
    np.testing.assert_allclose(d1[1] - d0[1], dv, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(d1[3] - d0[3], dw, rtol=1e-9, atol=1e-12)


def test_torque_saturation():
    base = js.SingleWheel(torque=js.Constant(3.0))
    d0 = rate([], [0, 0, 0, 0], base=base)
    d1 = rate([fx.TorqueSaturation(tau_max=1.0)], [0, 0, 0, 0], base=base)
    assert d0[3] == pytest.approx(3.0 / 0.09)
    assert d1[3] == pytest.approx(np.tanh(3.0) / 0.09)


def test_actuator_lag_follows_a_first_order_response():
    # Wheel held still by a huge inertia; the lagged torque is tau (1 - exp(-t / T)).
    base = js.SingleWheel(torque=js.Step(t_step=0.0, before=0.0, after=2.0), inertia=1e9)
    m = js.AugmentedWheel(base, (fx.ActuatorLag(T=0.2),))
    assert m.state_names == ("x", "v", "theta", "thetadot", "tau_m")
    y0 = jnp.zeros(5)
    ts = jnp.linspace(0.0, 1.0, 11)
    sol = js.simulate(m, y0, ts=ts, t1=1.0, config=js.SolverConfig(rtol=1e-10, atol=1e-12))
    np.testing.assert_allclose(sol.ys[:, 4], 2.0 * (1 - np.exp(-ts / 0.2)), atol=1e-8)
    out = m.evaluate_outputs(sol.ts, sol.ys)
    np.testing.assert_allclose(out["torque"], sol.ys[:, 4])


def test_radius_error_changes_the_slip():
    m = js.AugmentedWheel(wheel(), (fx.RadiusError(delta=0.1),))
    y = jnp.array(ROLLING)  # rolling for the nominal radius: slips for the true one
    slip = m.outputs(0.0, y)["slip"]
    r_true = 0.33
    w, ground = 1 / 0.3, 1 / r_true
    assert slip == pytest.approx((w - ground) / w, rel=1e-4)


def test_load_transfer_is_consistent_with_the_acceleration():
    m = js.AugmentedWheel(wheel(), (fx.LoadTransfer(k=0.3, mass=2.0),))
    y = jnp.array([0.0, 0.5, 0.0, 2.5])  # slipping forward: accelerating
    out = m.outputs(0.7, y)
    a = m.vector_field(0.7, y, None)[1]
    assert float(out["normal_load"]) == pytest.approx(2.0 * G + 0.3 * 2.0 * float(a), rel=1e-12)
    assert out["normal_load"] > 2.0 * G


def test_peak_slip_shift_moves_the_peak():
    curve = js.SmoothPiecewiseLinear(mu_peak=0.8, lambda_peak=0.15)
    shifted = fx.PeakSlipShift(scale=1.5).curve(curve)
    mu0, s0 = curve.peak()
    mu1, s1 = shifted.peak()
    assert mu1 == pytest.approx(mu0) and s1 == pytest.approx(1.5 * s0)
    assert shifted(0.3) == pytest.approx(curve(0.2))


def test_sensor_effects_change_only_the_measurement():
    eff = (fx.SensorBias(bias=0.05, channel="v"), fx.SensorScale(scale_error=0.1, channel="v"))
    m = js.AugmentedWheel(wheel(), eff)
    y = jnp.array([0.0, 1.0, 0.0, 4.0])
    np.testing.assert_array_equal(m.vector_field(0.7, y, None), wheel().vector_field(0.7, y, None))
    assert m.outputs(0.7, y)["v_measured"] == pytest.approx((1.0 + 0.05) * 1.1)
    ts = jnp.linspace(0, 1, 5)
    ys = jnp.tile(y, (5, 1))
    meas = m.measured(ts, ys)
    np.testing.assert_allclose(meas["v"], 1.155)
    np.testing.assert_allclose(meas["thetadot"], 4.0)


def test_gradients_are_finite_at_standstill():
    # Every effect's parameters, differentiated at rest (v = thetadot = 0): the smooth signs
    # keep the resistances differentiable there.
    y0 = jnp.zeros(4)
    for info in fx.list_effects():
        e = fx.EFFECTS[info["id"]]()
        m = js.AugmentedWheel(wheel(), (e,))
        y = jnp.concatenate([y0, m.default_initial_state()[4:]])

        def f(mm, y=y):
            return jnp.sum(mm.vector_field(0.0, y, None) ** 2) + sum(
                jnp.sum(v) for v in mm.outputs(0.0, y).values()
            )

        g = jax.grad(f)(m)
        leaves = jax.tree.leaves(g)
        assert all(bool(jnp.all(jnp.isfinite(x))) for x in leaves), info["id"]


def test_bad_parameters_are_rejected():
    with pytest.raises(ValueError, match="c_rr must be >= 0"):
        fx.RollingResistance(c_rr=-0.1)
    with pytest.raises(ValueError, match="T must be >= 0"):
        fx.ActuatorLag(T=-0.1)
    with pytest.raises(ValueError, match="delta must be in"):
        fx.RadiusError(delta=0.7)
    with pytest.raises(ValueError, match="StribeckFriction.w_s must be > 0"):
        fx.StribeckFriction(w_s=0.0)
    with pytest.raises(ValueError, match="StribeckFriction.T_s must be >= 0"):
        fx.StribeckFriction(T_s=-0.1)
    with pytest.raises(ValueError, match="ActuatorRateLimit.R must be > 0"):
        fx.ActuatorRateLimit(R=0.0)
    with pytest.raises(TypeError, match="effects\\[0\\]"):
        js.AugmentedWheel(wheel(), (js.Constant(1.0),))


@pytest.mark.slow
def test_effect_parameter_recovered_through_fit_dynamics():
    # The identification machinery reaches effect parameters by dotted path.
    cfg = js.SolverConfig("Rodas4", rtol=1e-8, atol=1e-10, adjoint="forward")
    true = js.AugmentedWheel(wheel(), (fx.RollingResistance(c_rr=0.05),))
    ts = np.linspace(0.0, 2.5, 101)
    sol = js.simulate(true, ts=ts, t1=2.5, config=cfg)
    data = {"v": np.asarray(sol.state("v")), "thetadot": np.asarray(sol.state("thetadot"))}
    start = js.AugmentedWheel(wheel(), (fx.RollingResistance(c_rr=0.02),))
    fit = js.fit_dynamics(start, ts, data, params=["effects.0.c_rr"], sigma=1e-3, config=cfg)
    assert fit.success, fit.summary()
    assert fit.values["effects.0.c_rr"] == pytest.approx(0.05, rel=1e-4)


def test_cli_lists_the_effects(capsys):
    import json

    from jaxslip.cli import main

    assert main(["effects"]) == 0
    out = capsys.readouterr().out
    for info in fx.list_effects():
        assert info["id"] in out and info["description"] in out
    assert main(["effects", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == fx.list_effects()


# --------------------------------------------------------------------------------------
# The robot


def robot(**kw):
    return js.OmniRobot(curve=js.SmoothPiecewiseLinear(mu_peak=0.3), wheel_angles=False, **kw)


def test_robot_with_no_effects_is_the_robot():
    base = robot(torques=(js.Constant(5.0), js.Constant(-3.0), js.Constant(1.0)))
    aug = js.AugmentedOmniRobot(base, ())
    y = jnp.array([0.1, 0.2, 0.3, 0.5, -0.2, 0.1, 4.0, 2.0, 1.0])
    np.testing.assert_array_equal(aug.vector_field(0.1, y, None), base.vector_field(0.1, y, None))
    assert aug.state_names == base.state_names


def test_torque_limit_clips_where_saturation_bends():
    lim, sat = fx.TorqueLimit(tau_max=2.0), fx.TorqueSaturation(tau_max=2.0)
    tau = jnp.array([-5.0, -1.0, 0.5, 1.9, 2.5])
    np.testing.assert_array_equal(lim.drive(tau, 0.0, None), [-2.0, -1.0, 0.5, 1.9, 2.0])
    assert float(sat.drive(jnp.asarray(1.9), 0.0, None)) < 1.5  # tanh bends well below
    base = js.SingleWheel(curve=js.SmoothPiecewiseLinear(mu_peak=0.8), torque=js.Constant(3.0))
    d = rate([fx.TorqueLimit(tau_max=2.0)], ROLLING, base=base)
    d0 = rate([], ROLLING, base=base)
    np.testing.assert_allclose(d[3] - d0[3], (2.0 - 3.0) / 0.09, rtol=1e-12)
    with pytest.raises(ValueError, match="TorqueLimit.tau_max"):
        fx.TorqueLimit(tau_max=0.0)


def test_rolling_resistance_moment_is_coulomb_friction_at_constant_load_only():
    # At a constant normal load the moment f N r is a Coulomb torque T_c = f N r ...
    base = js.SingleWheel(curve=js.SmoothPiecewiseLinear(mu_peak=0.8), torque=js.Constant(1.0))
    y = [0.0, 0.5, 0.0, 2.5]  # slipping forward
    T_c = 0.03 * 2.0 * G * 0.3
    d_moment = rate([fx.RollingResistanceMoment(f=0.03)], y, base=base)
    d_coulomb = rate([fx.CoulombDrivetrainFriction(T_c=T_c)], y, base=base)
    np.testing.assert_allclose(d_moment, d_coulomb, rtol=1e-12)
    # ... but it follows the load where the load changes (here by load transfer), the
    # Coulomb torque does not.
    lt = fx.LoadTransfer(k=0.3, mass=2.0)
    m = js.AugmentedWheel(base, (lt, fx.RollingResistanceMoment(f=0.03)))
    N = float(m.outputs(0.7, jnp.asarray(y))["normal_load"])
    assert abs(N - 2.0 * G) > 0.1
    d_moment = rate([lt, fx.RollingResistanceMoment(f=0.03)], y, base=base)
    d_coulomb = rate([lt, fx.CoulombDrivetrainFriction(T_c=T_c)], y, base=base)
    d_none = rate([lt], y, base=base)
    np.testing.assert_allclose(d_moment[3] - d_none[3], -0.03 * N * 0.3 * np.tanh(2.5 / 0.01)
                               / 0.09, rtol=1e-9)  # fmt: skip
    assert abs(d_moment[3] - d_coulomb[3]) > 1e-3


def test_robot_resistances_by_hand():
    base = robot()
    V = jnp.array([0.8, 0.3, 0.2])
    y = base.rolling_state(jnp.array([0.0, 0.0, 0.4]), V)  # rolling: no traction force
    d0 = np.asarray(base.vector_field(0.0, y, None))
    R = np.asarray(base.jacobian())
    M = np.array([50.0, 50.0, 5.0])
    N = np.asarray(base.wheel_loads)
    # Rolling resistance at each contact, against that wheel's ground speed, like traction.
    rr = js.AugmentedOmniRobot(base, (fx.RollingResistance(c_rr=0.02),))
    F = 0.02 * N * np.tanh(0.1 * (R @ np.asarray(V)) / fx.V_SMOOTH)
    np.testing.assert_allclose(rr.vector_field(0.0, y, None)[3:6] - d0[3:6], -0.1 * R.T @ F / M)
    # Drag on the body's translational velocity.
    dr = js.AugmentedOmniRobot(base, (fx.QuadraticDrag(c_d=0.5),))
    speed = np.sqrt(0.8**2 + 0.3**2 + fx.V_SMOOTH**2)
    want = np.array([-0.5 * speed * 0.8, -0.5 * speed * 0.3, 0.0]) / M
    np.testing.assert_allclose(dr.vector_field(0.0, y, None)[3:6] - d0[3:6], want)
    ld = js.AugmentedOmniRobot(base, (fx.LinearDrag(c_v=0.7),))
    want = np.array([-0.7 * 0.8, -0.7 * 0.3, 0.0]) / M
    np.testing.assert_allclose(ld.vector_field(0.0, y, None)[3:6] - d0[3:6], want)
    # Slope along world X, seen in the body frame at heading 0.4 rad.
    sl = js.AugmentedOmniRobot(base, (fx.GroundSlope(angle=0.05, mass=50.0),))
    f = -50.0 * G * np.sin(0.05)
    want = np.array([f * np.cos(0.4), -f * np.sin(0.4), 0.0]) / M
    np.testing.assert_allclose(sl.vector_field(0.0, y, None)[3:6] - d0[3:6], want, rtol=1e-12)
    # Rolling resistance as a moment on each wheel: f N_i r sign(w_i), on the wheel rates.
    mo = js.AugmentedOmniRobot(base, (fx.RollingResistanceMoment(f=0.02),))
    w = np.asarray(base.wheel_rates(y))
    J = np.broadcast_to(np.asarray(base.wheel_inertia), (3,))
    want = -0.02 * N * 0.1 * np.tanh(w / fx.W_SMOOTH) / J
    got = np.asarray(mo.vector_field(0.0, y, None))[-3:] - d0[-3:]
    np.testing.assert_allclose(got, want, rtol=1e-12)


@pytest.mark.slow
def test_robot_actuator_lag_adds_one_state_per_wheel_and_works_in_closed_loop():
    base = robot()
    aug = js.AugmentedOmniRobot(base, (fx.ActuatorLag(T=0.3),))
    assert aug.state_names[-3:] == ("tau_m1", "tau_m2", "tau_m3")
    ref = js.Circle(radius=2.0, period=20.0)
    ctrl = js.ModelBased(kp=1.0, kv=2.0)
    cfg = js.SolverConfig("Rodas5", rtol=1e-8, atol=1e-10)
    errs = []
    for plant in (base, aug):
        cl = js.ClosedLoop(plant, ctrl, ref)
        sol = js.simulate(cl, cl.initial_state("rest"), t1=4.0, n_save=41, config=cfg)
        assert sol.failures() == []
        errs.append(np.asarray(cl.evaluate_outputs(sol.ts, sol.ys)["tracking_error"]).max())
    assert errs[1] > 1.2 * errs[0]  # the law does not know the motors lag (0.32 vs 0.24 m)


def test_robot_refuses_load_transfer():
    with pytest.raises(ValueError, match="not modelled for the robot"):
        js.AugmentedOmniRobot(robot(), (fx.LoadTransfer(),))


def test_actuator_lag_at_zero_is_exactly_absent_with_finite_gradients():
    """T = 0 is no lag: the wheel's own solution, and d/dT stays finite there."""
    import jax

    base = wheel()
    cfg = js.SolverConfig(solver="Rodas4", rtol=1e-9, atol=1e-11)
    ts = np.linspace(0.0, 1.0, 11)
    ref = js.simulate(base, ts=ts, t1=1.0, config=cfg)
    lagged = js.AugmentedWheel(base, (fx.ActuatorLag(T=0.0),))
    sol = js.simulate(lagged, ts=ts, t1=1.0, config=cfg)
    np.testing.assert_allclose(np.asarray(sol.ys)[:, :4], np.asarray(ref.ys), rtol=1e-7,
                               atol=1e-9)  # fmt: skip

    def f(T):
        m = js.AugmentedWheel(base, (fx.ActuatorLag(T=T),))
        y = m.vector_field(0.5, m.default_initial_state() + 0.1, None)
        return jnp.sum(y)

    g = jax.grad(f)(0.0)
    assert np.isfinite(float(g))


def test_discovered_terms_are_absent_at_zero_and_act_as_written():
    base = wheel()
    terms = fx.DiscoveredTerms.library(robot=False)
    zero = js.AugmentedWheel(
        base, (fx.DiscoveredTerms(terms=terms, coefficients=np.zeros(len(terms))),)
    )
    y = jnp.asarray([0.0, 2.0, 0.0, 5.0])
    np.testing.assert_allclose(zero.vector_field(0.3, y, None), base.vector_field(0.3, y, None))
    c = np.zeros(len(terms))
    c[terms.index("F: v")] = -0.5  # a linear body damping, -0.5 v N
    m = js.AugmentedWheel(base, (fx.DiscoveredTerms(terms=terms, coefficients=c),))
    dv = m.vector_field(0.3, y, None)[1] - base.vector_field(0.3, y, None)[1]
    assert float(dv) == pytest.approx(-0.5 * 2.0 / float(base.mass))
    formula = fx.DiscoveredTerms.formula([{"term": "F: v", "coefficient": -0.5}])
    assert formula == "F += -0.5 v"


# --------------------------------------------------------------------------------------
# Stribeck friction and the actuator rate limit


def stribeck_np(w, T_c, T_s, w_s, b):
    """Armstrong-Helouvry's static Stribeck torque (Gaussian decay), the smooth sign of the
    Coulomb effect."""
    w = np.asarray(w, dtype=float)
    level = T_c + (T_s - T_c) * np.exp(-((w / w_s) ** 2))
    return level * np.tanh(w / fx.W_SMOOTH) + b * w


def test_stribeck_with_equal_levels_is_coulomb_plus_viscous():
    st = fx.StribeckFriction(T_c=0.1, T_s=0.1, w_s=0.5, b=0.02)
    cv = (fx.CoulombDrivetrainFriction(T_c=0.1), fx.ViscousBearingFriction(b=0.02))
    for y in (ROLLING, [0.0, 0.5, 0.0, 2.5], [0.0, -0.2, 0.0, -0.3], [0.0, 0.0, 0.0, 0.0],
              [0.0, 0.01, 0.0, 0.004]):  # fmt: skip
        np.testing.assert_allclose(rate([st], y), rate(cv, y), rtol=1e-12, atol=1e-12)
    # Along a solve (the trapezoid drives the wheel from rest through slip and back).
    cfg = js.SolverConfig(solver="Rodas4", rtol=1e-9, atol=1e-11)
    ts = np.linspace(0.0, 1.0, 11)
    a = js.simulate(js.AugmentedWheel(wheel(), (st,)), ts=ts, t1=1.0, config=cfg)
    b = js.simulate(js.AugmentedWheel(wheel(), cv), ts=ts, t1=1.0, config=cfg)
    assert a.failures() == [] and b.failures() == []
    np.testing.assert_allclose(np.asarray(a.ys), np.asarray(b.ys), rtol=1e-7, atol=1e-9)


def test_stribeck_torque_at_low_and_high_rates():
    p = dict(T_c=0.1, T_s=0.25, w_s=2.0, b=0.003)
    st = fx.StribeckFriction(**p)
    w = np.array([-40.0, -3.0, -0.1, -1e-3, 0.0, 1e-3, 0.05, 0.1, 1.0, 2.0, 5.0, 40.0])
    np.testing.assert_allclose(st.friction(jnp.asarray(w)), stribeck_np(w, **p), rtol=1e-12,
                               atol=1e-15)  # fmt: skip
    # |w| << w_s (but >> the smooth sign's 0.01 rad/s): the breakaway level T_s ...
    low = np.asarray(st.friction(jnp.array([-0.1, 0.05, 0.1])))
    np.testing.assert_allclose(np.abs(low), 0.25, rtol=2e-3)
    np.testing.assert_array_equal(np.sign(low), [-1, 1, 1])
    # ... |w| >> w_s: Coulomb plus viscous.
    high = np.asarray(st.friction(jnp.array([-40.0, 20.0, 40.0])))
    np.testing.assert_allclose(high, np.array([-1, 1, 1]) * (0.1 + 0.003 * np.array([40, 20, 40])),
                               rtol=1e-12)  # fmt: skip
    # On the wheel (rolling, no traction, no command): J thetadot' = -friction.
    base = js.SingleWheel(curve=js.SmoothPiecewiseLinear(mu_peak=0.8), torque=js.Constant(0.0))
    for wk in (-3.0, 0.1, 1 / 0.3, 12.0):
        y = [0.0, 0.3 * wk, 0.0, wk]
        d = rate([st], y, base=base) - rate([], y, base=base)
        np.testing.assert_allclose(d[3], -stribeck_np(wk, **p) / 0.09, rtol=1e-9)
        assert d[1] == 0.0


def test_robot_stribeck_friction_per_wheel():
    base = robot()
    V = jnp.array([0.8, 0.3, 0.2])
    y = base.rolling_state(jnp.array([0.0, 0.0, 0.4]), V)
    p = dict(T_c=0.2, T_s=0.5, w_s=3.0, b=0.01)
    aug = js.AugmentedOmniRobot(base, (fx.StribeckFriction(**p),))
    assert aug.state_names == base.state_names
    w = np.asarray(base.wheel_rates(y))
    assert len(set(np.sign(w))) == 2  # wheels turning both ways
    J = np.broadcast_to(np.asarray(base.wheel_inertia), (3,))
    got = (
        np.asarray(aug.vector_field(0.0, y, None))[-3:]
        - np.asarray(base.vector_field(0.0, y, None))[-3:]
    )
    np.testing.assert_allclose(got, -stribeck_np(w, **p) / J, rtol=1e-9)


def test_stribeck_gradients_are_finite_at_standstill():
    y0 = jnp.zeros(4)  # at rest: w = 0

    def f(e, y):
        m = js.AugmentedWheel(wheel(), (e,))
        return jnp.sum(m.vector_field(0.3, y, None) ** 2)

    for e in (fx.StribeckFriction(), fx.StribeckFriction(T_c=0.1, T_s=0.1, w_s=0.5, b=0.0),
              fx.StribeckFriction(**fx.StribeckFriction.neutral)):  # fmt: skip
        g_e, g_y = jax.grad(f, argnums=(0, 1))(e, y0)
        for x in (*jax.tree.leaves(g_e), g_y):
            assert bool(jnp.all(jnp.isfinite(x))), e
    # The slope through w = 0 is the smooth sign's: T_s / W_SMOOTH + b.
    st = fx.StribeckFriction(T_c=0.1, T_s=0.25, w_s=2.0, b=0.003)
    assert float(jax.grad(st.friction)(0.0)) == pytest.approx(0.25 / fx.W_SMOOTH + 0.003)
    g = jax.grad(lambda e: e.friction(jnp.asarray(0.0)))(st)
    assert all(np.isfinite(float(x)) for x in jax.tree.leaves(g))


def _rate_limited_step(after):
    # As for the lag: the wheel held still by a huge inertia, a step in the command at 0.
    base = js.SingleWheel(torque=js.Step(t_step=0.0, before=0.0, after=after), inertia=1e9)
    m = js.AugmentedWheel(base, (fx.ActuatorRateLimit(R=4.0, T_f=0.05),))
    ts = jnp.linspace(0.0, 1.0, 101)
    cfg = js.SolverConfig(rtol=1e-10, atol=1e-12)
    sol = js.simulate(m, jnp.zeros(5), ts=ts, t1=1.0, config=cfg)
    assert sol.failures() == []
    return m, np.asarray(sol.ts), np.asarray(sol.ys)


def test_actuator_rate_limit_ramps_large_steps_and_passes_small_ones():
    m, ts, ys = _rate_limited_step(2.0)  # 2 N m >> R T_f = 0.2 N m
    assert m.state_names == ("x", "v", "theta", "thetadot", "tau_r")
    tau = ys[:, 4]
    slope = np.diff(tau) / np.diff(ts)
    assert slope.max() <= 4.0 * (1 + 1e-6) and slope.min() >= -1e-9
    # It ramps at R (the step takes about 2 / R = 0.5 s, where a lag of T_f takes 0.05 s) ...
    early = ts <= 0.3
    np.testing.assert_allclose(tau[early], 4.0 * ts[early], rtol=1e-3, atol=1e-6)
    # ... and settles on the command (the last 0.2 N m within T_f: 1 - 2e-6 at 1 s).
    assert 2.0 - 1e-5 < tau[-1] < 2.0
    out = m.evaluate_outputs(jnp.asarray(ts), jnp.asarray(ys))
    np.testing.assert_allclose(out["torque"], tau)
    # A step far below R T_f follows the first-order response of time constant T_f.
    _, ts, ys = _rate_limited_step(1e-4)
    np.testing.assert_allclose(ys[:, 4], 1e-4 * (1 - np.exp(-ts / 0.05)), atol=1e-9)  # 1e-5 of it


def test_actuator_rate_limit_rate_is_clipped_per_wheel_and_off_at_zero():
    rl = fx.ActuatorRateLimit(R=3.0, T_f=0.1)
    tau, z = jnp.array([5.0, -0.01, 0.2]), jnp.array([0.0, 0.0, 0.3])
    want = 3.0 * np.tanh((np.asarray(tau) - np.asarray(z)) / 0.3)
    np.testing.assert_allclose(rl.drive_rate(tau, z), want, rtol=1e-12)
    assert np.all(np.abs(np.asarray(rl.drive_rate(jnp.array([1e3, -1e3]), jnp.zeros(2)))) <= 3.0)
    aug = js.AugmentedOmniRobot(robot(torques=(js.Constant(5.0), js.Constant(-0.01),
                                               js.Constant(0.2))), (rl,))  # fmt: skip
    assert aug.state_names[-3:] == ("tau_r1", "tau_r2", "tau_r3")
    y = jnp.concatenate([aug.base.default_initial_state(), z])
    np.testing.assert_allclose(aug.vector_field(0.0, y, None)[-3:], want, rtol=1e-12)
    # T_f = 0 (its neutral): exactly absent, and d/dR, d/dT_f finite there.
    off = js.AugmentedWheel(wheel(), (fx.ActuatorRateLimit(**fx.ActuatorRateLimit.neutral),))
    y = jnp.array([0.1, 0.5, 0.2, 3.0, 0.7])
    d = off.vector_field(0.7, y, None)
    np.testing.assert_array_equal(d[:4], wheel().vector_field(0.7, y[:4], None))
    assert float(d[4]) == 0.0

    def f(R, T_f):
        m = js.AugmentedWheel(wheel(), (fx.ActuatorRateLimit(R=R, T_f=T_f),))
        return jnp.sum(m.vector_field(0.7, y, None))

    for R, T_f in ((1e6, 0.0), (3.0, 0.0), (3.0, 0.05), (0.0, 0.05)):
        g = jax.grad(f, argnums=(0, 1))(jnp.asarray(R), jnp.asarray(T_f))
        assert all(np.isfinite(float(x)) for x in g), (R, T_f)


def test_actuator_rate_limit_bandwidth_floor():
    # T_min floors the small-signal time constant at hypot(T_f, T_min) while the effect is
    # on; T_f = 0 is still exactly absent, and the gradient is finite as T_f -> 0.
    tau, z = jnp.array([0.3]), jnp.array([0.0])
    for T_f in (0.05, 1e-9):
        rl = fx.ActuatorRateLimit(R=80.0, T_f=T_f, T_min=0.005)
        want = 80.0 * np.tanh(0.3 / (80.0 * np.hypot(T_f, 0.005)))
        np.testing.assert_allclose(rl.drive_rate(tau, z), [want], rtol=1e-12)
    assert float(fx.ActuatorRateLimit(R=80.0, T_f=0.0, T_min=0.005).drive_rate(tau, z)[0]) == 0.0
    g = jax.grad(lambda T: fx.ActuatorRateLimit(R=80.0, T_f=T, T_min=0.005).drive_rate(tau, z)[0])
    for T in (1e-12, 0.0, 0.02):
        assert np.isfinite(float(g(jnp.asarray(T))))
    assert "T_min" not in fx.ActuatorRateLimit.fitted_parameters()
    with pytest.raises(ValueError, match="ActuatorRateLimit.T_min must be >= 0"):
        fx.ActuatorRateLimit(T_min=-1.0)


def test_new_effects_are_diagnosis_candidates():
    from jaxslip.identification.diagnosis import candidate_effects

    for model, chans in ((wheel(), ["v", "thetadot"]), (robot(), ["V1"])):
        cands = {fx.effect_id(c): c for c in candidate_effects(model, chans)}
        st, rl = cands["stribeck_friction"], cands["actuator_rate_limit"]
        # Stribeck starts absent; the rate limit is absent at T_f = 0 and starts limiting.
        for p, v in fx.StribeckFriction.neutral.items():
            assert float(getattr(st, p)) == v
        assert float(rl.T_f) == 0.02 and 0 < float(rl.R) < fx.ActuatorRateLimit.neutral["R"]
        assert float(rl.T_min) == pytest.approx(0.005)  # half the 10 ms default interval
    assert fx.StribeckFriction.fitted_parameters() == ("T_c", "T_s", "w_s", "b")
    assert fx.ActuatorRateLimit.fitted_parameters() == ("R", "T_f")


def test_a_fit_outside_an_effects_physical_range_is_implausible():
    # Outside the range by more than PLAUSIBLE_Z standard errors; at a bound within its
    # errors (a Stribeck friction with no viscous part) it is plausible.
    S = fx.StribeckFriction
    assert S.implausible({"T_c": 0.1, "T_s": 0.2, "w_s": 0.05, "b": 0.0}) == []
    assert S.implausible({"b": -0.002}, {"b": 0.001}) == []  # 2 SE below zero
    (why,) = S.implausible({"T_s": -3.38, "b": 0.01}, {"T_s": 0.5, "b": 0.001})
    assert why.startswith("StribeckFriction.T_s = -3.38 +- 0.5 outside") and "[0, inf]" in why
    assert fx.RollingResistance.implausible({"c_rr": 0.9}) != []  # above the upper bound
    assert fx.RadiusError.implausible({"delta": -0.02}) == []  # signed: either way
    assert fx.ViscousBearingFriction.implausible({"b": np.nan}) != []
    # Per wheel (the robot): one wheel out is enough, NaN errors count as none.
    assert fx.CoulombDrivetrainFriction.implausible(
        {"T_c": np.array([0.1, -0.3, 0.1])}, {"T_c": np.array([0.01, np.nan, 0.01])}
    )
    # Every fitted parameter with a physical sign has a range; none names a parameter
    # that does not exist.
    for name, cls in fx.EFFECTS.items():
        assert set(cls.plausible) <= set(cls.fitted_parameters()), name
