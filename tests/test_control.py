"""Controllers of Balakrishna & Ghosal, Sec. V: Cartesian PID (eq. (14)-(15)) and the
model-based law (eq. (16)) against hand computation, the exact error dynamics of the
model-based law on the ideal-rolling plant, per-axis gains and the input checks.

Hand inverse of eq. (15)'s map: [R]^T [R] = diag(3/2, 3/2, 3 L^2) / r^2, so
``tau = [R]^{-T} F`` is ``tau_i = r (2/3 d_i . F_xy + F_psi / (3 L))`` with the wheels' drive
directions d_1 = (0, 1), d_2 = (-sqrt3/2, -1/2), d_3 = (sqrt3/2, -1/2) (the rows of eq. (5)).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import cumulative_simpson

import jaxslip as js
from jaxslip import CartesianPID, Circle, ClosedLoop, IdealOmniRobot, ModelBased, OmniRobot

L, R_W, MP = 0.5, 0.1, 50.0
S3 = np.sqrt(3.0) / 2.0
DRIVE = np.array([[0.0, 1.0], [-S3, -0.5], [S3, -0.5]])
MSTAR = np.array([350.0, 350.0, 155.0])  # diagonal of [M*] for the paper's robot
SMOOTH = js.SolverConfig(solver="Dopri5", rtol=1e-10, atol=1e-12)


def wheel_torques(F, L=L, r=R_W):
    """``[R]^{-T} F`` by the hand formula of the module docstring."""
    F = np.asarray(F, dtype=float)
    return r * ((2.0 / 3.0) * DRIVE @ F[:2] + F[2] / (3.0 * L))


def rot(psi):
    return np.array([[np.cos(psi), -np.sin(psi)], [np.sin(psi), np.cos(psi)]])


def to_body(vec, psi):
    return np.concatenate([rot(psi).T @ vec[:2], vec[2:]])


def state(pose, V, slip=True):
    """A plant state: (pose, V) and, for OmniRobot, some wheel angles and rates (which the
    controllers must ignore)."""
    y = np.concatenate([pose, V])
    return jnp.asarray(np.concatenate([y, [0.1, 0.2, 0.3, 5.0, -4.0, 2.0]]) if slip else y)


POSE = np.array([0.4, -0.3, np.pi / 6])
V = np.array([0.2, -0.1, 0.3])
REF = (np.array([0.5, -0.1, 0.2]), np.array([0.1, 0.25, 0.05]), np.array([-0.02, 0.03, 0.01]))
C_INT = np.array([0.01, -0.02, 0.005])


def world_rate(pose, V):
    return np.concatenate([rot(pose[2]) @ V[:2], V[2:]])


def ref_arrays(ref):
    return tuple(jnp.asarray(r) for r in ref)


# --------------------------------------------------------------------------------- PID


def test_pid_literal_hand_values():
    """psi = 0, at rest, ki = 0: a 0.1 m error in x with kp = 15 asks F = (1.5, 0, 0) N,
    which wheels 2 and 3 share: tau = 0.1 * 2/3 * 1.5 * (0, -sqrt3/2, sqrt3/2) N m; a
    0.2 rad heading error with kp = 15 asks 3 N m, i.e. 3 / (3 L) = 2 N per wheel."""
    plant = OmniRobot()
    rest = state(np.zeros(3), np.zeros(3))
    for frame in ("paper", "body"):
        pid = CartesianPID(kp=15.0, kv=2.0 * np.sqrt(15.0), ki=0.0, frame=frame)
        ref = ref_arrays((np.array([0.1, 0.0, 0.0]), np.zeros(3), np.zeros(3)))
        tau = pid.torque(0.0, plant, rest, ref, jnp.zeros(3))
        np.testing.assert_allclose(tau, [0.0, -0.1 * S3, 0.1 * S3], atol=1e-15)
        ref = ref_arrays((np.array([0.0, 0.0, 0.2]), np.zeros(3), np.zeros(3)))
        tau = pid.torque(0.0, plant, rest, ref, jnp.zeros(3))
        np.testing.assert_allclose(tau, [0.2, 0.2, 0.2], rtol=1e-14)


@pytest.mark.parametrize("plant", [OmniRobot(), IdealOmniRobot()], ids=["slip", "ideal"])
def test_pid_torque_hand_computation_both_frames(plant):
    kp, kv, ki = np.array([15.0, 12.0, 4.0]), np.array([7.0, 6.0, 2.0]), np.array([0.1, 0.2, 0.3])
    y = state(POSE, V, slip=isinstance(plant, OmniRobot))
    xd, vd, _ = REF
    F = kv * (vd - world_rate(POSE, V)) + kp * (xd - POSE) + ki * C_INT  # eq. (14)
    taus = {}
    for frame in ("paper", "body"):
        pid = CartesianPID(kp=kp, kv=kv, ki=ki, frame=frame)
        np.testing.assert_allclose(
            pid.force(plant, y, ref_arrays(REF), jnp.asarray(C_INT)), F, rtol=1e-14
        )
        taus[frame] = np.asarray(pid.torque(0.0, plant, y, ref_arrays(REF), jnp.asarray(C_INT)))
    np.testing.assert_allclose(taus["paper"], wheel_torques(F), rtol=1e-13)  # eq. (15)
    np.testing.assert_allclose(taus["body"], wheel_torques(to_body(F, POSE[2])), rtol=1e-13)
    assert np.abs(taus["paper"] - taus["body"]).max() > 1e-2  # psi = 30 deg: they differ
    # At psi = 0 the frames coincide (whatever the velocity).
    pose0 = POSE * [1, 1, 0]
    y0 = state(pose0, V, slip=isinstance(plant, OmniRobot))
    t0 = [
        CartesianPID(kp=kp, kv=kv, ki=ki, frame=f).torque(
            0.0, plant, y0, ref_arrays(REF), jnp.asarray(C_INT)
        )
        for f in ("paper", "body")
    ]
    np.testing.assert_allclose(t0[0], t0[1], rtol=1e-14, atol=1e-15)


def test_pid_integrator_state_derivative_is_the_pose_error():
    plant = OmniRobot()
    y = state(POSE, V)
    pid = CartesianPID()
    np.testing.assert_allclose(
        pid.state_derivative(0.0, plant, y, ref_arrays(REF), jnp.zeros(3)),
        REF[0] - POSE,
        rtol=1e-15,
    )
    assert pid.state_names == ("int_ex", "int_ey", "int_epsi")
    assert ModelBased().state_names == ()


# ------------------------------------------------------------------------ model-based


def model_based_hand(pose, V, ref, kp, kv, frame, mstar=MSTAR, mass=MP):
    xd, vd, ad = ref
    a = ad + kv * (vd - world_rate(pose, V)) + kp * (xd - pose)  # tau' of eq. (16)
    JV = V[2] * np.array([-V[1], V[0], 0.0])  # psidot J V (zero yaw component)
    if frame == "body":
        a = to_body(a, pose[2]) - JV
    return wheel_torques(mstar * a + mass * JV)  # [R]^{-T} ([M*] tau' + psidot [Q] V)


@pytest.mark.parametrize("plant", [OmniRobot(), IdealOmniRobot()], ids=["slip", "ideal"])
def test_model_based_torque_hand_computation_both_frames(plant):
    slip = isinstance(plant, OmniRobot)
    kp, kv = 2.0, 2.0 * np.sqrt(2.0)
    taus = {}
    for frame in ("paper", "body"):
        mb = ModelBased(kp=kp, kv=kv, frame=frame)
        tau = np.asarray(mb.torque(0.0, plant, state(POSE, V, slip), ref_arrays(REF), None))
        np.testing.assert_allclose(tau, model_based_hand(POSE, V, REF, kp, kv, frame), rtol=1e-13)
        taus[frame] = tau
    assert np.abs(taus["paper"] - taus["body"]).max() > 1e-2
    # psi = 0 and psidot = 0: the frames coincide.
    V0 = V * [1, 1, 0]
    pose0 = POSE * [1, 1, 0]
    t0 = [
        ModelBased(kp=kp, kv=kv, frame=f).torque(
            0.0, plant, state(pose0, V0, slip), ref_arrays(REF), None
        )
        for f in ("paper", "body")
    ]
    np.testing.assert_allclose(t0[0], t0[1], rtol=1e-14, atol=1e-15)
    # psi = 0 but turning: the body frame adds the rotation's term -[M*] psidot J V.
    t1 = {
        f: np.asarray(
            ModelBased(kp=kp, kv=kv, frame=f).torque(
                0.0, plant, state(pose0, V, slip), ref_arrays(REF), None
            )
        )
        for f in ("paper", "body")
    }
    JV = V[2] * np.array([-V[1], V[0], 0.0])
    np.testing.assert_allclose(t1["body"] - t1["paper"], wheel_torques(-MSTAR * JV), rtol=1e-12)


def test_model_based_literal_hand_value():
    """At rest, psi = 0, only an x error of 0.1 m with kp = 2: tau' = (0.2, 0, 0) m/s^2,
    [M*] tau' = (70, 0, 0) N, tau = 0.1 * 2/3 * 70 * (0, -sqrt3/2, sqrt3/2) N m."""
    mb = ModelBased(kp=2.0, kv=1.0)
    ref = ref_arrays((np.array([0.1, 0.0, 0.0]), np.zeros(3), np.zeros(3)))
    tau = mb.torque(0.0, IdealOmniRobot(), jnp.zeros(6), ref, None)
    np.testing.assert_allclose(tau, 0.1 * (2 / 3) * 70.0 * np.array([0.0, -S3, S3]), atol=1e-13)


