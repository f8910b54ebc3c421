"""Traction-curve fitting (``jaxslip.identification.curves``): recovery of known parameters from
synthetic samples, bounds, Gauss-Newton standard errors against a Monte-Carlo estimate, the
identifiability warning, input errors and the optax path."""

import json
import re
import warnings

import numpy as np
import pytest

from jaxslip.identification.curves import (
    METRICS,
    TRACE_COUNTS,
    CurveFit,
    IdentifiabilityWarning,
    ParameterAtBoundWarning,
    fit_curve,
    fits_dataset,
    fittable_parameters,
    metric_table,
)
from jaxslip.tires.traction import (
    BiParametric,
    Burckhardt,
    MagicFormula,
    PiecewiseLinear,
    SmoothPiecewiseLinear,
)

SLIP = np.linspace(-0.05, 0.8, 48)
NOISE = 0.005

# name -> (true curve, start curve ~30-50% off, fitted parameters)
CASES = {
    "bi_parametric": (BiParametric(0.7, 0.12), BiParametric(0.45, 0.17), ["mu_max", "s_kr"]),
    "smooth_piecewise_linear": (
        SmoothPiecewiseLinear(0.8, 0.15, 0.66, 0.03),
        SmoothPiecewiseLinear(0.5, 0.21, 0.66, 0.03),
        ["mu_peak", "lambda_peak"],
    ),
    "burckhardt": (
        Burckhardt(1.2801, 23.99, 0.52),
        Burckhardt(0.85, 34.0, 0.75),
        ["c1", "c2", "c3"],
    ),
    "magic_formula": (
        MagicFormula(B=10.0, C=1.65, D=1.0, E=0.5),
        MagicFormula(B=13.0, C=1.15, D=0.7, E=0.65),
        ["B", "C", "D", "E"],
    ),
}


def _truth(curve, names):
    return {n: float(np.asarray(getattr(curve, n))) for n in names}


