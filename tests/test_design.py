"""Designing the run that separates two candidate models, or pins parameters
(jaxslip.design)."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxslip as js
from jaxslip import design
from jaxslip.design import criteria as design_criteria
from jaxslip.design import runs as design_runs
from jaxslip.vehicles import effects as fx

CURVE = js.SmoothPiecewiseLinear(mu_peak=0.8, lambda_peak=0.15)
LIMITS = design.InputLimits(duration=4.0, sample_rate=25.0, torque_max=9.0,
                            torque_rate_max=30.0, n_knots=9)  # fmt: skip
SIGMA = {"v": 0.01, "thetadot": 0.03}


def wheel(effect):
    base = js.SingleWheel(curve=CURVE, torque=js.Constant(0.0))
    return js.AugmentedWheel(base, (effect,))


def candidates(T_c=0.18, c_rr=0.03):
    # A torque on the wheel against a force on the body: alike while the wheel rolls (the
    # force is the torque over the radius), apart once it slips.
    coulomb = wheel(fx.CoulombDrivetrainFriction(T_c=T_c))
    return [
        design.Candidate("coulomb_drivetrain_friction", coulomb,
                         ("effects.0.T_c", "base.curve.mu_peak")),
        design.Candidate("rolling_resistance", wheel(fx.RollingResistance(c_rr=c_rr)),
                         ("effects.0.c_rr", "base.curve.mu_peak")),
    ]  # fmt: skip


def test_limits_are_met_by_construction():
    rng = np.random.default_rng(0)
    u = rng.uniform(-30, 30, LIMITS.n_knots)
    p = np.asarray(design.project_knots(u, LIMITS))
    assert p[0] == 0.0 and np.max(np.abs(p)) <= LIMITS.torque_max + 1e-12
    assert np.max(np.abs(np.diff(p))) <= LIMITS.torque_rate_max * LIMITS.knot_spacing + 1e-12
    inside = np.asarray(design.project_knots(p, LIMITS))
    np.testing.assert_array_equal(inside, p)  # a feasible profile is unchanged
    for ref in (design.chirp_input(LIMITS), design.steps_input(LIMITS)):
        assert np.max(np.abs(ref)) <= LIMITS.torque_max
        assert np.max(np.abs(np.diff(ref))) <= LIMITS.torque_rate_max * LIMITS.knot_spacing + 1e-12
    with pytest.raises(ValueError, match="InputLimits.torque_max must be a finite number > 0"):
        design.InputLimits(duration=1.0, sample_rate=10.0, torque_max=-1.0, torque_rate_max=1.0)
    with pytest.raises(ValueError, match="n_knots must be an integer >= 3"):
        design.InputLimits(duration=1.0, sample_rate=10.0, torque_max=1.0, torque_rate_max=1.0,
                           n_knots=2)  # fmt: skip


def test_the_discrimination_of_a_candidate_against_itself_is_zero_and_refits_absorb_a_shift():
    a, b = candidates()
    knots = design.chirp_input(LIMITS)
    with js.float64_mode():
        D = design.discrimination([a, a.__class__("copy", a.model, a.free)], knots, LIMITS, SIGMA)
    assert np.max(np.abs(D)) < 1e-12
    # The same effect at another size: the refit of its size removes the difference.
    shifted = design.Candidate("shifted", wheel(fx.CoulombDrivetrainFriction(T_c=0.25)), a.free)
    with js.float64_mode():
        D = design.discrimination([a, shifted], knots, LIMITS, SIGMA)
        raw = design.predict(a, knots, LIMITS, SIGMA), design.predict(shifted, knots, LIMITS, SIGMA)
    chi2_raw = sum(np.sum(((raw[0][c] - raw[1][c]) / SIGMA[c]) ** 2) for c in SIGMA)
    assert chi2_raw > 100 and D[0, 1] < 1e-3 * chi2_raw


def test_the_criterion_gradient_matches_finite_differences():
    cands = tuple(candidates())
    z = jnp.asarray(design.chirp_input(LIMITS) / LIMITS.torque_max * 0.8)
    h = 1e-5
    # One batch of starts: the point and its central differences along two knots (the
    # values come from the same compiled program as the gradient).
    shifts = [jnp.zeros_like(z).at[k].set(h) for k in (2, 5)]
    batch = jnp.stack([z] + [z + s for s in shifts] + [z - s for s in shifts])
    with js.float64_mode():
        cands_, _, sigma, config = design_criteria._checked(cands, SIGMA, None, "discriminate")
        vals, grads = design_criteria._value_and_grad(batch, cands_, LIMITS, tuple(SIGMA), sigma,
                                                      config, "discriminate")  # fmt: skip
    for i, k in enumerate((2, 5)):
        fd = (vals[1 + i] - vals[3 + i]) / (2 * h)
        assert float(grads[0, k]) == pytest.approx(float(fd), rel=2e-3, abs=1e-6)
    assert np.isfinite(vals[0])
    # Other values of the same structure (the candidates' sizes, the start): no retrace.
    n = design_criteria.TRACE_COUNTS["design_step"]
    with js.float64_mode():
        other, _, sigma, config = design_criteria._checked(tuple(candidates(T_c=0.25, c_rr=0.02)),
                                                           SIGMA, None, "discriminate")  # fmt: skip
        design_criteria._value_and_grad(0.5 * batch, other, LIMITS, tuple(SIGMA), sigma, config,
                                        "discriminate")  # fmt: skip
    assert design_criteria.TRACE_COUNTS["design_step"] == n


@pytest.mark.slow
def test_the_designed_run_separates_what_a_gentle_step_cannot():
    cands = candidates()
    with js.float64_mode():
        res = design.design_input(cands, LIMITS, SIGMA, starts=3, steps=15)
        n = design_criteria.TRACE_COUNTS["design_step"]
        step = design.steps_input(LIMITS, levels=(0.2, 0.0))  # a gentle step: no slip
        d_step = design.discrimination(cands, step, LIMITS, SIGMA)
        checked = design.check_separation(cands, res.knots, LIMITS, SIGMA)
        # A second design of the same shape (other values): no retrace.
        design.design_input(candidates(T_c=0.2, c_rr=0.02), LIMITS, SIGMA, starts=3, steps=2)
    print(res.to_dict())
    assert res.status == "successful" and res.limits_ok, res.limit_report
    off = lambda D: min(D[0, 1], D[1, 0])  # noqa: E731
    assert off(res.separation) > 25.0  # 5 noise sigmas or more on the whole run
    assert off(res.separation) > 20 * off(d_step)
    assert off(checked) > 0.5 * off(res.separation)  # the nonlinear refit agrees
    assert res.value >= res.reference_value  # the chirp is one of the starts
    assert design_criteria.TRACE_COUNTS["design_step"] == n


def test_errors_name_what_is_wrong():
    a, b = candidates()
    with pytest.raises(ValueError, match="needs two or more candidates, got 1"):
        design.design_input([a], LIMITS, SIGMA, steps=0)
    with pytest.raises(ValueError, match="candidate names must differ: coulomb"):
        design.design_input([a, a], LIMITS, SIGMA, steps=0)
    with pytest.raises(ValueError, match=r"sigma\['v'\] must be a finite number > 0"):
        design.design_input([a, b], LIMITS, {"v": 0.0}, steps=0)
    with pytest.raises(ValueError, match="criterion must be 'discriminate'"):
        design.design_input([a, b], LIMITS, SIGMA, criterion="a_optimal")
    with pytest.raises(ValueError, match="unknown parameter path 'effects.0.T_s'"):
        design.Candidate("x", a.model, ("effects.0.T_s",))
    robot = design.Candidate("robot", js.OmniRobot())
    with pytest.raises(
        ValueError,
        match=r"'robot' has 3 designed input\(s\) \(torques.0, torques.1, "
        r"torques.2\) and the limits design 1 \(InputLimits.n_inputs\)",
    ):
        design.predict(robot, np.zeros(9), LIMITS, ["V1"])
    with pytest.raises(ValueError, match="no torque input signal to design"):
        design.Candidate("closed", js.ClosedLoop(js.OmniRobot(), js.ModelBased(), js.Circle()))
    pose_limited = design.InputLimits(duration=4.0, sample_rate=25.0, torque_max=9.0,
                                      torque_rate_max=30.0, n_knots=9,
                                      position_max=1.0)  # fmt: skip
    with pytest.raises(ValueError, match="has nothing for the limit position_max"):
        design.predict(a, np.zeros(9), pose_limited, ["v"])
    with pytest.raises(ValueError, match="config.adjoint must be 'forward'"):
        design.design_input([a, b], LIMITS, SIGMA, steps=0, config=js.SolverConfig())
    wheel_only = design.Candidate("wheel", js.SingleWheel(curve=CURVE, torque=js.Constant(0.0)),
                                  ("curve.mu_peak", "curve.lambda_peak"))  # fmt: skip
    with pytest.raises(ValueError, match=r"prior_fisher must be a finite \(2, 2\) matrix"):
        design.design_input([wheel_only], LIMITS, {"v": 0.01}, criterion="d_optimal", steps=0,
                            prior_fisher=np.eye(3))  # fmt: skip


@pytest.mark.slow
def test_a_fisher_design_pins_the_parameters_better_than_the_chirp():
    c = design.Candidate("wheel", js.SingleWheel(curve=CURVE, torque=js.Constant(0.0)),
                         ("curve.mu_peak", "curve.lambda_peak"))  # fmt: skip
    limits = design.InputLimits(duration=2.0, sample_rate=25.0, torque_max=9.0,
                                torque_rate_max=30.0, n_knots=6)  # fmt: skip
    gentle = design.steps_input(limits, levels=(0.15, 0.0))  # the runs the user has: no slip
    with js.float64_mode():
        prior = design.fisher_information(c, gentle, limits, {"v": 0.01})
        res = design.design_input([c], limits, {"v": 0.01}, criterion="d_optimal", starts=2,
                                  steps=5, prior_fisher=prior)  # fmt: skip
    assert res.limits_ok and res.fisher.shape == (2, 2)
    assert np.linalg.slogdet(res.fisher + prior)[1] == pytest.approx(res.value, abs=1e-6)
    assert res.value >= res.reference_value
    se = res.relative_standard_errors
    # Below the traction peak only mu_peak / lambda_peak is seen: the gentle runs alone
    # leave the two undetermined (a singular information); with the designed run both are.
    assert se["before"]["curve.lambda_peak"] is None or se["before"]["curve.lambda_peak"] > 1
    for p in c.free:
        assert se["after"][p] is not None and se["after"][p] < 0.1, se


def test_speed_and_slip_limits_hold_on_the_designed_run():
    # A Fisher design of the peak wants the wheel past it; a slip limit keeps it below.
    c = design.Candidate("wheel", js.SingleWheel(curve=CURVE, torque=js.Constant(0.0)),
                         ("curve.mu_peak", "curve.lambda_peak"))  # fmt: skip
    kw = dict(duration=2.0, sample_rate=25.0, torque_max=9.0, torque_rate_max=30.0, n_knots=6)
    capped = design.InputLimits(**kw, slip_max=0.1, speed_max=2.0)
    with js.float64_mode():
        held = design.design_input([c], capped, {"v": 0.01}, criterion="d_optimal", starts=1,
                                   steps=5)  # fmt: skip
        chirp = design.chirp_input(capped)  # the reference before it is scaled into the limits
        slip_start = np.max(np.abs(design.predict(c, chirp, capped, ["slip"])["slip"]))
    slip_held = np.max(np.abs(held.predicted["wheel"]["slip"]))
    assert slip_start > 0.15  # the chirp passes the peak (0.15), and the limit
    # the penalty steers the optimisation; the result is scaled into the limits
    assert slip_held <= 0.1 and np.max(np.abs(held.predicted["wheel"]["v"])) <= 2.0
    assert held.limits_ok and held.limit_report["slip_over_max"] == 0.0
    assert "scaled by" in held.message or held.message == ""
    assert np.isfinite(held.value)
    with pytest.raises(ValueError, match=r"InputLimits.slip_max must be in \(0, 1\] or None"):
        design.InputLimits(**kw, slip_max=1.5)


@pytest.mark.slow
def test_the_fisher_information_of_a_fit_is_that_of_its_runs():
    c = design.Candidate("wheel", js.SingleWheel(curve=CURVE, torque=js.Constant(0.0)),
                         ("curve.mu_peak", "curve.lambda_peak"))  # fmt: skip
    limits = design.InputLimits(duration=2.0, sample_rate=25.0, torque_max=9.0,
                                torque_rate_max=30.0, n_knots=6)  # fmt: skip
    knots = design.chirp_input(limits)
    with js.float64_mode():
        data = design.predict(c, knots, limits, ["v"])
        model = c.with_input(design.knot_input(knots, limits))
        fit = js.fit_dynamics(model, data["t"], {"v": data["v"]}, params=list(c.free),
                              sigma=0.01)  # fmt: skip
        F = design.fisher_information(c, knots, limits, {"v": 0.01})
    np.testing.assert_allclose(design.fisher_from_fit(fit, c), F, rtol=1e-3)


def test_candidates_no_torque_profile_separates_are_reported_not_designed_for():
    # A friction torque on the wheel and rolling resistance as a wheel moment are the same
    # torque at the rig's constant load: no profile separates them.
    a = candidates()[0]
    moment = design.Candidate("rolling_resistance_moment",
                              wheel(fx.RollingResistanceMoment(f=0.18 / (2 * 9.80665 * 0.3))),
                              ("effects.0.f", "base.curve.mu_peak"))  # fmt: skip
    with js.float64_mode():
        res = design.design_input([a, moment], LIMITS, SIGMA, starts=2, steps=3)
    assert res.status == "inseparable" and not np.isfinite(res.value)
    assert res.inseparable == [("coulomb_drivetrain_friction", "rolling_resistance_moment")]
    assert "no torque profile within the limits separates" in res.message
    assert np.max(res.separation) < design.INSEPARABLE_CHI2


def test_a_candidate_that_holds_another_is_judged_the_other_way_only():
    coulomb = design.Candidate("c", wheel(fx.CoulombDrivetrainFriction(T_c=0.1)),
                               effect="coulomb_drivetrain_friction")  # fmt: skip
    stribeck = design.Candidate("s", wheel(fx.StribeckFriction()), effect="stribeck_friction")
    drag = design.Candidate("d", wheel(fx.QuadraticDrag()), effect="quadratic_drag")
    assert design_runs._holds(stribeck, coulomb) and not design_runs._holds(coulomb, stribeck)
    assert not design_runs._holds(drag, coulomb)
    assert not design_runs._holds(design.Candidate("x", coulomb.model), coulomb)  # no effect id


def test_the_fisher_information_from_a_fit_record_inverts_its_covariance():
    F = np.array([[40.0, -12.0], [-12.0, 9.0]])  # relative
    v = np.array([0.8, 0.15])
    cov = np.linalg.inv(F / np.outer(v, v))
    se = np.sqrt(np.diag(cov))
    R = cov / np.outer(se, se)
    names = ["curve.mu_peak", "curve.lambda_peak"]
    record = {"values": dict(zip(names, v, strict=True)),
              "standard_errors": dict(zip(names, se, strict=True)),
              "correlation": {a: {b: R[i, j] for j, b in enumerate(names)}
                              for i, a in enumerate(names)}}  # fmt: skip
    c = design.Candidate("wheel", js.SingleWheel(curve=CURVE, torque=js.Constant(0.0)),
                         tuple(names))  # fmt: skip
    np.testing.assert_allclose(design.fisher_from_record(record, c), F, rtol=1e-12)
    augmented = design.Candidate("aug", wheel(fx.ViscousBearingFriction()),
                                 tuple(f"base.{n}" for n in names))  # fmt: skip
    np.testing.assert_allclose(design.fisher_from_record(record, augmented), F, rtol=1e-12)
    with pytest.raises(ValueError, match=r"the fit record has no \['effects.0.b'\]"):
        design.fisher_from_record(record, design.Candidate("b", augmented.model,
                                                           ("effects.0.b",)))  # fmt: skip
    record["standard_errors"]["curve.lambda_peak"] = None
    with pytest.raises(ValueError, match=r"does not determine \['curve.lambda_peak'\]"):
        design.fisher_from_record(record, c)
