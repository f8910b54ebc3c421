"""The three-omni-wheel robot of Balakrishna & Ghosal, eq. (5)-(13): kinematics and mass
matrices against hand values, the ideal-rolling limit of the slip model, energy and yaw
momentum balances, and the closed loop against an independent SciPy integration.

Robot (Sec. VI): L = 0.5 m, r = 0.1 m, M_p = 50 kg, I_p = 5 kg m^2, I_i = 2 kg m^2, so that
[R]^T [R] = diag(3/2, 3/2, 3 L^2) / r^2 and [M*] = diag(350, 350, 155) (hand values).
"""

import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxslip as js
from jaxslip import (
    Circle,
    ClosedLoop,
    IdealOmniRobot,
    ModelBased,
    OmniRobot,
    PiecewiseLinear,
    SolverConfig,
    Trapezoid,
)
from jaxslip.vehicles import STANDARD_GRAVITY, omni_jacobian

L, R_W, MP, IP, IW = 0.5, 0.1, 50.0, 5.0, 2.0
S3 = np.sqrt(3.0) / 2.0
EPS = 0.01  # slip regularisation, rad/s (jaxslip's default)
R_HAND = np.array([[0.0, 1.0, L], [-S3, -0.5, L], [S3, -0.5, L]]) / R_W  # eq. (5)
MSTAR_HAND = np.diag([350.0, 350.0, 155.0])  # 50 + 2 * 1.5 / 0.01, 5 + 2 * 3 * 0.25 / 0.01

# The slip model near rolling is stiff: an L-stable Rosenbrock method with a stiff-aware dense
# output (Rodas4's; see test_analysis for why not Rodas5's Hermite one). The closed-loop config
# is shared with test_analysis and test_sweeps, so the compiled solve is reused.
STIFF = SolverConfig(solver="Rodas4", rtol=1e-9, atol=1e-11, max_steps=8192)
SMOOTH = SolverConfig(solver="Dopri5", rtol=1e-10, atol=1e-12)
LOOP = SolverConfig(solver="Rodas4", rtol=1e-9, atol=1e-11, max_steps=4096)
N_LOOP = 101

T_OPEN = 3.0
TS_OPEN = np.linspace(0.0, T_OPEN, 301)
TRAP = dict(t_start=0.1, t_rise=0.5, t_hold=1.0, t_fall=0.5)
PEAKS = (6.0, -3.0, 1.5)  # N m; needs at most |F| ~ 8 N of traction in ideal rolling


def torques(peaks):
    return tuple(Trapezoid(peak=p, **TRAP) for p in peaks)


def impulse(t, peak):
    """Integral of the trapezoid from 0 to t, by hand (N m s)."""
    t0, t1, t2, t3 = 0.1, 0.6, 1.6, 2.1
    if t < t0:
        return 0.0
    if t < t1:
        return peak * (t - t0) ** 2 / (2 * 0.5)
    if t < t2:
        return peak * (0.25 + (t - t1))
    if t < t3:
        return peak * (1.25 + (t - t2) - (t - t2) ** 2 / (2 * 0.5))
    return peak * 1.5


def yaw_momentum(ys):
    """``I_p psidot + (L / r) sum_i I_i thetadot_i``: with eq. (10)-(11),
    ``d/dt = (L / r) sum_i tau_i`` whatever the traction forces (they are internal to it)."""
    return IP * ys[:, 5] + (L / R_W) * IW * ys[:, 9:12].sum(axis=1)


def hand_kinetic_energy(ys):
    """Eq. (7) written out."""
    V = ys[:, 3:6]
    return 0.5 * (
        MP * (V[:, 0] ** 2 + V[:, 1] ** 2) + IP * V[:, 2] ** 2 + IW * (ys[:, 9:12] ** 2).sum(axis=1)
    )


# ------------------------------------------------------------------ kinematics, matrices