def test_model_based_uses_the_nominal_model():
    nominal = IdealOmniRobot(mass=60.0)  # [M*] = diag(360, 360, 155)
    mb = ModelBased(kp=2.0, kv=3.0, nominal=nominal, frame="body")
    tau = mb.torque(0.0, OmniRobot(), state(POSE, V), ref_arrays(REF), None)
    expected = model_based_hand(
        POSE, V, REF, 2.0, 3.0, "body", mstar=np.array([360.0, 360, 155]), mass=60.0
    )
    np.testing.assert_allclose(tau, expected, rtol=1e-13)


def world_acceleration(plant, y, tau):
    """Xddot = Rot(psi) (Vdot + psidot J V), from the plant's own dynamics."""
    dy = np.asarray(plant.dynamics(0.0, y, tau))
    y = np.asarray(y)
    Vdot, Vb, psi = dy[3:6], y[3:6], y[2]
    return np.concatenate([rot(psi) @ (Vdot[:2] + Vb[2] * np.array([-Vb[1], Vb[0]])), Vdot[2:]])


def test_model_based_on_ideal_plant_cancels_the_dynamics_exactly():
    """Eq. (16) on eq. (13): Xddot = tau', i.e. Eddot + Kv Edot + Kp E = 0, at any state in the
    body frame; the paper's frame needs psi = 0 and psidot = 0 for it."""
    plant = IdealOmniRobot()
    rng = np.random.default_rng(1)
    kp, kv = np.array([1.0, 2.0, 4.0]), np.array([2.0, 2.5, 4.0])
    worst_paper = 0.0
    for _ in range(5):
        pose, Vb = rng.normal(size=3), rng.normal(size=3)
        ref = tuple(rng.normal(size=3) for _ in range(3))
        y = jnp.asarray(np.concatenate([pose, Vb]))
        for frame in ("body", "paper"):
            mb = ModelBased(kp=kp, kv=kv, frame=frame)
            tau = mb.torque(0.0, plant, y, ref_arrays(ref), None)
            e, edot = ref[0] - pose, ref[1] - world_rate(pose, Vb)
            residual = (ref[2] - world_acceleration(plant, y, tau)) + kv * edot + kp * e
            if frame == "body":
                np.testing.assert_allclose(residual, 0.0, atol=1e-12)
            else:
                worst_paper = max(worst_paper, np.abs(residual).max())
        y0 = jnp.asarray(np.concatenate([pose * [1, 1, 0], Vb * [1, 1, 0]]))
        tau = ModelBased(kp=kp, kv=kv, frame="paper").torque(0.0, plant, y0, ref_arrays(ref), None)
        e, edot = ref[0] - pose * [1, 1, 0], ref[1] - world_rate(pose * [1, 1, 0], Vb * [1, 1, 0])
        residual = (ref[2] - world_acceleration(plant, y0, tau)) + kv * edot + kp * e
        np.testing.assert_allclose(residual, 0.0, atol=1e-12)
    assert worst_paper > 1e-2


