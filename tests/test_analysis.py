"""Error dynamics of the model-based law with slip, Balakrishna & Ghosal eq. (17)-(22).

The disturbance f_d = tau' - Xddot along a run is checked against an independent
computation (tau' by hand, Xddot by forward-mode differentiation of the pose rate along the
vector field), against the closed form of eq. (18) (exact when psi stays 0 in the paper's
frame; in the body frame it is the same vector rotated by psi), and in the limits of large
and small adhesion.

Dense output: these checks read traction forces at save times, which depend on the fast
(slip) states through the steep adhesion curve. Rodas5's cubic Hermite dense output misses
those by much more than its step tolerance on stiff runs (on the mu_peak = 50,
lambda_peak = 0.01 circle at rtol 1e-9 it gives |f_d| up to ~30 m/s^2 at save points between
steps, against <= 4e-3 with Rodas4's stiff-aware interpolant), so Rodas4 is used here.
"""

import logging

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxslip as js
from jaxslip import (
    CartesianPID,
    Circle,
    ClosedLoop,
    IdealOmniRobot,
    ModelBased,
    OmniRobot,
    PiecewiseLinear,
    StraightLine,
)
from jaxslip.control.analysis import error_dynamics
from jaxslip.vehicles import STANDARD_GRAVITY

L, R_W, MP = 0.5, 0.1, 50.0
S3 = np.sqrt(3.0) / 2.0
R_HAND = np.array([[0.0, 1.0, L], [-S3, -0.5, L], [S3, -0.5, L]]) / R_W
M_HAND = np.diag([50.0, 50.0, 5.0])
MSTAR_HAND = np.diag([350.0, 350.0, 155.0])
I_HAND = 2.0 * np.eye(3)
N = MP * STANDARD_GRAVITY / 3
# Shared with test_omni_robot and test_sweeps (one compiled closed-loop solve).
LOOP = js.SolverConfig(solver="Rodas4", rtol=1e-9, atol=1e-11, max_steps=4096)
N_LOOP = 101


def circle_run(mu_peak, kp, start, lambda_peak=0.15, t1=5.0):
    model = ClosedLoop(
        OmniRobot(curve=PiecewiseLinear(mu_peak=mu_peak, lambda_peak=lambda_peak)),
        ModelBased(kp=kp, kv=2.0 * np.sqrt(kp)),
        Circle(radius=2.0, period=20.0),
    )
    sol = js.simulate(model, model.initial_state(start), t1=t1, n_save=N_LOOP, config=LOOP)
    assert sol.failures() == []
    return model, sol, error_dynamics(model, sol.ts, sol.ys)


@pytest.fixture(scope="module")
def low_mu():
    """Table I's third case: mu_peak 0.08, Kp = 2, from rest. The heading drifts to ~0.7 rad."""
    return circle_run(0.08, 2.0, "rest")


@pytest.fixture(scope="module")
def high_mu():
    """Near ideal rolling: mu_peak 5 at lambda 0.05 (initial slope 100), rolling start."""
    return circle_run(5.0, 1.0, "on_reference", lambda_peak=0.05)


@pytest.fixture(scope="module")
def paper_mu():
    return circle_run(0.8, 1.0, "on_reference")


@eqx.filter_jit
def vector_fields(model, ts, ys):
    return jax.vmap(lambda t, y: model.vector_field(t, y, None))(ts, ys)


def rotate_xy(psi, v):
    c, s = np.cos(psi), np.sin(psi)
    return np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1], v[:, 2]], axis=1)


def eq18(thetaddot, F, V):
    """Eq. (18) by hand: f_d = [M*]^-1 [R]^T [I] thetaddot + Delta (r [R]^T F - psidot [Q] V),
    Delta = [M*]^-1 - [M]^-1."""
    Ms_inv, M_inv = np.linalg.inv(MSTAR_HAND), np.linalg.inv(M_HAND)
    C = MP * V[:, 2:3] * np.stack([-V[:, 1], V[:, 0], 0 * V[:, 0]], axis=1)
    body = R_W * F @ R_HAND - C  # rows: r [R]^T F - C
    return thetaddot @ (Ms_inv @ R_HAND.T @ I_HAND).T + body @ (Ms_inv - M_inv).T