def _fit_quietly(*args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("error", IdentifiabilityWarning)  # good data: must not warn
        return fit_curve(*args, **kwargs)


# --------------------------------------------------------------------------------------
# Recovery
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("noisy", [False, True], ids=["exact", "noisy"])
def test_recovers_known_parameters(name, noisy):
    true, start, names = CASES[name]
    mu = np.asarray(true(SLIP))
    if noisy:
        mu = mu + NOISE * np.random.default_rng(7).standard_normal(SLIP.shape)
    fit = _fit_quietly(start, SLIP, mu, params=names)
    assert isinstance(fit, CurveFit)
    assert fit.success, fit.message
    assert fit.status == "successful" and fit.message == ""
    assert fit.param_names == tuple(names)
    assert all(fit.identifiable.values()) and fit.identifiability_issues == ()
    assert fit.at_bound == {n: None for n in names}
    truth = _truth(true, names)
    for n in names:
        if noisy:
            # Within 4 predicted standard errors (seeded, so deterministic).
            assert abs(fit.values[n] - truth[n]) < 4 * fit.standard_errors[n], n
        else:
            assert fit.values[n] == pytest.approx(truth[n], rel=1e-7), n
    if noisy:
        assert fit.rmse == pytest.approx(NOISE, rel=0.3)
        assert np.sqrt(fit.sigma2) == pytest.approx(NOISE, rel=0.3)
    else:
        assert fit.rmse < 1e-9
    # The fitted module carries the values; unfitted fields are untouched.
    assert np.allclose(np.asarray(fit.curve(SLIP)), mu + fit.residuals, atol=1e-12)
    for n in fittable_parameters(true):
        if n not in names:
            assert np.asarray(getattr(fit.curve, n)) == np.asarray(getattr(start, n))
    assert fit.num_samples == SLIP.size and fit.dof == SLIP.size - len(names)
    record = fit.to_dict(start=start)  # plain JSON, NaN/inf as null
    json.loads(json.dumps(record, allow_nan=False))
    assert record["start"] == {n: pytest.approx(float(getattr(start, n))) for n in names}
    assert record["values"] == fit.values and record["identifiable"] == fit.identifiable


def test_default_params_are_all_float_fields_and_name_with_init():
    true = BiParametric(0.7, 0.12)
    mu = np.asarray(true(SLIP))
    fit = fit_curve("bi_parametric", SLIP, mu, init={"mu_max": 0.5, "s_kr": 0.2})
    assert fit.param_names == ("mu_max", "s_kr")
    assert isinstance(fit.curve, BiParametric)
    assert fit.values["mu_max"] == pytest.approx(0.7, rel=1e-8)
    assert fit.values["s_kr"] == pytest.approx(0.12, rel=1e-8)
    assert fittable_parameters(MagicFormula()) == ["B", "C", "D", "E", "shift_h", "shift_v"]


def test_force_load_form_matches_mu_form():
    true = BiParametric(0.7, 0.12)
    rng = np.random.default_rng(3)
    load = rng.uniform(800.0, 1500.0, SLIP.shape)  # N
    mu = np.asarray(true(SLIP)) + NOISE * rng.standard_normal(SLIP.shape)
    start = BiParametric(0.45, 0.17)
    a = fit_curve(start, SLIP, mu)
    b = fit_curve(start, SLIP, force=mu * load, load=load)
    c = fit_curve(start, SLIP, force=mu * 1000.0, load=1000.0)  # scalar load
    for fit in (b, c):
        assert fit.success
        for n in a.values:
            assert fit.values[n] == pytest.approx(a.values[n], rel=1e-8)
            assert fit.standard_errors[n] == pytest.approx(a.standard_errors[n], rel=1e-6)


def test_fits_as_a_dataset_and_a_metric_table():
    # Two fits of the same samples, given as force and load, freeing different parameters,
    # and a member that raised: the dataset and the metric rows the fit_curve kind writes.
    true = BiParametric(0.7, 0.12)
    load = np.linspace(800.0, 1500.0, SLIP.shape[0])  # N
    mu = np.asarray(true(SLIP)) + NOISE * np.random.default_rng(5).standard_normal(SLIP.shape)
    both = fit_curve(BiParametric(0.45, 0.17), SLIP, force=mu * load, load=load)
    one = fit_curve(BiParametric(0.45, 0.12), SLIP, force=mu * load, load=load, params=["mu_max"])
    force = mu * load  # N
    ds = fits_dataset([both, one, None], SLIP, force=force, load=load, params=["s_kr", "mu_max"])
    assert dict(ds.sizes) == {"member": 3, "sample": SLIP.shape[0], "param": 2}
    assert list(ds["param"].values) == ["s_kr", "mu_max"]
    np.testing.assert_allclose(ds["mu"].values, mu, rtol=1e-12)
    assert ds["load"].attrs["units"] == "N" and ds["mu_fit"].attrs["units"] == "1"
    np.testing.assert_allclose(ds["mu_fit"].values[0], np.asarray(both.curve(SLIP)), atol=1e-12)
    np.testing.assert_allclose(ds["residual"].values[1], one.residuals, atol=1e-12)
    assert ds["value"].values[0].tolist() == [both.values["s_kr"], both.values["mu_max"]]
    assert np.isnan(ds["value"].values[1, 0]) and ds["value"].values[1, 1] == one.values["mu_max"]
    assert ds["standard_error"].values[0, 1] == both.standard_errors["mu_max"]
    assert np.isnan(ds["mu_fit"].values[2]).all() and ds["status"].values.tolist() == [0, 0, 1]
    assert "force" not in fits_dataset([both], SLIP, mu)
    with pytest.raises(ValueError, match="give mu, or both force and load"):
        fits_dataset([both], SLIP, force=mu)

    rows, defs = metric_table([None, both, one])
    assert list(rows[0]) == list(METRICS) and set(rows[0].values()) == {None}
    m = rows[1]
    assert m["rmse"] == both.rmse and m["max_abs_error"] == np.max(np.abs(both.residuals))
    assert m["cost"] == both.cost and m["num_steps"] == float(both.num_steps)
    assert (m["peak_slip"], m["peak_mu"]) == pytest.approx((0.12, 0.7), rel=0.05)
    assert m["s_kr"] == both.values["s_kr"] and m["s_kr_se"] == both.standard_errors["s_kr"]
    assert "s_kr" not in rows[2] and rows[2]["mu_max"] == one.values["mu_max"]
    assert list(defs) == [*METRICS, "mu_max", "mu_max_se", "s_kr", "s_kr_se"]
    assert defs["s_kr_se"] == "standard error of s_kr (Gauss-Newton)"
    # the fitted curve as a config section: builds the same curve again
    spec = both.curve_spec()
    json.dumps(spec, allow_nan=False)
    assert spec["model"] == "bi_parametric" and spec["mu_max"] == both.values["mu_max"]
    rebuilt = BiParametric(**{k: v for k, v in spec.items() if k != "model"})
    np.testing.assert_allclose(np.asarray(rebuilt(SLIP)), np.asarray(both.curve(SLIP)))


def test_weights_exclude_outliers():
    true = BiParametric(0.7, 0.12)
    mu = np.asarray(true(SLIP)).copy()
    mu[[5, 20, 33]] += 0.5  # gross outliers
    w = np.ones(SLIP.shape)
    w[[5, 20, 33]] = 0.0
    fit = fit_curve(BiParametric(0.45, 0.17), SLIP, mu, weights=w)
    assert fit.values["mu_max"] == pytest.approx(0.7, rel=1e-8)
    assert fit.values["s_kr"] == pytest.approx(0.12, rel=1e-8)
    assert fit.num_samples == SLIP.size - 3


def test_new_values_and_data_reuse_the_compiled_fit():
    true, start, _ = CASES["bi_parametric"]
    mu = np.asarray(true(SLIP))
    fit_curve(start, SLIP, mu)
    before = dict(TRACE_COUNTS)
    fit = fit_curve(BiParametric(0.9, 0.08), SLIP + 0.01, 1.1 * mu, weights=np.full(48, 2.0))
    assert fit.success
    assert dict(TRACE_COUNTS) == before


@pytest.mark.parametrize("solver", ["gauss_newton", "dogleg"])
def test_other_optimistix_solvers(solver):
    true, start, names = CASES["bi_parametric"]
    fit = fit_curve(start, SLIP, np.asarray(true(SLIP)), solver=solver)
    assert fit.success
    assert fit.values == pytest.approx(_truth(true, names), rel=1e-7)


def test_adam_reduces_the_loss():
    true, start, names = CASES["bi_parametric"]
    mu = np.asarray(true(SLIP))
    fit = fit_curve(start, SLIP, mu, solver="adam", learning_rate=0.05, max_steps=3000)
    assert isinstance(fit, CurveFit)
    assert fit.cost < 1e-6 * fit.initial_cost
    assert fit.values == pytest.approx(_truth(true, names), rel=1e-3)
    # A step budget too small to converge is reported, not raised.
    short = fit_curve(start, SLIP, mu, solver="adam", max_steps=5)
    assert not short.success and short.status == "nonlinear_max_steps_reached"
    assert "max_steps" in short.message
    assert short.cost < short.initial_cost


# --------------------------------------------------------------------------------------
# Bounds
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "bounds, side, value",
    [
        ({"mu_max": (None, 0.6)}, "upper", 0.6),
        ({"mu_max": (0.2, 0.6), "s_kr": (0.01, 0.5)}, "upper", 0.6),
        ({"mu_max": (0.8, None)}, "lower", 0.8),
    ],
)
def test_true_value_outside_bounds_lands_on_the_bound(bounds, side, value):
    true = BiParametric(0.7, 0.12)
    mu = np.asarray(true(SLIP))
    start = BiParametric(0.5 if side == "upper" else 1.0, 0.17)
    with pytest.warns(ParameterAtBoundWarning, match="mu_max"):
        fit = fit_curve(start, SLIP, mu, bounds=bounds)
    assert fit.success, fit.message
    assert fit.values["mu_max"] == value
    assert fit.at_bound == {"mu_max": side, "s_kr": None}
    assert any("mu_max" in note and side in note for note in fit.notes)
    assert "at upper bound" in fit.summary() or "at lower bound" in fit.summary()
    # The free parameter is the best fit given mu_max pinned at the bound.
    pinned = fit_curve(BiParametric(value, 0.17), SLIP, mu, params=["s_kr"])
    assert fit.values["s_kr"] == pytest.approx(pinned.values["s_kr"], rel=1e-7)
    for n, (lo, hi) in fit.bounds.items():
        assert (lo is None or fit.values[n] >= lo) and (hi is None or fit.values[n] <= hi)


