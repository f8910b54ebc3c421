"""Designs of several inputs: the omni robot's three torques within per-wheel limits and a
pose limit, and the wheel's normal load designed beside its torque (what no torque profile
can separate, a load schedule can)."""

import jax.numpy as jnp  # noqa: F401
import numpy as np
import pytest

import jaxslip as js
from jaxslip import design
from jaxslip.design import criteria as design_criteria
from jaxslip.design import runs as design_runs
from jaxslip.vehicles import effects as fx

CURVE = js.SmoothPiecewiseLinear(mu_peak=0.8, lambda_peak=0.15)

# The omni robot: three torques designed at once, within per-wheel limits and a pose limit.
ROBOT_LIMITS = design.InputLimits(duration=2.0, sample_rate=10.0, torque_max=(20.0, 20.0, 10.0),
                                  torque_rate_max=60.0, n_knots=5, n_inputs=3,
                                  position_max=0.05)  # fmt: skip
ROBOT_SIGMA = {"V1": 0.01, "V2": 0.01, "psidot": 0.01}


def robot_candidates():
    base = js.OmniRobot(curve=js.SmoothPiecewiseLinear(mu_peak=0.3), wheel_angles=False)
    plain = design.Candidate("baseline", base, ("curve.mu_peak",))
    drag = design.candidate_from_effect(
        {"id": "linear_drag", "label": "linear_drag", "parameters": {"c_v": 20.0}},
        base, ["curve.mu_peak"], channels=tuple(ROBOT_SIGMA),
    )  # fmt: skip
    return [plain, drag]


def test_robot_inputs_and_the_pose_limit():
    # The machinery of several inputs, without an optimisation: per-input amplitude and
    # rate limits, three signals placed, the pose limit watched and kept by scaling.
    cands = robot_candidates()
    assert cands[1].num_inputs == 3 and cands[1].model.effects
    ref = design.chirp_input(ROBOT_LIMITS)
    assert ref.shape == (3, 5) and np.all(ref[:, 0] == 0)
    assert np.all(np.max(np.abs(ref), axis=1) <= [20, 20, 10])
    assert not np.allclose(ref[0], ref[1])  # shifted in phase: the robot is driven, not turned
    rng = np.random.default_rng(1)
    p = design.project_knots(rng.uniform(-80, 80, (3, 5)), ROBOT_LIMITS)
    assert np.all(p[:, 0] == 0) and np.all(np.max(np.abs(p), axis=1) <= np.array([20, 20, 10]))
    assert np.max(np.abs(np.diff(p, axis=1))) <= 60.0 * ROBOT_LIMITS.knot_spacing + 1e-12
    np.testing.assert_array_equal(design.project_knots(np.asarray(p).ravel(), ROBOT_LIMITS),
                                  np.asarray(p).ravel())  # fmt: skip
    got = design.predict(cands[1], ref, ROBOT_LIMITS, ["X", "Y", "V1"], watched=True)
    dist = np.hypot(got["X"] - got["X"][0], got["Y"] - got["Y"][0])
    np.testing.assert_allclose(got["position"], dist, atol=1e-12)
    assert dist.max() > 0.05  # the chirp leaves the 5 cm box...
    config = design_criteria.DEFAULT_CONFIG
    scaled, factor = design_runs._into_state_limits(cands, ref, ROBOT_LIMITS, config)
    assert factor < 1.0  # ...so it is scaled into it
    for c in cands:
        q = design.predict(c, scaled, ROBOT_LIMITS, ["X", "Y"])
        assert np.max(np.hypot(q["X"] - q["X"][0], q["Y"] - q["Y"][0])) <= 0.05


@pytest.mark.slow
def test_robot_design_three_torques_within_the_pose_limit():
    # About 3 min on the 2-core CPU (the forward-mode gradient of 15 knots through two
    # robot solves compiles once).
    cands = robot_candidates()
    limits = design.InputLimits(duration=2.0, sample_rate=10.0, torque_max=(20.0, 20.0, 10.0),
                                torque_rate_max=60.0, n_knots=5, n_inputs=3,
                                position_max=0.3)  # fmt: skip
    res = design.design_input(cands, limits, ROBOT_SIGMA, starts=2, steps=3)
    assert res.knots.shape == (3, 5) and res.status == "successful"
    assert res.limits_ok, res.limit_report
    for c in cands:
        p = design.predict(c, res.knots, limits, ["X", "Y"])
        assert np.max(np.hypot(p["X"] - p["X"][0], p["Y"] - p["Y"][0])) <= 0.3 + 1e-9
    cols = res.input_columns(limits)
    assert list(cols) == ["t", "tau1", "tau2", "tau3"]
    np.testing.assert_allclose(cols["tau3"][[0, -1]], res.knots[2, [0, -1]])
    assert np.max(np.abs(cols["tau3"])) <= 10.0 + 1e-12
    assert res.value >= res.reference_value  # the chirp is start 0
    assert res.smallest_separation() > res.smallest_separation(reference=True)
    # the reference was scaled into the pose limit as the design was
    for c in cands:
        p = design.predict(c, res.reference_knots, limits, ["X", "Y"])
        assert np.max(np.hypot(p["X"] - p["X"][0], p["Y"] - p["Y"][0])) <= 0.3 + 1e-9
    from jaxslip.plot.design import torque

    fig = torque(res, limits)
    assert [ax.get_ylabel() for ax in fig.axes] == [f"wheel {i} torque (N m)" for i in (1, 2, 3)]


def test_a_load_schedule_separates_what_no_torque_can():
    # A Coulomb friction and a rolling moment of the same size at the static load are the
    # same torque under any torque profile (the benchmark's ambiguity); a run whose normal
    # load changes (SingleWheel.load_change, designed beside the torque) tells them apart.
    base = js.SingleWheel(curve=CURVE, torque=js.Constant(0.0))
    f = 0.05 / (float(base.normal_load) * float(base.radius))

    def cands(paths=()):
        return [
            design.Candidate("coulomb", js.AugmentedWheel(base, (fx.CoulombDrivetrainFriction(
                T_c=0.05),)), ("effects.0.T_c",), input_paths=paths),
            design.Candidate("moment", js.AugmentedWheel(base, (fx.RollingResistanceMoment(
                f=f),)), ("effects.0.f",), input_paths=paths),
        ]  # fmt: skip

    sigma = {"v": 0.09, "thetadot": 0.3}
    torque_only = design.InputLimits(duration=4.0, sample_rate=25.0, torque_max=10.0,
                                     torque_rate_max=200.0, n_knots=9)  # fmt: skip
    D = design.discrimination(cands(), design.chirp_input(torque_only), torque_only, sigma)
    assert np.max(D) < 1e-12  # measured 1e-23
    with_load = design.InputLimits(duration=4.0, sample_rate=25.0, torque_max=(10.0, 9.0),
                                   torque_rate_max=(200.0, 20.0), n_knots=9,
                                   n_inputs=2)  # fmt: skip
    paths = ("base.torque", "base.load_change")
    assert cands()[0].num_inputs == 1 and cands(paths)[0].num_inputs == 2
    knots = design.chirp_input(with_load)
    assert knots.shape == (2, 9) and np.max(np.abs(knots[1])) <= 9.0
    D = design.discrimination(cands(paths), knots, with_load, sigma)
    assert D[0, 1] > 3 and D[1, 0] > 3  # measured 6.5 and 3.9
    with pytest.raises(ValueError, match=r"input_paths \['base.load'\] are no input signals"):
        design.Candidate("x", cands()[0].model, input_paths=("base.load",))