def test_fd_equals_eq18_when_heading_stays_zero():
    """Paper frame on a straight line along x: the motion is symmetric under y -> -y (wheel 1
    on the x axis, wheels 2 and 3 mirror images), so psi and psidot stay exactly 0 and eq. (18)
    is exactly tau' - Xddot."""
    model = ClosedLoop(
        OmniRobot(curve=PiecewiseLinear(mu_peak=0.8)),
        ModelBased(kp=2.0, kv=2.0 * np.sqrt(2.0), frame="paper"),
        StraightLine(velocity=(0.5, 0.0)),
    )
    sol = js.simulate(
        model,
        model.initial_state("rest", offset=(-0.2, 0.0, 0.0)),
        t1=5.0,
        n_save=N_LOOP,
        config=LOOP,
    )
    assert sol.failures() == []
    ys = np.asarray(sol.ys)
    assert np.abs(ys[:, [2, 5]]).max() < 1e-12
    ed = error_dynamics(model, sol.ts, sol.ys)
    f_d = np.asarray(ed["f_d"])
    assert np.abs(f_d[:, 0]).max() > 1.0  # the start from rest, 0.2 m behind, slips
    np.testing.assert_allclose(f_d, ed["f_d_eq18"], rtol=0, atol=1e-12)
    # ... and the library's eq. (18) is the hand-written one.
    dy = np.asarray(vector_fields(model, sol.ts, sol.ys))
    np.testing.assert_allclose(
        ed["f_d_eq18"], eq18(dy[:, 9:12], ed["actual_traction"], ys[:, 3:6]), rtol=0, atol=1e-11
    )


def test_fd_is_eq18_rotated_by_the_heading_in_the_body_frame(low_mu):
    """With frame="body" the law commands a_b = Rot(psi)^T tau' - psidot J V in body
    coordinates, and eq. (18) is a_b - Vdot, so f_d = Rot(psi) f_d_eq18 exactly."""
    _, sol, ed = low_mu
    psi = np.asarray(sol.ys)[:, 2]
    assert np.abs(psi).max() > 0.5
    f_d, f18 = np.asarray(ed["f_d"]), np.asarray(ed["f_d_eq18"])
    np.testing.assert_allclose(f_d, rotate_xy(psi, f18), rtol=0, atol=1e-12)
    assert np.abs(f_d - f18).max() > 0.1  # so unrotated they differ


def test_fd_is_commanded_minus_achieved_acceleration(low_mu):
    """tau' by hand from the reference and the state; Xddot as d/dt of the pose rate along
    the closed loop's vector field (forward mode), not the analysis's kinematic formula."""
    model, sol, ed = low_mu
    plant = model.plant
    kp, kv = 2.0, 2.0 * np.sqrt(2.0)
    ys = np.asarray(sol.ys)

    @jax.jit
    def xddot(t, y):
        dy = model.vector_field(t, y, None)
        return jax.jvp(plant.pose_rate, (y[:12],), (dy[:12],))[1]

    acc = np.asarray(jax.vmap(xddot)(sol.ts, sol.ys))
    xd, vd, ad = (np.asarray(q) for q in jax.vmap(model.reference)(sol.ts))
    rate = rotate_xy(ys[:, 2], ys[:, 3:6])
    tau_prime = ad + kv * (vd - rate) + kp * (xd - ys[:, :3])
    np.testing.assert_allclose(ed["f_d"], tau_prime - acc, rtol=0, atol=1e-11)
    assert np.abs(tau_prime - acc).max() > 1.0