def test_interior_bounds_do_not_change_the_fit_or_its_covariance():
    true, start, names = CASES["burckhardt"]
    mu = np.asarray(true(SLIP)) + NOISE * np.random.default_rng(11).standard_normal(SLIP.shape)
    free = fit_curve(start, SLIP, mu)
    bounds = {"c1": (0.1, 3.0), "c2": (1.0, None), "c3": (None, 2.0)}
    bounded = fit_curve(start, SLIP, mu, bounds=bounds)
    assert bounded.at_bound == {n: None for n in names}
    for n in names:
        assert bounded.values[n] == pytest.approx(free.values[n], rel=1e-6)
    # The covariance is computed in the physical parameters, not the transformed ones.
    np.testing.assert_allclose(bounded.covariance, free.covariance, rtol=1e-5)


# --------------------------------------------------------------------------------------
# Uncertainty
# --------------------------------------------------------------------------------------


def test_standard_errors_against_monte_carlo():
    true = BiParametric(0.7, 0.12)
    slip = np.linspace(0.0, 0.6, 30)
    mu0 = np.asarray(true(slip))
    sigma = 0.01
    rng = np.random.default_rng(2024)
    est = []
    for _ in range(200):  # one compiled solve, reused
        fit = fit_curve(
            BiParametric(0.5, 0.17), slip, mu0 + sigma * rng.standard_normal(slip.shape),
            sigma=sigma, warn=False,
        )  # fmt: skip
        assert fit.success, fit.message
        est.append([fit.values["mu_max"], fit.values["s_kr"]])
    est = np.asarray(est)
    predicted = fit_curve(true, slip, mu0, sigma=sigma)
    se = np.array([predicted.standard_errors["mu_max"], predicted.standard_errors["s_kr"]])
    mc = est.std(axis=0, ddof=1)
    np.testing.assert_allclose(mc, se, rtol=0.2)
    rho_mc = np.corrcoef(est.T)[0, 1]
    # Sampling s.e. of a correlation near -0.6 from 200 draws: (1 - rho**2) / sqrt(200) ~ 0.045.
    assert rho_mc == pytest.approx(predicted.correlation_of("mu_max", "s_kr"), abs=0.15)
    # Unbiased to well within the spread.
    assert np.all(np.abs(est.mean(axis=0) - [0.7, 0.12]) < 3 * se / np.sqrt(200) + 1e-4)


