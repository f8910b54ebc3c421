"""Slip definitions (Balakrishna & Ghosal eq. (1); loader paper eq. (16), (19)) and the
gradient-safe helpers of ``jaxslip._numerics``.

References are the papers' formulas written out here, analytic limits and central finite
differences; every value and gradient at standstill is also checked under ``jax_debug_nans``.
"""

import contextlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxslip import _numerics as nm
from jaxslip.tires.slip import DEFAULT_SLIP_EPS, lateral_slip, longitudinal_slip, wheel_slip

EPS = DEFAULT_SLIP_EPS


@contextlib.contextmanager
def debug_nans():
    """``jax_debug_nans`` on for the block, restored afterwards."""
    old = jax.config.jax_debug_nans
    jax.config.update("jax_debug_nans", True)
    try:
        yield
    finally:
        jax.config.update("jax_debug_nans", old)


def central_fd(f, x, h=1e-6):
    return (f(x + h) - f(x - h)) / (2 * h)


# --------------------------------------------------------------------------------------
# eq. (1): wheel slip
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("w_ground", "w_wheel", "expected", "case"),
    [
        (10.0, 15.0, 5.0 / 15.0, "forward, driving: (thetadot - w*) / thetadot"),
        (15.0, 10.0, -5.0 / 15.0, "forward, braking: (thetadot - w*) / w*"),
        (10.0, 10.0, 0.0, "ideal rolling"),
        (-10.0, -15.0, -5.0 / 15.0, "reverse, driving backwards (mirror of forward)"),
        (-15.0, -10.0, 5.0 / 15.0, "reverse, braking (mirror of forward)"),
        (0.0, 20.0, 1.0, "spinning in place"),
        (0.0, -20.0, -1.0, "spinning in place backwards"),
        (20.0, 0.0, -1.0, "locked wheel, moving forward"),
        (-20.0, 0.0, 1.0, "locked wheel, moving backwards"),
        (10.0, -5.0, -1.0, "turning against travel (forward travel)"),
        (-10.0, 5.0, 1.0, "turning against travel (reverse travel)"),
        (5.0, -10.0, -1.0, "against travel, wheel faster"),
        (0.0, 0.0, 0.0, "standstill"),
    ],
)
def test_wheel_slip_quadrants(w_ground, w_wheel, expected, case):
    lam = float(wheel_slip(w_ground, w_wheel))
    # The speeds here are >= 5 rad/s, so the regularisation moves lambda by < 2e-6.
    assert lam == pytest.approx(expected, rel=5e-6, abs=1e-12), case


def test_wheel_slip_range_on_random_grid():
    rng = np.random.default_rng(0)
    wg = np.concatenate([rng.normal(0, 10, 20000), rng.normal(0, 0.01, 5000), np.zeros(10)])
    ww = np.concatenate([rng.normal(0, 10, 20000), rng.normal(0, 0.01, 5000), np.zeros(10)])
    lam = np.asarray(wheel_slip(wg, ww))
    assert np.all(np.isfinite(lam))
    assert np.all(np.abs(lam) <= 1.0)
    # lambda has the sign of the slip velocity thetadot - w*.
    assert np.all(np.sign(lam) == np.sign(ww - wg))


def test_wheel_slip_matches_paper_forward_definition():
    """Eq. (1) for forward motion: ``(thetadot - w*) / max(w*, thetadot)``."""
    rng = np.random.default_rng(1)
    wg = rng.uniform(0.5, 50.0, 5000)
    ww = rng.uniform(0.5, 50.0, 5000)
    paper = (ww - wg) / np.maximum(wg, ww)
    lam = np.asarray(wheel_slip(wg, ww))
    y = np.maximum(wg, ww)
    # Regularisation error bound of the module docstring: relative O((eps/y)^2).
    assert np.all(np.abs(lam - paper) <= 0.5 * (EPS / y) ** 2 * np.abs(paper) + 1e-15)
    np.testing.assert_allclose(lam, paper, rtol=2e-4, atol=0)


def test_wheel_slip_regularisation_error_bound():
    """The module docstring: relative error O((eps/d)^2), below 1e-4 for |d| > 1 rad/s."""
    rng = np.random.default_rng(2)
    wg = rng.uniform(-30, 30, 5000)
    ww = rng.uniform(-30, 30, 5000)
    d = np.maximum.reduce([np.abs(wg), np.abs(ww), np.abs(ww - wg)])
    keep = d > 1.0
    wg, ww, d = wg[keep], ww[keep], d[keep]
    exact = (ww - wg) / d  # eps -> 0
    for eps in (1e-3, 1e-2, 1e-1):
        lam = np.asarray(wheel_slip(wg, ww, eps))
        nz = np.abs(exact) > 1e-3
        rel = np.abs(lam[nz] - exact[nz]) / np.abs(exact[nz])
        x = (eps / d[nz]) ** 2
        # 1 - 1/sqrt(1 + x) lies in [x/2 - 3x^2/8, x/2]: the error is second order in eps/d
        # (up to rounding, 1e-15).
        assert np.all(rel <= 0.5 * x + 1e-15)
        assert np.all(rel >= 0.5 * x - 0.375 * x**2 - 1e-15)
        if eps == DEFAULT_SLIP_EPS:
            assert rel.max() < 1e-4