def test_jacobian_hand_values_and_rigid_body_kinematics():
    np.testing.assert_allclose(omni_jacobian(0.5, 0.1), R_HAND, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(OmniRobot().jacobian(), R_HAND, rtol=1e-15)
    np.testing.assert_allclose(IdealOmniRobot().jacobian(), R_HAND, rtol=1e-15)
    np.testing.assert_allclose(R_HAND[1, 0], -8.660254037844386, rtol=1e-15)
    # From the geometry: wheel i at angle 120 i deg, distance L, driving along the tangent
    # d_i; its rolling rate is d_i . (velocity of the contact point) / r.
    rng = np.random.default_rng(0)
    for Lw, r in [(0.5, 0.1), (0.3, 0.05)]:
        R = np.asarray(omni_jacobian(Lw, r))
        for V in rng.normal(size=(4, 3)):
            rates = []
            for a in np.deg2rad([0.0, 120.0, 240.0]):
                p = Lw * np.array([np.cos(a), np.sin(a)])
                d = np.array([-np.sin(a), np.cos(a)])
                v_contact = V[:2] + V[2] * np.array([-p[1], p[0]])
                rates.append(d @ v_contact / r)
            np.testing.assert_allclose(R @ V, rates, rtol=1e-13, atol=1e-13)


def test_mass_matrices_and_coriolis_hand_values():
    p = OmniRobot()
    np.testing.assert_allclose(R_HAND.T @ R_HAND, np.diag([150.0, 150.0, 75.0]), atol=1e-12)
    np.testing.assert_allclose(p.body_mass_matrix(), np.diag([MP, MP, IP]))
    np.testing.assert_allclose(p.wheel_inertia_matrix(), IW * np.eye(3))
    np.testing.assert_allclose(p.ideal_mass_matrix(), MSTAR_HAND, rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(IdealOmniRobot().ideal_mass_matrix(), MSTAR_HAND, atol=1e-12)
    # Per-wheel inertias: [M*] = [M] + sum_i I_i r_i r_i^T over the rows r_i of [R].
    Iw = np.array([1.0, 2.0, 3.5])
    expected = np.diag([MP, MP, IP]) + sum(Iw[i] * np.outer(R_HAND[i], R_HAND[i]) for i in range(3))
    np.testing.assert_allclose(
        OmniRobot(wheel_inertia=Iw).ideal_mass_matrix(), expected, rtol=1e-14
    )
    # psidot [Q] V with [Q] = [[0, -M_p, 0], [M_p, 0, 0], [0, 0, 0]]: 50 * 3 * (-2, 1, 0).
    np.testing.assert_allclose(p.coriolis(jnp.array([1.0, 2.0, 3.0])), [-300.0, 150.0, 0.0])


def test_kinetic_energy_hand_values_and_rolling_consistency():
    slip, ideal = OmniRobot(), IdealOmniRobot()
    for V, ke in [((1.0, 0.0, 0.0), 175.0), ((0.0, -1.0, 0.0), 175.0), ((0.0, 0.0, 2.0), 310.0)]:
        pose = jnp.array([0.3, -0.2, 0.1])
        ys = slip.rolling_state(pose, jnp.asarray(V))
        np.testing.assert_allclose(ys[9:12], R_HAND @ np.asarray(V), rtol=1e-14)
        np.testing.assert_allclose(slip.kinetic_energy(ys), ke, rtol=1e-13)  # eq. (7)
        np.testing.assert_allclose(
            ideal.kinetic_energy(ideal.rolling_state(pose, jnp.asarray(V))), ke, rtol=1e-13
        )
        np.testing.assert_allclose(slip.slips(ys), 0.0, atol=1e-15)  # rolling: no slip


def test_default_wheel_loads_and_traction_forces():
    np.testing.assert_allclose(OmniRobot().wheel_loads, [MP * STANDARD_GRAVITY / 3] * 3, rtol=1e-15)
    np.testing.assert_allclose(OmniRobot(mass=60.0, gravity=1.62).wheel_loads, [60 * 1.62 / 3] * 3)
    batched = OmniRobot(mass=np.array([30.0, 90.0]))
    np.testing.assert_allclose(batched.wheel_loads, np.array([[10.0] * 3, [30.0] * 3]) * 9.80665)
    # Eq. (1), (4), (23) at a state: body at rest, wheels spinning at (1, -1, 0.5) rad/s, so
    # lambda_i = sign(thetadot_i) |thetadot_i| / sqrt(thetadot_i^2 + eps^2) (near +-1).
    loads = np.array([100.0, 150.0, 120.0])
    mu_peak = 0.8
    p = OmniRobot(curve=PiecewiseLinear(mu_peak=mu_peak), wheel_loads=loads)
    np.testing.assert_allclose(p.wheel_loads, loads)
    wd = np.array([1.0, -1.0, 0.5])
    y = jnp.concatenate([jnp.zeros(9), jnp.asarray(wd)])
    lam = wd / np.sqrt(wd**2 + EPS**2)
    mu = np.sign(lam) * (mu_peak - (np.abs(lam) - 0.15) * 0.34 * mu_peak / 0.85)
    np.testing.assert_allclose(p.slips(y), lam, rtol=1e-14)
    np.testing.assert_allclose(p.traction_forces(y), mu * loads, rtol=1e-13)
    out = p.outputs(0.0, y)
    np.testing.assert_allclose([out[f"traction{i}"] for i in (1, 2, 3)], mu * loads, rtol=1e-13)


BAD = [
    ("L", -0.5),
    ("L", 0.0),
    ("radius", 0.0),
    ("mass", -50.0),
    ("mass", float("nan")),
    ("inertia", 0.0),
    ("wheel_inertia", np.array([2.0, -1.0, 2.0])),
    ("wheel_inertia", float("inf")),
]


@pytest.mark.parametrize("field, value", BAD + [("slip_eps", 0.0), ("wheel_loads", [100, -5, 100])])
def test_bad_slip_robot_parameters_raise_naming_the_field(field, value):
    with pytest.raises(ValueError, match=rf"^OmniRobot\.{field} must be finite and > 0"):
        OmniRobot(**{field: value})


@pytest.mark.parametrize("field, value", BAD)
def test_bad_ideal_robot_parameters_raise_naming_the_field(field, value):
    with pytest.raises(ValueError, match=rf"^IdealOmniRobot\.{field} must be finite and > 0"):
        IdealOmniRobot(**{field: value})


def test_bad_shapes_and_torque_counts_raise():
    with pytest.raises(ValueError, match=r"^OmniRobot\.wheel_loads must have shape \(3,\)"):
        OmniRobot(wheel_loads=[100.0, 100.0])
    with pytest.raises(ValueError, match=r"^OmniRobot\.wheel_loads must have shape \(3,\)"):
        OmniRobot(wheel_loads=150.0)
    with pytest.raises(ValueError, match=r"^OmniRobot\.torques must hold 3 signals"):
        OmniRobot(torques=torques((1.0, 2.0)))
    with pytest.raises(ValueError, match=r"^IdealOmniRobot\.torques must hold 3 signals"):
        IdealOmniRobot(torques=torques((1.0, 2.0, 3.0, 4.0)))


# ------------------------------------------------------------------- ideal-rolling limit


@pytest.fixture(scope="module")
def ideal_open_loop():
    sol = js.simulate(IdealOmniRobot(torques=torques(PEAKS)), t1=T_OPEN, ts=TS_OPEN, config=SMOOTH)
    assert sol.failures() == []
    return np.asarray(sol.ys)


def test_ideal_robot_yaw_momentum_balance(ideal_open_loop):
    """In ideal rolling thetadot = [R] V, so the yaw balance reads
    (I_p + 3 I_w L^2 / r^2) psiddot = (L / r) sum tau (no Coriolis term in yaw)."""
    ys = ideal_open_loop
    total = np.array([sum(impulse(t, p) for p in PEAKS) for t in TS_OPEN])
    np.testing.assert_allclose(155.0 * ys[:, 5], (L / R_W) * total, rtol=1e-8, atol=1e-9)


def test_slip_model_converges_to_ideal_rolling(ideal_open_loop):
    """As the adhesion curve's initial slope mu_peak / lambda_peak grows (100, 5e3, 2.5e5),
    the body trajectory under the same torques converges to eq. (13)'s and the slips go to 0,
    both at first order in 1 / slope (the slip is about |F| / (N slope))."""
    yi = ideal_open_loop
    slopes, errors, slips = [], [], []
    for mu_peak, lambda_peak in [(5.0, 0.05), (50.0, 0.01), (500.0, 0.002)]:
        plant = OmniRobot(
            curve=PiecewiseLinear(mu_peak=mu_peak, lambda_peak=lambda_peak), torques=torques(PEAKS)
        )
        sol = js.simulate(plant, t1=T_OPEN, ts=TS_OPEN, config=STIFF)
        assert sol.failures() == []
        ys = np.asarray(sol.ys)
        slopes.append(mu_peak / lambda_peak)
        errors.append(np.abs(ys[:, :6] - yi).max())
        slips.append(np.abs(np.asarray(jax.vmap(plant.slips)(sol.ys))).max())
        # Wheels roll with the body: thetadot -> [R] V of the ideal run.
        np.testing.assert_allclose(ys[:, 9:12], yi[:, 3:6] @ R_HAND.T, atol=50 * errors[-1])
        # Yaw momentum balance, whatever the slip.
        total = np.array([sum(impulse(t, p) for p in PEAKS) for t in TS_OPEN])
        np.testing.assert_allclose(yaw_momentum(ys), (L / R_W) * total, rtol=1e-7, atol=1e-7)
    errors, slips, slopes = map(np.array, (errors, slips, slopes))
    assert np.all(np.diff(errors) < 0) and np.all(np.diff(slips) < 0), (errors, slips)
    assert errors[-1] < 1e-7 and slips[-1] < 1e-6, (errors, slips)
    # First order in 1 / slope: error * slope and slip * slope are about constant.
    for scaled in (errors * slopes, slips * slopes):
        assert scaled.max() < 1.2 * scaled.min(), scaled
    # The slip is the ideal run's traction over N slope: |F| <= ~7.65 N here, N = 163.4 N.
    np.testing.assert_allclose(slips * slopes, 7.6475 / (MP * STANDARD_GRAVITY / 3), rtol=0.02)


def test_kinetic_energy_never_increases_without_torque():
    """Zero torque, body moving and wheels locked: the traction forces only dissipate,
    dT/dt = r sum_i F_i (([R] V)_i - thetadot_i) <= 0 (eq. (7), (10), (11)), until the
    wheels roll; the yaw momentum stays constant throughout."""
    plant = OmniRobot(curve=PiecewiseLinear(mu_peak=0.8), torques=torques((0.0, 0.0, 0.0)))
    y0 = np.zeros(12)
    y0[3:6] = [0.8, -0.5, 0.6]
    # Locked wheels: lambda_i = (0 - w_i) / |w_i| = -sign(([R] V)_i).
    np.testing.assert_allclose(plant.slips(jnp.asarray(y0)), -np.sign(R_HAND @ y0[3:6]), atol=1e-4)
    sol = js.simulate(plant, y0, t1=T_OPEN, ts=TS_OPEN, config=STIFF)
    assert sol.failures() == []
    ys = np.asarray(sol.ys)
    ke = np.asarray(jax.vmap(plant.kinetic_energy)(sol.ys))
    np.testing.assert_allclose(ke, hand_kinetic_energy(ys), rtol=1e-14)
    assert np.diff(ke).max() <= 1e-8 * ke[0], np.diff(ke).max()
    assert ke[-1] < 0.2 * ke[0]  # dissipated while slipping
    assert np.abs(np.asarray(jax.vmap(plant.slips)(sol.ys[-1:]))).max() < 1e-3  # rolling
    np.testing.assert_allclose(yaw_momentum(ys), IP * 0.6, rtol=1e-8)  # I_p psidot(0)

    # The power balance at the saved states: the derivative of T along the vector field
    # equals the hand formula, which is <= 0.
    @eqx.filter_jit
    def powers(ys):
        def one(y):
            dy = plant.vector_field(0.0, y, None)
            return jax.jvp(plant.kinetic_energy, (y,), (dy,))[1], plant.traction_forces(y)

        return jax.vmap(one)(ys)

    dT, F = (np.asarray(q) for q in powers(sol.ys))
    hand = R_W * np.sum(F * (ys[:, 3:6] @ R_HAND.T - ys[:, 9:12]), axis=1)
    np.testing.assert_allclose(dT, hand, rtol=1e-10, atol=1e-10 * np.abs(hand).max())
    assert hand.max() <= 0.0


# ----------------------------------------------------------- closed loop against SciPy

RADIUS, PERIOD = 2.0, 20.0


def mu_eq23(lam, mu_peak):
    """Eq. (23), odd in lambda, held at 0.66 mu_peak beyond |lambda| = 1."""
    a = abs(lam)
    if a <= 0.15:
        m = mu_peak * a / 0.15
    elif a <= 1.0:
        m = mu_peak - (a - 0.15) * 0.34 * mu_peak / 0.85
    else:
        m = 0.66 * mu_peak
    return np.copysign(m, lam)


def closed_loop_rhs(t, y, mu_peak, kp, kv):
    """Eq. (1), (4)-(11), (16) and (23), with the law's acceleration rotated into the body
    frame (jaxslip's default frame="body"), written from the paper with NumPy only."""
    X = y[0:3]
    V1, V2, w = y[3:6]
    thd = y[9:12]
    c, s = np.cos(X[2]), np.sin(X[2])
    Xdot = np.array([c * V1 - s * V2, s * V1 + c * V2, w])
    om = 2.0 * np.pi / PERIOD
    ph = om * t
    xd = np.array([RADIUS * np.cos(ph), RADIUS * np.sin(ph), 0.0])
    vd = np.array([-RADIUS * om * np.sin(ph), RADIUS * om * np.cos(ph), 0.0])
    ad = np.array([-RADIUS * om**2 * np.cos(ph), -RADIUS * om**2 * np.sin(ph), 0.0])
    a_world = ad + kv * (vd - Xdot) + kp * (xd - X)  # tau' of eq. (16)
    # Xddot = Rot(psi) (Vdot + psidot (-V2, V1)): the body-frame acceleration that gives it.
    a_body = np.array(
        [
            c * a_world[0] + s * a_world[1] + w * V2,
            -s * a_world[0] + c * a_world[1] - w * V1,
            a_world[2],
        ]
    )
    coriolis = MP * w * np.array([-V2, V1, 0.0])
    tau = np.linalg.solve(R_HAND.T, MSTAR_HAND @ a_body + coriolis)  # eq. (16)
    ground = R_HAND @ y[3:6]
    F = np.empty(3)
    for i in range(3):
        diff = thd[i] - ground[i]
        den = max(abs(ground[i]), abs(thd[i]), abs(diff))
        F[i] = mu_eq23(diff / np.sqrt(den**2 + EPS**2), mu_peak) * MP * STANDARD_GRAVITY / 3
    Vdot = (R_W * R_HAND.T @ F - coriolis) / np.array([MP, MP, IP])  # eq. (10)
    thdd = (tau - R_W * F) / IW  # eq. (11)
    return np.concatenate([Xdot, Vdot, thd, thdd])


def compare_with_radau(mu_peak, kp, t1, config=LOOP):
    """Both solutions from rest at the circle's start point (2, 0), heading 0."""
    kv = 2.0 * np.sqrt(kp)
    ts = np.linspace(0.0, t1, N_LOOP)
    y0 = np.zeros(12)
    y0[0] = RADIUS
    with warnings.catch_warnings(), np.errstate(over="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)  # Radau's numerical-Jacobian heuristic
        ref = solve_ivp(
            closed_loop_rhs,
            (0.0, t1),
            y0,
            method="Radau",
            t_eval=ts,
            rtol=1e-10,
            atol=1e-12,
            args=(mu_peak, kp, kv),
        )
    assert ref.success, ref.message
    ref = ref.y.T
    model = ClosedLoop(
        OmniRobot(curve=PiecewiseLinear(mu_peak=mu_peak)),
        ModelBased(kp=kp, kv=kv),
        Circle(radius=RADIUS, period=PERIOD),
    )
    np.testing.assert_allclose(model.initial_state("rest"), y0)
    sol = js.simulate(model, model.initial_state("rest"), t1=t1, n_save=N_LOOP, config=config)
    assert sol.failures() == []
    slips = np.asarray(jax.vmap(model.plant.slips)(sol.ys))
    return np.asarray(sol.ys), ref, slips


def test_closed_loop_matches_independent_radau_integration():
    """Model-based control on the 2 m / 20 s circle from rest, mu_peak 0.2, Kp 1, Kv 2."""
    ys, ref, slips = compare_with_radau(0.2, 1.0, 5.0)
    # The run slips (peak |lambda| ~ 0.4, past the curve's peak) and turns the heading a bit.
    assert np.abs(slips).max() > 0.3
    assert np.abs(ref[:, 2]).max() > 1e-3
    scale = np.maximum(np.abs(ref).max(axis=0), 1e-3)
    assert np.max(np.abs(ys - ref) / scale) < 2e-8, np.abs(ys - ref).max(axis=0)


@pytest.mark.slow
@pytest.mark.parametrize("mu_peak, kp", [(0.8, 2.0), (0.2, 1.0), (0.08, 2.0)])
def test_table1_cases_match_radau_over_a_full_lap(mu_peak, kp):
    """Table I's three cases over the whole 20 s lap."""
    config = SolverConfig(solver="Rodas4", rtol=1e-9, atol=1e-11, max_steps=16384)
    ys, ref, _ = compare_with_radau(mu_peak, kp, 20.0, config)
    scale = np.maximum(np.abs(ref).max(axis=0), 1e-3)
    assert np.max(np.abs(ys - ref) / scale) < 1e-7, np.abs(ys - ref).max(axis=0)


# ------------------------------------------------- slip regularisation and Table I
#
# jaxslip.tires.slip's module docstring states how far slip_eps = 0.01 rad/s moves the Table I
# figures (max radial error) against eps = 0.001; these tests keep those figures honest in
# both directions. The change is a difference of two maxima over time, so its bands are
# generous (the measured values are 1.58e-3 m and 2.36e-5 m).


def table1_defaults_error(mu_peak, kp, eps):
    """Table I with plain defaults (configs/wmr_table1_defaults.yaml: 20 s lap, at rest on
    (2, 0), fixed heading, equal loads), on the closed-loop config shared above."""
    model = ClosedLoop(
        OmniRobot(curve=PiecewiseLinear(mu_peak=mu_peak), slip_eps=eps),
        ModelBased(kp=kp, kv=2.0 * np.sqrt(kp)),
        Circle(radius=RADIUS, period=PERIOD),
    )
    sol = js.simulate(model, model.initial_state("rest"), t1=20.0, n_save=N_LOOP, config=LOOP)
    assert sol.failures() == []
    return float(np.max(np.asarray(model.evaluate_outputs(sol.ts, sol.ys)["radial_error"])))


def test_slip_eps_moves_table1_defaults_low_friction_case_by_1p6_mm():
    """mu_peak 0.08, Kp 2 of the defaults setup leaves the circle (5.30 m); there eps = 0.01
    moves the figure by 1.6e-3 m against eps = 0.001 (jaxslip.tires.slip's docstring), not <
    1e-4."""
    e_small, e_default = (table1_defaults_error(0.08, 2.0, eps) for eps in (1e-3, 1e-2))
    assert 5.2 < e_default < 5.4
    assert 1.2e-3 < e_small - e_default < 2.0e-3, (e_small, e_default)


@pytest.mark.slow
def test_slip_eps_moves_fitted_table1_by_less_than_1e_4_m():
    """configs/wmr_table1.yaml (lap 12 s, tangent heading, 5 % start speed, loads 41/29/29 %):
    eps = 0.01 moves each figure by less than 1e-4 m against eps = 0.001 (2.4e-9, 2.4e-5 and
    1.6e-6 m for mu_peak 0.8, 0.2, 0.08), and quadratically in eps."""
    loads = np.array([202.67, 143.83, 143.83])
    config = SolverConfig(solver="Rodas5", linear_solver="inverse", rtol=1e-9, atol=1e-11)

    def error(mu_peak, kp, eps):
        model = ClosedLoop(
            OmniRobot(curve=PiecewiseLinear(mu_peak=mu_peak), wheel_loads=loads, slip_eps=eps),
            ModelBased(kp=kp, kv=2.0 * np.sqrt(kp)),
            Circle(radius=2.0, period=12.0, heading="tangent"),
        )
        y0 = model.initial_state("rest", speed_fraction=0.05)
        sol = js.simulate(model, y0, t1=20.0, n_save=401, config=config)
        assert sol.failures() == []
        return float(np.max(np.asarray(model.evaluate_outputs(sol.ts, sol.ys)["radial_error"])))

    moved = {}
    for mu_peak, kp in [(0.8, 2.0), (0.2, 1.0), (0.08, 2.0)]:
        e = [error(mu_peak, kp, eps) for eps in (1e-3, 1e-2, 3e-2)]
        moved[mu_peak] = abs(e[1] - e[0])
        assert moved[mu_peak] < 1e-4, (mu_peak, e)
        # Second order: from 0.01 to 0.03 the change is (9 - 1) / (1 - 0.01) ~ 8 times larger.
        assert 6.0 < abs(e[2] - e[1]) / moved[mu_peak] < 10.0, (mu_peak, e)
    assert 1e-5 < moved[0.2] < 5e-5 and moved[0.08] < 5e-6 and moved[0.8] < 1e-7, moved