def test_covariance_matches_an_independent_computation():
    true, start, names = CASES["magic_formula"]
    rng = np.random.default_rng(5)
    mu = np.asarray(true(SLIP)) + NOISE * rng.standard_normal(SLIP.shape)
    w = rng.uniform(0.5, 2.0, SLIP.shape)
    fit = fit_curve(start, SLIP, mu, params=names, weights=w)
    theta = np.array([fit.values[n] for n in names])

    def model(th):
        return np.asarray(MagicFormula(*th)(SLIP))

    # Central finite differences of the unweighted model.
    jac = np.empty((SLIP.size, 4))
    for i in range(4):
        h = 1e-6 * abs(theta[i])
        e = np.zeros(4)
        e[i] = h
        jac[:, i] = (model(theta + e) - model(theta - e)) / (2 * h)
    r = model(theta) - mu
    fisher = jac.T @ (w[:, None] * jac)
    sigma2 = np.sum(w * r**2) / (SLIP.size - 4)
    cov = sigma2 * np.linalg.inv(fisher)
    np.testing.assert_allclose(fit.fisher_information, fisher, rtol=1e-6)
    assert fit.sigma2 == pytest.approx(sigma2, rel=1e-10)
    np.testing.assert_allclose(fit.covariance, cov, rtol=1e-5)
    se = np.sqrt(np.diag(cov))
    assert [fit.standard_errors[n] for n in names] == pytest.approx(se, rel=1e-5)
    np.testing.assert_allclose(fit.correlation, cov / np.outer(se, se), atol=1e-6)
    d = np.diag(np.abs(theta))
    assert fit.condition_number == pytest.approx(np.linalg.cond(d @ fisher @ d), rel=1e-5)