def test_wheel_slip_is_regularised_not_clipped_at_standstill():
    # Near rest the slip goes smoothly to 0 with slope 1/eps.
    assert float(wheel_slip(0.0, 0.0)) == 0.0
    assert float(wheel_slip(0.0, 1e-6)) == pytest.approx(1e-6 / EPS, rel=1e-6)


SPECIAL_POINTS = [
    (0.0, 0.0),
    (0.0, 1.0),
    (0.0, -1.0),
    (1.0, 0.0),
    (-1.0, 0.0),
    (1.0, 1.0),
    (-1.0, -1.0),
    (1.0, -1.0),
    (-1.0, 1.0),
    (2.0, 1.0),
    (1.0, 2.0),
    (1e-300, 0.0),
    (0.0, -1e-300),
]


def test_wheel_slip_values_and_gradients_finite_at_standstill_and_sign_changes():
    pts = jnp.asarray(SPECIAL_POINTS)
    grad = jax.grad(wheel_slip, argnums=(0, 1))
    hess = jax.hessian(wheel_slip, argnums=(0, 1))
    with debug_nans():
        vals = jax.vmap(wheel_slip)(pts[:, 0], pts[:, 1])
        gs = jax.jit(jax.vmap(grad))(pts[:, 0], pts[:, 1])
        hs = jax.vmap(hess)(pts[:, 0], pts[:, 1])
        for wg, ww in SPECIAL_POINTS[:4]:  # also un-batched, un-jitted
            g = grad(wg, ww)
            assert all(np.isfinite(float(x)) for x in g)
    assert np.all(np.isfinite(vals))
    assert all(np.all(np.isfinite(g)) for g in jax.tree.leaves(gs))
    assert all(np.all(np.isfinite(h)) for h in jax.tree.leaves(hs))
    # At rest: lambda ~ (thetadot - w*) / eps, so the gradient is (-1/eps, 1/eps).
    g0 = grad(0.0, 0.0)
    assert float(g0[0]) == pytest.approx(-1 / EPS)
    assert float(g0[1]) == pytest.approx(1 / EPS)


def test_wheel_slip_is_c1_at_ideal_rolling():
    """At thetadot = w* the max's kink meets a zero numerator: the gradient is continuous."""
    grad = jax.grad(wheel_slip, argnums=(0, 1))
    for w in (3.0, -3.0):
        g_at = np.array(grad(w, w))
        for d in (1e-7, -1e-7):
            g_near = np.array(grad(w, w + d))
            np.testing.assert_allclose(g_near, g_at, atol=1e-6)
        np.testing.assert_allclose(g_at, np.array([-1.0, 1.0]) / np.hypot(w, EPS), rtol=1e-12)


def _far_from_kinks(wg, ww, margin):
    c = np.sort(np.stack([np.abs(wg), np.abs(ww), np.abs(ww - wg)]), axis=0)
    return (c[2] - c[1] > margin) & (np.abs(wg) > margin) & (np.abs(ww) > margin)