def test_per_axis_gains_equal_scalar_and_act_per_axis():
    plant = OmniRobot()
    y = state(POSE, V)
    for cls, kw in [(CartesianPID, dict(ki=0.1)), (ModelBased, {})]:
        scalar = cls(kp=3.0, kv=2.0, **kw).torque(0.0, plant, y, ref_arrays(REF), jnp.ones(3))
        vector = cls(kp=np.full(3, 3.0), kv=np.full(3, 2.0), **kw).torque(
            0.0, plant, y, ref_arrays(REF), jnp.ones(3)
        )
        np.testing.assert_allclose(scalar, vector, rtol=1e-15)
    kp = np.array([1.0, 5.0, 9.0])
    tau = ModelBased(kp=kp, kv=np.ones(3), frame="paper").torque(
        0.0, plant, y, ref_arrays(REF), None
    )
    np.testing.assert_allclose(
        tau, model_based_hand(POSE, V, REF, kp, np.ones(3), "paper"), rtol=1e-13
    )


@pytest.fixture(scope="module")
def ideal_model_based_run():
    kp = np.array([1.0, 2.0, 4.0])
    model = ClosedLoop(
        IdealOmniRobot(),
        ModelBased(kp=kp, kv=2.0 * np.sqrt(kp)),
        Circle(radius=2.0, period=20.0, heading="tangent"),
    )
    offset = np.array([0.3, -0.2, 0.4])
    sol = js.simulate(
        model, model.initial_state("rest", offset=offset), t1=6.0, n_save=61, config=SMOOTH
    )
    assert sol.failures() == []
    return model, sol, kp, offset