def test_given_sigma_sets_sigma2():
    true, start, _ = CASES["bi_parametric"]
    mu = np.asarray(true(SLIP))
    fit = fit_curve(start, SLIP, mu, sigma=0.02)
    assert fit.sigma2 == pytest.approx(4e-4)
    per_sample = fit_curve(start, SLIP, mu, sigma=np.full(SLIP.shape, 0.02))
    assert per_sample.sigma2 == 1.0
    np.testing.assert_allclose(per_sample.covariance, fit.covariance, rtol=1e-8)


# --------------------------------------------------------------------------------------
# Identifiability
# --------------------------------------------------------------------------------------


def test_full_slip_ratio_not_identifiable_below_the_peak():
    slip = np.linspace(0.0, 0.1, 30)  # all below lambda_peak = 0.15
    true = PiecewiseLinear(0.8, 0.15, 0.66)
    mu = np.asarray(true(slip)) + 0.003 * np.random.default_rng(1).standard_normal(30)
    start = PiecewiseLinear(0.6, 0.15, 0.4)
    with pytest.warns(IdentifiabilityWarning, match="full_slip_ratio") as record:
        fit = fit_curve(start, slip, mu, params=["mu_peak", "full_slip_ratio"])
    message = str(record[0].message)
    assert "ill-conditioned" in message and "parameter(s) full_slip_ratio not" in message
    assert fit.identifiable == {"mu_peak": True, "full_slip_ratio": False}
    assert fit.condition_number > 1e8
    assert fit.standard_errors["full_slip_ratio"] == np.inf
    assert np.isfinite(fit.standard_errors["mu_peak"])
    assert fit.identifiability_issues and "NOT IDENTIFIABLE" in fit.summary()
    # The same parameters are identifiable from samples across the whole range.
    good = _fit_quietly(start, SLIP, np.asarray(true(SLIP)), params=["mu_peak", "full_slip_ratio"])
    assert all(good.identifiable.values())
    assert good.values["full_slip_ratio"] == pytest.approx(0.66, rel=1e-8)


def test_magic_formula_B_and_C_not_identifiable_from_tiny_slips():
    slip = np.linspace(-0.01, 0.01, 30)  # the linear range: only B*C*D is determined
    true = MagicFormula(B=10.0, C=1.65, D=1.0, E=0.5)
    mu = np.asarray(true(slip)) + 1e-3 * np.random.default_rng(4).standard_normal(30)
    with pytest.warns(IdentifiabilityWarning, match=r"\bB\b.*\bC\b"):
        fit = fit_curve(MagicFormula(B=13.0, C=1.2, D=1.0, E=0.5), slip, mu, params=["B", "C"])
    assert fit.identifiable == {"B": False, "C": False}
    assert abs(fit.correlation_of("B", "C")) > 0.999
    assert any("correlated" in s for s in fit.identifiability_issues)
    # warn=False records the finding without warning.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        quiet = fit_curve(MagicFormula(B=13.0, C=1.2), slip, mu, params=["B", "C"], warn=False)
    assert quiet.identifiability_issues == fit.identifiability_issues


