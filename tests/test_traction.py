"""Traction curves (``jaxslip.tires.traction``) against the papers' formulas written out here,
closed-form peaks, an independent scalar optimiser and finite differences."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

import jaxslip
from jaxslip import UnknownNameError
from jaxslip.tires.traction import (
    BURCKHARDT_SURFACES,
    TRACTION_CURVES,
    AbstractTractionCurve,
    BiParametric,
    Burckhardt,
    Dugoff,
    MagicFormula,
    PiecewiseLinear,
    SmoothPiecewiseLinear,
)

GRID = np.linspace(-1.0, 1.0, 4001)  # contains 0, +-0.15 and +-1 (step 5e-4)


def eq23(lam: float, mu_peak: float) -> float:
    """Eq. (23) of Balakrishna & Ghosal, its three printed lines transcribed literally."""
    if -0.15 < lam < 0.15:
        return (lam - 0.15) * mu_peak / 0.15 + mu_peak
    if 0.15 <= lam <= 1.00:
        return -(lam - 0.15) * 0.34 * mu_peak / 0.85 + mu_peak
    if -0.15 >= lam >= -1.00:
        return -(lam + 0.15) * 0.34 * mu_peak / 0.85 - mu_peak
    raise ValueError("eq. (23) is printed for |lambda| <= 1 only")


# One representative of every curve (name -> factory of the curve from its main parameter).
CURVES = {
    "piecewise_linear": (lambda p: PiecewiseLinear(mu_peak=p), 0.8),
    "smooth_piecewise_linear": (lambda p: SmoothPiecewiseLinear(mu_peak=p, width=0.02), 0.8),
    "bi_parametric": (lambda p: BiParametric(mu_max=p, s_kr=0.12), 0.7),
    "magic_formula": (lambda p: MagicFormula(D=p), 0.9),
    "burckhardt": (lambda p: Burckhardt(c1=p), 1.2801),
    "dugoff": (lambda p: Dugoff(mu=p), 0.8),
}


def test_every_registered_curve_is_covered():
    assert set(TRACTION_CURVES.names()) == set(CURVES)


# --------------------------------------------------------------------------------------
# eq. (23)
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("mu_peak", [0.1, 0.3, 0.8])
def test_piecewise_linear_is_eq23(mu_peak):
    c = PiecewiseLinear(mu_peak=mu_peak)
    ref = np.array([eq23(x, mu_peak) for x in GRID])
    np.testing.assert_allclose(np.asarray(c(GRID)), ref, rtol=1e-13, atol=1e-15)
    # The named points of the text: peak at +-0.15, 0.66 mu_peak at +-1, origin.
    np.testing.assert_allclose(c(jnp.array([0.15, -0.15])), [mu_peak, -mu_peak], rtol=1e-14)
    np.testing.assert_allclose(
        c(jnp.array([1.0, -1.0])), [0.66 * mu_peak, -0.66 * mu_peak], rtol=1e-14
    )
    assert float(c(0.0)) == 0.0
    # Linear through the origin in between, slope mu_peak / 0.15.
    inner = GRID[np.abs(GRID) <= 0.15]
    np.testing.assert_allclose(c(inner), inner * mu_peak / 0.15, rtol=1e-13, atol=1e-16)
    # Beyond |lambda| = 1 (only eq. (16)-type slips get there) it stays at 0.66 mu_peak.
    np.testing.assert_allclose(c(jnp.array([1.5, -3.0])), [0.66 * mu_peak, -0.66 * mu_peak])


def test_piecewise_linear_general_parameters():
    c = PiecewiseLinear(mu_peak=0.5, lambda_peak=0.3, full_slip_ratio=0.2)
    np.testing.assert_allclose(
        c(jnp.array([0.3, -0.3, 1.0, -1.0, 0.15])), [0.5, -0.5, 0.1, -0.1, 0.25]
    )
    # Falling line through (0.3, 0.5) and (1, 0.1).
    np.testing.assert_allclose(c(0.65), 0.5 - 0.35 * 0.4 / 0.7)
    assert c.peak() == (pytest.approx(0.3), pytest.approx(0.5))


@pytest.mark.parametrize("name", sorted(CURVES))
def test_curves_are_odd_and_continuous(name):
    make, p = CURVES[name]
    c = make(p)
    s = np.concatenate([GRID, np.linspace(-3, 3, 601)])
    np.testing.assert_allclose(np.asarray(c(-s)), -np.asarray(c(s)), rtol=1e-13, atol=1e-15)
    # Continuity: across every grid point, including the kinks of eq. (23), a jump of 2e-9 in
    # slip moves mu by no more than a Lipschitz bound (slopes here are < 60).
    h = 1e-9
    jump = np.abs(np.asarray(c(s + h)) - np.asarray(c(s - h)))
    assert jump.max() < 60 * 2 * h + 1e-14
    assert np.all(np.isfinite(np.asarray(c(s))))


# --------------------------------------------------------------------------------------
# SmoothPiecewiseLinear
# --------------------------------------------------------------------------------------


def _slopes(mu_peak=0.8, lambda_peak=0.15, ratio=0.66):
    return mu_peak / lambda_peak, (1 - ratio) * mu_peak / (1 - lambda_peak)


@pytest.mark.parametrize("width", [0.04, 0.02, 0.01, 0.005])
def test_smooth_piecewise_linear_converges_to_eq23(width):
    mu = 0.8
    sm, pl = SmoothPiecewiseLinear(mu_peak=mu, width=width), PiecewiseLinear(mu_peak=mu)
    a, b = _slopes(mu)
    err = np.abs(np.asarray(sm(GRID)) - np.asarray(pl(GRID)))
    # Largest difference (a + b) w / 4, at the peak (in the grid), linear in w.
    assert err.max() == pytest.approx((a + b) * width / 4, rel=1e-12)
    assert abs(GRID[np.argmax(err)]) == pytest.approx(0.15)
    # At +-1 the blend of the falling line into the flat tail: b w / 4.
    assert float(pl(1.0) - sm(1.0)) == pytest.approx(-b * width / 4, rel=1e-12)
    # Identical away from the kinks.
    far = (np.abs(np.abs(GRID) - 0.15) >= width) & (np.abs(np.abs(GRID) - 1.0) >= width)
    np.testing.assert_allclose(np.asarray(sm(GRID))[far], np.asarray(pl(GRID))[far], atol=1e-15)


def test_smooth_piecewise_linear_is_c1_and_eq23_is_not():
    sm = SmoothPiecewiseLinear(mu_peak=0.8, width=0.02)
    pl = PiecewiseLinear(mu_peak=0.8)
    d = 1e-9
    for kink in (0.15, -0.15, 1.0, -1.0):
        for x in (kink, kink - 0.02, kink + 0.02):  # the kink and the blend's two joins
            gl, gr = jax.grad(sm)(x - d), jax.grad(sm)(x + d)
            assert float(gl) == pytest.approx(float(gr), abs=1e-6), x
    a, b = _slopes(0.8)
    # The unsmoothed curve's slope jumps from a to -b at the peak: the check above can fail.
    assert float(jax.grad(pl)(0.15 - d)) == pytest.approx(a)
    assert float(jax.grad(pl)(0.15 + d)) == pytest.approx(-b)
    # The smooth curve's slopes away from the kinks are eq. (23)'s.
    assert float(jax.grad(sm)(0.05)) == pytest.approx(a)
    assert float(jax.grad(sm)(0.5)) == pytest.approx(-b)
    assert float(jax.grad(sm)(1.5)) == 0.0


@pytest.mark.parametrize(
    "kw",
    [
        {"width": 0.03},
        {"width": 0.1},
        {"width": 0.15},
        {"lambda_peak": 0.3, "full_slip_ratio": 0.1, "width": 0.2},
        {"lambda_peak": 0.8, "full_slip_ratio": 0.9, "width": 0.09},
    ],
)
def test_smooth_piecewise_linear_peak_is_the_true_max(kw):
    c = SmoothPiecewiseLinear(mu_peak=0.6, **kw)
    s_peak, mu_peak = c.peak()
    res = minimize_scalar(
        lambda s: -float(c(s)), bounds=(0.0, 1.0), method="bounded", options={"xatol": 1e-12}
    )
    assert float(mu_peak) == pytest.approx(-res.fun, rel=1e-10)
    assert float(s_peak) == pytest.approx(res.x, abs=1e-5)
    s = np.linspace(0, 1, 200001)
    assert np.asarray(c(s)).max() <= float(mu_peak) + 1e-14


# --------------------------------------------------------------------------------------
# Loader paper, eq. (17)-(18)
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(("mu_max", "s_kr"), [(0.7, 0.15), (0.4, 0.05), (1.1, 0.3)])
def test_bi_parametric_eq17_18(mu_max, s_kr):
    c = BiParametric(mu_max=mu_max, s_kr=s_kr)
    mu1, mu2 = 4 * mu_max * s_kr, s_kr  # eq. (18)
    ref = mu1 * GRID / (mu2 + np.abs(GRID)) ** 2  # eq. (17)
    np.testing.assert_allclose(np.asarray(c(GRID)), ref, rtol=1e-13, atol=1e-16)
    assert float(c(s_kr)) == pytest.approx(mu_max, rel=1e-14)
    res = minimize_scalar(
        lambda s: -float(c(s)), bounds=(0, 1), method="bounded", options={"xatol": 1e-12}
    )
    assert res.x == pytest.approx(s_kr, abs=1e-6)
    assert -res.fun == pytest.approx(mu_max, rel=1e-12)
    s_peak, mu_peak = c.peak()
    assert (float(s_peak), float(mu_peak)) == (pytest.approx(s_kr), pytest.approx(mu_max))


# --------------------------------------------------------------------------------------
# Burckhardt
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("surface", sorted(BURCKHARDT_SURFACES))
def test_burckhardt_surfaces_values_peak_and_slope(surface):
    c1, c2, c3 = BURCKHARDT_SURFACES[surface]
    c = Burckhardt.from_surface(surface)
    assert (float(c.c1), float(c.c2), float(c.c3)) == (c1, c2, c3)
    ref = np.sign(GRID) * (c1 * (1 - np.exp(-c2 * np.abs(GRID))) - c3 * np.abs(GRID))
    np.testing.assert_allclose(np.asarray(c(GRID)), ref, rtol=1e-12, atol=1e-15)
    # Closed-form peak vs a numeric maximisation.
    s_peak, mu_peak = c.peak()
    res = minimize_scalar(
        lambda s: -float(c(s)), bounds=(0, 1), method="bounded", options={"xatol": 1e-12}
    )
    assert float(mu_peak) == pytest.approx(-res.fun, rel=1e-9)
    if c3 > 0:
        assert float(s_peak) == pytest.approx(math.log(c1 * c2 / c3) / c2, rel=1e-12)
        assert float(s_peak) == pytest.approx(res.x, abs=1e-5)
    # Slope at exactly zero slip: c1 c2 - c3 (not the 0 that sign(s) would give).
    assert float(jax.grad(c)(0.0)) == pytest.approx(c1 * c2 - c3, rel=1e-12)
    assert float(c(0.0)) == 0.0


def test_burckhardt_monotone_case_peaks_at_full_slip():
    c = Burckhardt(c1=1.0, c2=0.5, c3=0.1)  # c3 < c1 c2 exp(-c2): still rising at s = 1
    s_peak, mu_peak = c.peak()
    assert float(s_peak) == 1.0
    assert float(mu_peak) == pytest.approx(1.0 - math.exp(-0.5) - 0.1)


def test_burckhardt_bad_surface():
    with pytest.raises(ValueError, match="mud") as err:
        Burckhardt.from_surface("mud")
    for name in BURCKHARDT_SURFACES:
        assert name in str(err.value)


# --------------------------------------------------------------------------------------
# Magic Formula
# --------------------------------------------------------------------------------------


def test_magic_formula_hand_value():
    B, C, D, E, sh, sv = 10.0, 1.9, 1.0, 0.97, 0.0, 0.0
    x = 0.1 + sh
    phi = B * x - E * (B * x - math.atan(B * x))
    ref = D * math.sin(C * math.atan(phi)) + sv
    assert ref == pytest.approx(0.9558, abs=1e-4)  # computed by hand
    assert float(MagicFormula()(0.1)) == pytest.approx(ref, rel=1e-14)
    # With shifts and other factors.
    m = MagicFormula(B=7.0, C=1.5, D=0.8, E=-0.5, shift_h=0.01, shift_v=-0.02)
    x = 0.2 + 0.01
    ref = 0.8 * math.sin(1.5 * math.atan(7 * x + 0.5 * (7 * x - math.atan(7 * x)))) - 0.02
    assert float(m(0.2)) == pytest.approx(ref, rel=1e-14)


@pytest.mark.parametrize(("B", "C", "E"), [(10.0, 1.9, 0.97), (12.0, 1.65, 0.0), (5.0, 1.3, -1.0)])
def test_magic_formula_peak_is_D(B, C, E):
    """The maximum D is reached where C arctan(.) = pi / 2 (C > 1)."""
    m = MagicFormula(B=B, C=C, D=0.9, E=E)
    target = math.tan(math.pi / (2 * C))
    x = brentq(lambda x: B * x - E * (B * x - math.atan(B * x)) - target, 1e-9, 1.0, xtol=1e-15)
    s_peak, mu_peak = m.peak()  # the default numeric peak
    assert float(mu_peak) == pytest.approx(0.9, rel=1e-9)
    assert float(s_peak) == pytest.approx(x, rel=1e-5)


# --------------------------------------------------------------------------------------
# Dugoff
# --------------------------------------------------------------------------------------


def test_dugoff_linear_region_and_saturation():
    mu, cx, cy = 0.8, 10.0, 8.0
    c = Dugoff(mu=mu, cx=cx, cy=cy)
    s_sat = mu / (2 * cx)  # L = 1
    lin = np.linspace(-s_sat, s_sat, 101)
    np.testing.assert_allclose(np.asarray(c(lin)), cx * lin, rtol=1e-14, atol=1e-16)
    sat = np.linspace(s_sat * 1.001, 50.0, 500)
    L = mu / (2 * cx * sat)
    np.testing.assert_allclose(np.asarray(c(sat)), cx * sat * L * (2 - L), rtol=1e-13)
    np.testing.assert_allclose(np.asarray(c(sat)), mu - mu**2 / (4 * cx * sat), rtol=1e-13)
    assert float(c(1e6)) == pytest.approx(mu, rel=1e-6)
    assert np.all(np.asarray(c(sat)) < mu)
    # Pure lateral slip: linear with cy.
    np.testing.assert_allclose(c.combined(0.0, 0.01)[1], cy * 0.01, rtol=1e-14)


def test_dugoff_combined_inside_friction_circle():
    mu, cx, cy = 0.8, 10.0, 8.0
    c = Dugoff(mu=mu, cx=cx, cy=cy)
    rng = np.random.default_rng(0)
    sx = rng.normal(0, 0.5, 5000)
    sy = rng.normal(0, 0.5, 5000)
    mx, my = (np.asarray(a) for a in c.combined(sx, sy))
    mag = np.hypot(mx, my)
    assert np.all(mag <= mu + 1e-15)
    den = 2 * np.hypot(cx * sx, cy * sy)
    L = mu / den
    sat = L < 1
    np.testing.assert_allclose(mag[sat], mu * (1 - L[sat] / 2), rtol=1e-12)
    np.testing.assert_allclose(mx[~sat], cx * sx[~sat], rtol=1e-14)
    np.testing.assert_allclose(my[~sat], cy * sy[~sat], rtol=1e-14)
    # Large combined slip: on the friction circle, along (cx sx, cy sy).
    bx, by = c.combined(300.0, -400.0)
    assert float(jnp.hypot(bx, by)) == pytest.approx(mu, rel=1e-3)
    assert float(by / bx) == pytest.approx(cy * -400.0 / (cx * 300.0), rel=1e-12)


def test_dugoff_is_c1_at_saturation_onset():
    c = Dugoff(mu=0.8, cx=10.0, cy=8.0)
    s_sat = 0.8 / 20.0
    d = 1e-9
    g = jax.grad(c)
    assert float(g(s_sat - d)) == pytest.approx(10.0)
    assert float(g(s_sat + d)) == pytest.approx(10.0, rel=1e-6)
    assert float(c(s_sat + d)) == pytest.approx(float(c(s_sat - d)), abs=1e-7)
    # Combined: the Jacobian is continuous across L = 1 along a diagonal direction.
    jac = jax.jacfwd(lambda s: jnp.stack(c.combined(s[0], s[1])))
    u = np.array([3.0, 4.0]) / 5.0
    r_sat = 0.8 / (2 * np.hypot(10 * u[0], 8 * u[1]))
    np.testing.assert_allclose(jac((r_sat - d) * u), jac((r_sat + d) * u), atol=1e-5)
    with jax.debug_nans(True):
        j0 = jac(jnp.zeros(2))
    np.testing.assert_allclose(j0, np.diag([10.0, 8.0]))


# --------------------------------------------------------------------------------------
# Generic combined() and peak()
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name", ["piecewise_linear", "bi_parametric", "magic_formula", "burckhardt"]
)
def test_default_combined_is_isotropic_similarity(name):
    make, p = CURVES[name]
    c = make(p)
    rng = np.random.default_rng(1)
    sx = rng.normal(0, 0.3, 300)
    sy = rng.normal(0, 0.3, 300)
    mx, my = (np.asarray(a) for a in c.combined(sx, sy))
    s = np.hypot(sx, sy)
    mu_s = np.asarray(c(s))
    np.testing.assert_allclose(mx, mu_s * sx / s, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(my, mu_s * sy / s, rtol=1e-12, atol=1e-15)
    # Pure longitudinal slip is the curve itself.
    np.testing.assert_allclose(c.combined(GRID, 0.0)[0], c(GRID), rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(c.combined(GRID, 0.0)[1], 0.0)
    # At (0, 0): zero force, and the Jacobian is mu'(0) times the identity, finite.
    jac = jax.jacrev(lambda v: jnp.stack(c.combined(v[0], v[1])))
    with jax.debug_nans(True):
        j0 = jac(jnp.zeros(2))
        mx0, my0 = c.combined(0.0, 0.0)
    slope0 = float(jax.grad(c)(0.0))
    np.testing.assert_allclose(j0, slope0 * np.eye(2), rtol=1e-12)
    assert float(mx0) == 0.0 and float(my0) == 0.0


@pytest.mark.parametrize(
    ("curve", "s_ref", "mu_ref", "s_tol"),
    [
        (PiecewiseLinear(mu_peak=0.8), 0.15, 0.8, 5e-4),  # a kink: grid accuracy
        (BiParametric(mu_max=0.7, s_kr=0.12), 0.12, 0.7, 1e-6),
        (Burckhardt(), math.log(1.2801 * 23.99 / 0.52) / 23.99, None, 1e-6),
        (SmoothPiecewiseLinear(mu_peak=0.8, width=0.03), None, None, 1e-6),
    ],
)
def test_default_numeric_peak_matches_closed_forms(curve, s_ref, mu_ref, s_tol):
    s_num, mu_num = AbstractTractionCurve.peak(curve)
    s_cf, mu_cf = curve.peak()
    s_ref = float(s_cf) if s_ref is None else s_ref
    mu_ref = float(mu_cf) if mu_ref is None else mu_ref
    assert float(s_cf) == pytest.approx(s_ref, rel=1e-12)
    assert float(mu_cf) == pytest.approx(mu_ref, rel=1e-12)
    assert float(s_num) == pytest.approx(s_ref, abs=s_tol)
    assert float(mu_num) == pytest.approx(mu_ref, rel=1e-4)


# --------------------------------------------------------------------------------------
# Transformations
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(CURVES))
def test_jit_vmap_and_parameter_gradients(name):
    make, p = CURVES[name]
    s = jnp.array([-0.6, -0.05, 0.03, 0.2, 0.7])  # away from the kinks of eq. (23)
    c = make(p)
    np.testing.assert_allclose(jax.jit(lambda c, s: c(s))(c, s), c(s), rtol=1e-15)
    # vmap over modules built from an array of parameters.
    ps = jnp.array([0.8, 0.9, 1.0, 1.1]) * p
    batch = eqx.filter_vmap(make)(ps)
    out = eqx.filter_vmap(lambda c: c(s))(batch)
    ref = np.stack([np.asarray(make(float(q))(s)) for q in ps])
    np.testing.assert_allclose(out, ref, rtol=1e-14)
    # Gradient w.r.t. the parameter against a central finite difference.
    g = jax.jit(jax.vmap(jax.grad(lambda q, x: make(q)(x)), in_axes=(None, 0)))(p, s)
    h = 1e-6 * p
    fd = (np.asarray(make(p + h)(s)) - np.asarray(make(p - h)(s))) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-7, atol=1e-9)
    # Also the peak, differentiated w.r.t. the parameter.
    gp = jax.grad(lambda q: make(q).peak()[1])(p)
    fdp = (float(make(p + h).peak()[1]) - float(make(p - h).peak()[1])) / (2 * h)
    assert float(gp) == pytest.approx(fdp, rel=1e-6)


def test_vmap_over_stacked_curves_with_numpy_leaves():
    cs = [PiecewiseLinear(mu_peak=m) for m in (0.1, 0.3, 0.8)]
    stacked = jax.tree.map(lambda *x: np.stack(x), *cs)
    out = eqx.filter_vmap(lambda c: c(0.5))(stacked)
    np.testing.assert_allclose(out, [eq23(0.5, m) for m in (0.1, 0.3, 0.8)], rtol=1e-14)


# --------------------------------------------------------------------------------------
# Registry and validation
# --------------------------------------------------------------------------------------


def test_registry_lookup_and_unknown_name():
    assert TRACTION_CURVES["piecewise_linear"] is PiecewiseLinear
    assert TRACTION_CURVES["burckhardt"] is Burckhardt
    assert jaxslip.TRACTION_CURVES is TRACTION_CURVES
    assert TRACTION_CURVES.name_of(Dugoff(mu=0.5)) == "dugoff"
    with pytest.raises(UnknownNameError) as err:
        TRACTION_CURVES["pacejka"]
    assert isinstance(err.value, KeyError)
    msg = str(err.value)
    assert "pacejka" in msg
    for name in CURVES:
        assert name in msg


@pytest.mark.parametrize(
    ("factory", "field"),
    [
        (lambda: PiecewiseLinear(mu_peak=-0.1), "mu_peak"),
        (lambda: PiecewiseLinear(mu_peak=0.0), "mu_peak"),
        (lambda: PiecewiseLinear(mu_peak=float("nan")), "mu_peak"),
        (lambda: PiecewiseLinear(mu_peak=np.array([0.3, -0.1])), "mu_peak"),
        (lambda: PiecewiseLinear(mu_peak=0.5, lambda_peak=1.0), "lambda_peak"),
        (lambda: PiecewiseLinear(mu_peak=0.5, lambda_peak=1.5), "lambda_peak"),
        (lambda: PiecewiseLinear(mu_peak=0.5, lambda_peak=0.0), "lambda_peak"),
        (lambda: PiecewiseLinear(mu_peak=0.5, full_slip_ratio=1.5), "full_slip_ratio"),
        (lambda: PiecewiseLinear(mu_peak=0.5, full_slip_ratio=-0.1), "full_slip_ratio"),
        (lambda: SmoothPiecewiseLinear(mu_peak=-1.0), "mu_peak"),
        (lambda: SmoothPiecewiseLinear(mu_peak=0.5, lambda_peak=1.0), "lambda_peak"),
        (lambda: SmoothPiecewiseLinear(mu_peak=0.5, width=0.0), "width"),
        (lambda: SmoothPiecewiseLinear(mu_peak=0.5, width=0.2), "width"),  # > lambda_peak
        (lambda: SmoothPiecewiseLinear(mu_peak=0.5, lambda_peak=0.8, width=0.2), "width"),
        (lambda: BiParametric(mu_max=-0.7), "mu_max"),
        (lambda: BiParametric(mu_max=0.7, s_kr=0.0), "s_kr"),
        (lambda: MagicFormula(D=-1.0), "D"),
        (lambda: MagicFormula(B=0.0), "B"),
        (lambda: Burckhardt(c1=-1.0), "c1"),
        (lambda: Burckhardt(c2=0.0), "c2"),
        (lambda: Dugoff(mu=-0.5), "mu"),
        (lambda: Dugoff(mu=0.5, cx=0.0), "cx"),
        (lambda: Dugoff(mu=0.5, cy=-1.0), "cy"),
    ],
)
def test_bad_parameters_raise_naming_the_field(factory, field):
    with pytest.raises(ValueError, match=rf"\.{field} must"):
        factory()


def test_full_slip_ratio_bounds_keep_the_peak_at_lambda_peak():
    for ratio in (0.0, 1.0):
        c = PiecewiseLinear(mu_peak=0.5, full_slip_ratio=ratio)
        s = np.linspace(0, 1, 10001)
        assert np.asarray(c(s)).max() == pytest.approx(float(c.peak()[1]), rel=1e-14)


def test_direct_calls_compile_once_per_shape_not_per_value():
    # Curves are compiled programs for direct calls; a Python float is traced, so calling
    # the curve at many scalar slips (a plotting loop) compiles once.
    c = jaxslip.SmoothPiecewiseLinear(mu_peak=0.7, lambda_peak=0.12)
    compiles = []

    def listen(event, _duration, **_kw):
        if event.endswith("backend_compile_duration"):
            compiles.append(event)

    first = float(c(0.05))
    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        values = [float(c(s)) for s in (0.1, 0.2, 0.3, -0.4)]
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert compiles == []
    np.testing.assert_allclose(values, np.asarray(c(jnp.asarray([0.1, 0.2, 0.3, -0.4]))))
    assert first == pytest.approx(float(c(jnp.asarray(0.05))))