def test_closed_loop_error_is_the_critically_damped_solution(ideal_model_based_run):
    """Kv = 2 sqrt(Kp) per axis: E(t) = (E0 + (Edot0 + w E0) t) exp(-w t), w = sqrt(Kp),
    from rest at the reference pose plus an offset (E0 = -offset, Edot0 = Xdot_d(0))."""
    model, sol, kp, offset = ideal_model_based_run
    ts = np.asarray(sol.ts)[:, None]
    w = np.sqrt(kp)
    E0, Ed0 = -offset, np.asarray(model.reference(0.0)[1])
    expected = (E0 + (Ed0 + w * E0) * ts) * np.exp(-w * ts)
    xd = np.asarray(jax.vmap(model.reference)(sol.ts)[0])
    E = xd - np.asarray(sol.ys)[:, :3]
    np.testing.assert_allclose(E, expected, rtol=0, atol=1e-9)
    assert np.abs(E).max() > 0.3  # a real transient
    # The heading tracks the tangent (psi_d = phi + pi/2, non-zero: frames matter here).
    assert np.abs(np.asarray(sol.ys)[:, 2]).min() > 1.0


def test_pid_integrator_state_is_the_integral_of_the_pose_error():
    kp, kv, ki = (
        np.array([400.0, 400.0, 100.0]),
        np.array([300.0, 300.0, 60.0]),
        np.array([50.0, 50.0, 10.0]),
    )
    model = ClosedLoop(
        IdealOmniRobot(), CartesianPID(kp=kp, kv=kv, ki=ki), Circle(radius=2.0, period=20.0)
    )
    sol = js.simulate(
        model,
        model.initial_state("rest", offset=(0.2, -0.1, 0.3)),
        t1=6.0,
        n_save=241,
        config=SMOOTH,
    )
    assert sol.failures() == []
    ys = np.asarray(sol.ys)
    e = np.asarray(jax.vmap(model.reference)(sol.ts)[0]) - ys[:, :3]
    integral = cumulative_simpson(e, x=np.asarray(sol.ts), axis=0, initial=0.0)
    np.testing.assert_allclose(ys[:, 6:9], integral, rtol=0, atol=2e-6)
    assert np.abs(ys[:, 6:9]).max() > 0.05  # the integrators did integrate something
    # The closed loop applies ki * int(e) in the torque: check at the last state.
    tau = model.torques(sol.ts[-1], sol.ys[-1])
    F = kv * (np.asarray(model.reference(sol.ts[-1])[1]) - world_rate(ys[-1, :3], ys[-1, 3:6]))
    F = F + kp * e[-1] + ki * ys[-1, 6:9]
    np.testing.assert_allclose(tau, wheel_torques(to_body(F, ys[-1, 2])), rtol=1e-10)