def test_wheel_slip_gradient_matches_finite_differences():
    rng = np.random.default_rng(3)
    wg = rng.uniform(-5, 5, 400)
    ww = rng.uniform(-5, 5, 400)
    keep = _far_from_kinks(wg, ww, 0.05)
    wg, ww = wg[keep], ww[keep]
    assert wg.size > 100
    gg, gw = jax.vmap(jax.grad(wheel_slip, argnums=(0, 1)))(wg, ww)
    fd_g = central_fd(lambda x: np.asarray(wheel_slip(x, ww)), wg)
    fd_w = central_fd(lambda x: np.asarray(wheel_slip(wg, x)), ww)
    np.testing.assert_allclose(gg, fd_g, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(gw, fd_w, rtol=1e-6, atol=1e-8)


def test_wheel_slip_broadcasts():
    lam = wheel_slip(jnp.ones((3, 1)), jnp.linspace(0, 2, 4))
    assert lam.shape == (3, 4)


# --------------------------------------------------------------------------------------
# eq. (16): longitudinal slip, eq. (19): lateral slip
# --------------------------------------------------------------------------------------

R = 0.4335  # loader front wheel radius, m


@pytest.mark.parametrize(
    ("v", "omega", "expected"),
    [
        (R * 10.0, 10.0, 0.0),  # rolling
        (0.0, 10.0, 1.0),  # spinning in place
        (0.5 * R * 10.0, 10.0, 0.5),  # driving slip
        (2.0 * R * 10.0, 10.0, -1.0),  # braking
        (5.0 * R * 10.0, 10.0, -4.0),  # braking hard: eq. (16) is unbounded below
    ],
)
def test_longitudinal_slip_values(v, omega, expected):
    paper = 1.0 - v / (R * omega)  # eq. (16) as printed
    assert paper == pytest.approx(expected)
    s = float(longitudinal_slip(v, omega, R))
    assert s == pytest.approx(paper, rel=1e-6, abs=1e-12)


def test_longitudinal_slip_matches_eq16_and_error_bound():
    rng = np.random.default_rng(4)
    omega = rng.uniform(0.5, 40, 2000)
    v = rng.uniform(0, 20, 2000)
    paper = 1.0 - v / (R * omega)
    s = np.asarray(longitudinal_slip(v, omega, R))
    assert np.all(np.abs(s - paper) <= 0.5 * (EPS / omega) ** 2 * np.abs(paper) + 1e-14)


def test_longitudinal_slip_reverse_mirrors_forward_and_locked_wheel():
    rng = np.random.default_rng(5)
    omega = rng.uniform(0.5, 40, 100)
    v = rng.uniform(0, 20, 100)
    np.testing.assert_allclose(
        longitudinal_slip(-v, -omega, R), -longitudinal_slip(v, omega, R), rtol=1e-14
    )
    # Sign of the slip velocity r thetadot - v (of the traction force) in every quadrant.
    vv = rng.normal(0, 5, 1000)
    ww = rng.normal(0, 10, 1000)
    assert np.all(np.sign(longitudinal_slip(vv, ww, R)) == np.sign(R * ww - vv))
    # A locked wheel sliding forward: -v / (r eps), finite.
    assert float(longitudinal_slip(2.0, 0.0, R)) == pytest.approx(-2.0 / (R * EPS))


@pytest.mark.parametrize(("v_x", "v_z", "omega"), [(3.0, 0.4, 8.0), (3.0, -1.0, 6.0)])
def test_lateral_slip_matches_eq19(v_x, v_z, omega):
    s_x = 1.0 - v_x / (R * omega)  # eq. (16)
    tan_alpha = -v_z / v_x
    paper = (1.0 - s_x) * tan_alpha  # eq. (19) as printed
    assert float(lateral_slip(v_z, omega, R)) == pytest.approx(paper, rel=1e-5)


def test_lateral_slip_finite_at_zero_forward_speed_and_opposes_sideways_motion():
    # Sliding sideways from rest (V_x = 0, where eq. (19) as printed is 0/0).
    assert float(lateral_slip(0.2, 0.0, R)) == pytest.approx(-0.2 / (R * EPS))
    rng = np.random.default_rng(6)
    vz = rng.normal(0, 1, 500)
    om = rng.normal(0, 10, 500)
    # Lateral slip (and so the lateral force) opposes the sideways velocity, in forward and
    # reverse rolling alike.
    assert np.all(np.sign(lateral_slip(vz, om, R)) == -np.sign(vz))


def test_eq16_eq19_gradients_finite_at_standstill():
    pts = [(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (-1.0, 0.0), (R, 1.0), (-R, -1.0)]
    with debug_nans():
        for v, w in pts:
            for f in (longitudinal_slip, lateral_slip):
                val = f(v, w, R)
                g = jax.grad(f, argnums=(0, 1, 2))(v, w, R)
                assert np.isfinite(float(val))
                assert all(np.isfinite(float(x)) for x in g)


def test_eq16_gradient_matches_finite_differences():
    rng = np.random.default_rng(7)
    v = rng.uniform(-10, 10, 200)
    w = rng.choice([-1, 1], 200) * rng.uniform(0.3, 30, 200)
    gv, gw = jax.vmap(jax.grad(longitudinal_slip, argnums=(0, 1)), in_axes=(0, 0, None))(v, w, R)
    np.testing.assert_allclose(
        gv, central_fd(lambda x: np.asarray(longitudinal_slip(x, w, R)), v), rtol=1e-6, atol=1e-9
    )
    np.testing.assert_allclose(
        gw, central_fd(lambda x: np.asarray(longitudinal_slip(v, x, R)), w), rtol=1e-6, atol=1e-9
    )
    gz = jax.vmap(jax.grad(lateral_slip, argnums=1), in_axes=(0, 0, None))(v, w, R)
    np.testing.assert_allclose(
        gz, central_fd(lambda x: np.asarray(lateral_slip(v, x, R)), w), rtol=1e-6, atol=1e-9
    )


# --------------------------------------------------------------------------------------
# _numerics
# --------------------------------------------------------------------------------------


def test_safe_div_values_and_gradients_at_zero():
    assert float(nm.safe_div(3.0, 2.0)) == 1.5
    assert float(nm.safe_div(3.0, 0.0)) == 0.0
    assert float(nm.safe_div(3.0, 0.0, fill=7.0)) == 7.0
    with debug_nans():
        g = jax.grad(lambda n, d: nm.safe_div(n, d), argnums=(0, 1))(3.0, 0.0)
        g2 = jax.grad(lambda x: nm.safe_div(x, x))(0.0)
    assert [float(x) for x in g] == [0.0, 0.0]
    assert float(g2) == 0.0
    gn, gd = jax.grad(lambda n, d: nm.safe_div(n, d), argnums=(0, 1))(3.0, 2.0)
    assert float(gn) == pytest.approx(0.5) and float(gd) == pytest.approx(-0.75)


def test_safe_norm_values_and_gradients_at_zero():
    x = jnp.array([3.0, 4.0])
    assert float(nm.safe_norm(x)) == pytest.approx(5.0)
    assert float(nm.safe_norm(x, eps=12.0)) == pytest.approx(13.0)
    np.testing.assert_allclose(jax.grad(nm.safe_norm)(x), x / 5.0)
    with debug_nans():
        g0 = jax.grad(nm.safe_norm)(jnp.zeros(3))
        g_eps = jax.grad(lambda x: nm.safe_norm(x, eps=0.1))(jnp.zeros(3))
    assert float(nm.safe_norm(jnp.zeros(3))) == 0.0
    np.testing.assert_array_equal(g0, 0.0)
    np.testing.assert_array_equal(g_eps, 0.0)
    np.testing.assert_allclose(nm.safe_norm(jnp.ones((4, 2)), axis=-1), np.sqrt(2.0))


def test_safe_sqrt_values_and_gradients_at_zero():
    # An RMS over an all-zero signal: the plain sqrt has an infinite derivative there, so
    # forward mode gives inf * 0 = nan (a loader objective did).
    assert float(nm.safe_sqrt(4.0)) == 2.0 and float(nm.safe_sqrt(0.0)) == 0.0
    assert float(jax.grad(nm.safe_sqrt)(4.0)) == pytest.approx(0.25)
    with debug_nans():
        assert float(jax.grad(nm.safe_sqrt)(0.0)) == 0.0
        _, tangent = jax.jvp(lambda a: nm.safe_sqrt(a * a * 0.0), (1.0,), (1.0,))
    assert float(tangent) == 0.0


def test_smooth_abs_and_sign():
    x = np.linspace(-3, 3, 61)
    np.testing.assert_allclose(nm.smooth_abs(x, 0.1), np.sqrt(x**2 + 0.01))
    assert float(nm.smooth_abs(0.0, 0.1)) == pytest.approx(0.1)
    assert float(nm.smooth_sign(0.0, 0.1)) == 0.0
    with debug_nans():
        assert float(jax.grad(nm.smooth_sign)(0.0, 0.1)) == pytest.approx(10.0)
        assert float(jax.grad(nm.smooth_abs)(0.0, 0.1)) == 0.0


@pytest.mark.parametrize("width", [0.01, 0.3, 2.0])
def test_smooth_ramp_equals_ramp_outside_width_and_is_c1(width):
    x = np.linspace(-3 * width, 3 * width, 601)
    out = np.abs(x) >= width
    np.testing.assert_array_equal(
        np.asarray(nm.smooth_ramp(x, width))[out], np.maximum(x, 0.0)[out]
    )
    np.testing.assert_array_equal(nm.ramp(x), np.maximum(x, 0.0))
    # Inside: the parabola (x + w)^2 / (4 w), at most w / 4 above the ramp (at x = 0).
    inside = ~out
    np.testing.assert_allclose(
        np.asarray(nm.smooth_ramp(x, width))[inside], (x[inside] + width) ** 2 / (4 * width)
    )
    err = np.asarray(nm.smooth_ramp(x, width)) - np.maximum(x, 0.0)
    assert err.min() >= 0.0 and err.max() == pytest.approx(width / 4)
    # C1: value and derivative continuous across the joins at +-width.
    f = lambda z: nm.smooth_ramp(z, width)  # noqa: E731
    df = jax.grad(f)
    for edge, slope in ((-width, 0.0), (width, 1.0)):
        d = 1e-9 * width
        assert float(f(edge + d)) == pytest.approx(float(f(edge - d)), abs=1e-8 * width)
        assert float(df(edge - d)) == pytest.approx(slope, abs=1e-8)
        assert float(df(edge + d)) == pytest.approx(slope, abs=1e-8)
    with debug_nans():
        assert float(df(0.0)) == pytest.approx(0.5)
        assert np.isfinite(float(jax.grad(nm.smooth_ramp, argnums=1)(0.0, width)))