# --------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------

MU = np.asarray(BiParametric(0.7, 0.12)(SLIP))
START = BiParametric(0.5, 0.17)


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        (
            dict(params=["mu_max", "mu_peak"]),
            ValueError,
            "unknown parameter 'mu_peak'.*mu_max, s_kr",
        ),
        (dict(params=["s_kr", "s_kr"]), ValueError, "more than once: s_kr"),
        (dict(mu=MU[:-1]), ValueError, r"mu must be of the shape of slip \(48,\)"),
        (
            dict(mu=np.where(np.arange(48) == 7, np.nan, MU)),
            ValueError,
            r"mu .*non-finite.*index 7",
        ),
        (dict(slip=np.where(np.arange(48) == 3, np.inf, SLIP)), ValueError, r"slip .*index 3"),
        (
            dict(mu=None, force=MU * 900.0, load=np.where(np.arange(48) == 9, 0.0, 900.0)),
            ValueError,
            r"load must be > 0; load\[9\] = 0.0",
        ),
        (dict(mu=None, force=MU * 900.0, load=-1.0), ValueError, "load must be > 0"),
        (dict(mu=None, force=MU), ValueError, "both force and load"),
        (dict(force=MU, load=1.0), ValueError, "either mu or"),
        (dict(mu=None, force=MU[:5], load=1.0), ValueError, "force must be of the shape"),
        (dict(weights=np.ones(5)), ValueError, "weights must be of the shape"),
        (dict(weights=-np.ones(48)), ValueError, r"weights must be >= 0; weights\[0\]"),
        (dict(bounds={"mu_max": (1.0, 0.5)}), ValueError, r"bounds\['mu_max'\]: need lo < hi"),
        (dict(bounds={"mu_max": (0.5, 0.5)}), ValueError, "need lo < hi"),
        (dict(bounds={"mu_max": (0.6, 1.0)}), ValueError, "start value mu_max=0.5 is outside"),
        (dict(bounds={"s_kr": (None, 0.1)}), ValueError, "start value s_kr=0.17 is outside"),
        (dict(bounds={"mu_max": (0.5, None)}), ValueError, "strictly inside"),
        (dict(params=["s_kr"], bounds={"mu_max": (0, 1)}), ValueError, "not fitted"),
        (dict(bounds={"mu_max": (np.nan, 1)}), ValueError, "lower bound is NaN"),
        (dict(solver="newton_raphson"), ValueError, "unknown solver 'newton_raphson'.*dogleg"),
        (dict(sigma=-1.0), ValueError, "sigma must be > 0"),
        (dict(sigma=np.ones(48), weights=np.ones(48)), ValueError, "not both"),
        (dict(slip=SLIP[:1], mu=MU[:1]), ValueError, "1 samples .* cannot determine 2"),
        (dict(max_steps=0), ValueError, "max_steps"),
    ],
)
def test_errors(kwargs, error, match):
    args = dict(slip=SLIP, mu=MU)
    args.update(kwargs)
    slip = args.pop("slip")
    with pytest.raises(error, match=match):
        fit_curve(START, slip, **args)


def test_curve_errors():
    with pytest.raises(KeyError, match=re.escape("unknown traction curve 'linear'; allowed: ")):
        fit_curve("linear", SLIP, MU)
    with pytest.raises(TypeError, match="traction curve module or a registered name"):
        fit_curve(object(), SLIP, MU)
    with pytest.raises(ValueError, match="init: unknown parameter 'B'"):
        fit_curve(START, SLIP, MU, init={"B": 1.0})
    with pytest.raises(ValueError, match="only scalar parameters"):
        fit_curve(BiParametric(np.array([0.5, 0.6]), 0.17), SLIP, MU)