# ------------------------------------------------------------------------------ checks


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: CartesianPID(kp=0.0), r"CartesianPID\.kp must be finite and > 0"),
        (lambda: CartesianPID(kv=-1.0), r"CartesianPID\.kv must be finite and > 0"),
        (lambda: CartesianPID(ki=-0.1), r"CartesianPID\.ki must be finite and >= 0"),
        (lambda: CartesianPID(kp=[1.0, 0.0, 1.0]), r"CartesianPID\.kp must be finite and > 0"),
        (lambda: CartesianPID(kp=float("nan")), r"CartesianPID\.kp must be finite"),
        (lambda: CartesianPID(kp=[1.0, 2.0]), r"CartesianPID\.kp must be a scalar or shape \(3,\)"),
        (lambda: CartesianPID(ki=np.ones((3, 3))), r"CartesianPID\.ki must be a scalar or shape"),
        (lambda: CartesianPID(frame="world"), r"CartesianPID\.frame must be one of"),
        (lambda: ModelBased(kp=0.0), r"ModelBased\.kp must be finite and > 0"),
        (lambda: ModelBased(kv=[1.0, -2.0, 1.0]), r"ModelBased\.kv must be finite and > 0"),
        (lambda: ModelBased(kv=float("inf")), r"ModelBased\.kv must be finite"),
        (lambda: ModelBased(kp=np.ones(4)), r"ModelBased\.kp must be a scalar or shape \(3,\)"),
        (lambda: ModelBased(frame="world"), r"ModelBased\.frame must be one of"),
    ],
)
def test_bad_gains_raise(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_zero_integral_gain_is_allowed():
    pid = CartesianPID(ki=0.0)
    np.testing.assert_array_equal(pid.ki, 0.0)
    CartesianPID(ki=[0.0, 0.1, 0.0])


# ------------------------------------------------------------------- runs as data


@pytest.mark.slow
def test_runs_dataset_states_outputs_units_and_error_dynamics():
    from jaxslip.control import analysis, runs

    loops = [
        ClosedLoop(OmniRobot(curve=js.PiecewiseLinear(mu_peak=mu), wheel_angles=False),
                   ModelBased(kp=2.0, kv=kv), Circle(radius=2.0, period=20.0))
        for mu, kv in ((0.8, 2.0), (0.2, 3.0))
    ]  # fmt: skip
    models = js.stack_models(loops)
    sol = js.simulate_batch(models, t1=1.0, n_save=11, config=js.SolverConfig("Rodas5"))
    ts, ys = np.asarray(sol.ts)[0], np.asarray(sol.ys)
    ds = runs.runs_dataset(models, ts, ys, error_dynamics=True)
    assert dict(ds.sizes) == {"member": 2, "time": 11}
    assert ds["time"].attrs["units"] == "s"
    np.testing.assert_array_equal(ds["X"].values, ys[..., 0])
    units = {"X": "m", "psi": "rad", "V1": "m/s", "tau2": "N m", "radial_error": "m",
             "x_ref": "m", "slip3": "1", "lyapunov_bound": analysis.ERROR_DYNAMICS_UNITS[
                 "lyapunov_bound"], "f_d_psi": "rad/s^2"}  # fmt: skip
    for name, unit in units.items():
        assert ds[name].attrs["units"] == unit, name
    for k, loop in enumerate(loops):
        out = loop.evaluate_outputs(ts, ys[k])
        for name in ("tau1", "radial_error", "slip2", "tracking_error"):
            np.testing.assert_allclose(ds[name].values[k], out[name], rtol=1e-12, atol=1e-15)
        ed = analysis.error_dynamics(loop, ts, ys[k])
        np.testing.assert_allclose(ds["lyapunov_bound"].values[k], ed["lyapunov_bound"],
                                   rtol=1e-10)  # fmt: skip
    assert "lyapunov_bound" not in runs.runs_dataset(models, ts, ys)
    with pytest.raises(ValueError, match="states"):
        runs.runs_dataset(models, ts, ys[..., :5])
    with pytest.raises(ValueError, match="shape"):
        runs.runs_dataset(models, ts[:5], ys)


def test_error_dynamics_figures_by_hand():
    import xarray as xr

    from jaxslip.control.analysis import ERROR_DYNAMICS_FIGURES, error_dynamics_figures

    t = np.array([0.0, 1.0, 2.0, 3.0])
    m1 = np.array([[0.5, -0.1, -0.2, 0.3], [0.5, 0.5, 0.5, 0.5]])  # negative over (0, 3)
    ok_margin = np.full((2, 4), 0.9)
    ed = xr.Dataset(
        {"traction_margin1": (("member", "time"), m1),
         "traction_margin2": (("member", "time"), ok_margin),
         "traction_margin3": (("member", "time"), ok_margin),
         "lyapunov_bound": (("member", "time"), [[1.0, 3.0, 2.0, 0.5], [1.0, 1.0, 1.0, 1.0]]),
         "error_norm": (("member", "time"), [[0.1, 0.2, np.nan, 0.1], [0.0, 0.1, 0.2, 0.3]])},
        coords={"time": t},
    )  # fmt: skip
    a, b = error_dynamics_figures(ed, ok=[True, False])
    # Trapezoids of the indicator [0, 1, 1, 0]: 1/2 + 1 + 1/2 = 2 s of the 3 s.
    assert a == {"max_lyapunov_bound": 3.0, "max_error_norm": None,
                 "min_traction_margin": -0.2, "fraction_negative_margin": 2.0 / 3.0}  # fmt: skip
    assert b == dict.fromkeys(ERROR_DYNAMICS_FIGURES)
    (a,) = error_dynamics_figures(ed.isel(member=0), t0=0.0, t1=6.0)
    assert a["fraction_negative_margin"] == pytest.approx(1.0 / 3.0)


def test_effective_parameters_and_paper_comparison():
    from jaxslip.control import runs

    ref = Circle(radius=2.0, period=20.0)
    pid = ClosedLoop(IdealOmniRobot(), CartesianPID(kp=[1.0, 2.0, 3.0], kv=2.0, ki=0.5), ref)
    mb = ClosedLoop(OmniRobot(curve=js.PiecewiseLinear(mu_peak=0.3)), ModelBased(kp=4.0, kv=3.0),
                    ref)  # fmt: skip
    assert runs.effective_parameters(pid) == {"kp": [1.0, 2.0, 3.0], "kv": 2.0, "ki": 0.5}
    eff = runs.effective_parameters(mb)
    assert (eff["kp"], eff["kv"]) == (4.0, 3.0)
    assert eff["wheel_loads_N"] == pytest.approx([MP * 9.80665 / 3] * 3, rel=1e-15)  # M g / 3
    rows = runs.paper_comparison(
        [pid, mb],
        [{"max_radial_error_m": 0.1}, {"max_radial_error_m": None}],
        {"max_radial_error_m": [0.15, 0.58]},
        labels=["a", "b"],
        parameters=[{"kp": 9.0}, {"kp": 4.0}],
    )
    assert rows == [
        {"member": 0, "label": "a", "kp": 9.0, "kv": 2.0, "max_radial_error_m": 0.1,
         "paper_max_radial_error_m": 0.15},
        {"member": 1, "label": "b", "kp": 4.0, "mu_peak": 0.3, "kv": 3.0,
         "max_radial_error_m": None, "paper_max_radial_error_m": 0.58},
    ]  # fmt: skip
    assert list(rows[1]) == ["member", "label", "kp", "mu_peak", "kv", "max_radial_error_m",
                             "paper_max_radial_error_m"]  # fmt: skip
    with pytest.raises(ValueError, match="2 runs"):
        runs.paper_comparison([pid, mb], [{}, {}], {"max_radial_error_m": [0.15]})