def test_lyapunov_bound_and_error_norm(low_mu):
    """||[A]^-1 D|| with [A] = [[0, -I], [Kp, Kv]], D = (0, f_d) (eq. (19)-(21)), by an explicit
    6x6 solve, equals ||Kp^-1 f_d||; ||Y|| = ||(E, Edot)|| by hand."""
    model, sol, ed = low_mu
    kp, kv = 2.0, 2.0 * np.sqrt(2.0)
    A = np.block([[np.zeros((3, 3)), -np.eye(3)], [kp * np.eye(3), kv * np.eye(3)]])
    f_d = np.asarray(ed["f_d"])
    D = np.concatenate([np.zeros_like(f_d), f_d], axis=1)
    bound = np.linalg.norm(np.linalg.solve(A, D.T), axis=0)
    np.testing.assert_allclose(ed["lyapunov_bound"], bound, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(ed["lyapunov_bound"], np.linalg.norm(f_d / kp, axis=1), rtol=1e-12)
    ys = np.asarray(sol.ys)
    xd, vd, _ = (np.asarray(q) for q in jax.vmap(model.reference)(sol.ts))
    E, Edot = xd - ys[:, :3], vd - rotate_xy(ys[:, 2], ys[:, 3:6])
    np.testing.assert_allclose(
        ed["error_norm"], np.sqrt((E**2).sum(1) + (Edot**2).sum(1)), rtol=1e-12
    )


def test_required_traction_zeroes_eq18_and_low_adhesion_margins_go_negative(low_mu):
    """Eq. (22): the traction for which eq. (18) vanishes (with the run's thetaddot). At
    mu_peak = 0.08 it exceeds what the ground gives (negative margins)."""
    model, sol, ed = low_mu
    ys = np.asarray(sol.ys)
    dy = np.asarray(vector_fields(model, sol.ts, sol.ys))
    F_req = np.asarray(ed["required_traction"])
    residual = eq18(dy[:, 9:12], F_req, ys[:, 3:6])
    np.testing.assert_allclose(residual, 0.0, atol=1e-9 * np.abs(F_req).max())
    available = 0.08 * N
    np.testing.assert_allclose(ed["available_traction"], available, rtol=1e-14)
    np.testing.assert_allclose(ed["traction_margin"], 1.0 - np.abs(F_req) / available, rtol=1e-12)
    assert np.asarray(ed["traction_margin"]).min() < -1.0
    # The actual traction never exceeds the curve's peak mu_peak N.
    assert np.abs(np.asarray(ed["actual_traction"])).max() <= available * (1 + 1e-12)


def test_near_ideal_rolling_disturbance_vanishes(high_mu, paper_mu):
    """mu_peak 5 (slope 100): f_d ~ 0 and positive margins. At t = 0 (rolling start) the slip,
    hence the traction, is still 0, so f_d = Xddot_d there; it is excluded."""
    _, _, ed = high_mu
    f_d = np.asarray(ed["f_d"])
    np.testing.assert_allclose(f_d[0], [-0.2 * np.pi**2 / 10, 0.0, 0.0], rtol=1e-12, atol=1e-15)
    assert np.abs(f_d[1:]).max() < 2e-4  # against |Xddot_d| = 0.197 m/s^2
    assert np.asarray(ed["traction_margin"]).min() > 0.9
    F, F_req = np.asarray(ed["actual_traction"]), np.asarray(ed["required_traction"])
    assert np.abs(F[1:] - F_req[1:]).max() < 1e-2 * np.abs(F).max()
    # Lower adhesion (mu_peak 0.8, slope 5.3): a disturbance at least ten times larger.
    f_d_paper = np.asarray(paper_mu[2]["f_d"])
    assert np.abs(f_d_paper[1:]).max() > 10 * np.abs(f_d[1:]).max()
    assert np.asarray(paper_mu[2]["traction_margin"]).min() > 0


def test_error_dynamics_rejects_other_models():
    ts, ys = jnp.zeros(2), jnp.zeros((2, 12))
    pid = ClosedLoop(OmniRobot(), CartesianPID(), Circle())
    with pytest.raises(TypeError, match="ModelBased"):
        error_dynamics(pid, ts, jnp.zeros((2, 15)))
    ideal = ClosedLoop(IdealOmniRobot(), ModelBased(), Circle())
    with pytest.raises(TypeError, match="OmniRobot"):
        error_dynamics(ideal, ts, jnp.zeros((2, 6)))
    with pytest.raises(TypeError, match="ClosedLoop"):
        error_dynamics(OmniRobot(), ts, ys)


def test_repeated_calls_reuse_the_compiled_analysis(low_mu, caplog):
    """New parameter values of the same model structure: no retrace, no recompilation."""
    model, sol, ed = low_mu
    other = ClosedLoop(
        OmniRobot(curve=PiecewiseLinear(mu_peak=0.3)),
        ModelBased(kp=1.0, kv=2.0),
        Circle(radius=1.5, period=15.0),
    )
    with caplog.at_level(logging.WARNING), jax.log_compiles():
        again = error_dynamics(other, sol.ts, sol.ys)
    assert "jit(_one)" not in caplog.text
    assert np.abs(np.asarray(again["f_d"]) - np.asarray(ed["f_d"])).max() > 1e-3  # new values used
