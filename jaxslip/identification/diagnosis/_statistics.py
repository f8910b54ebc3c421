"""The diagnosis' criteria: BIC evidence, the chi-square test of the noise floor, the
Ljung-Box whiteness test. Imports no other part of the diagnosis."""

from __future__ import annotations

import math

import numpy as np

from jaxslip.identification.dynamics import DynamicsFit

BIC_EVIDENCE = 10.0
"""BIC drop that counts as strong evidence for a candidate (Kass & Raftery)."""


NOISE_FLOOR_Z = 3.0
"""Chi-square z-score below which residuals are at the noise floor."""


def _floor_z(chi2: float, dof: int) -> float:
    """The chi-square test's z-score ``(chi2 - dof) / sqrt(2 dof)`` (below
    :data:`NOISE_FLOOR_Z`: at the noise floor)."""
    dof = max(dof, 1)
    return (chi2 - dof) / math.sqrt(2.0 * dof)


WHITENESS_LAGS = 10
"""Lags of the Ljung-Box whiteness test."""


WHITENESS_ALPHA = 1e-3
"""Family-wise level of the whiteness test (Bonferroni over channels and runs)."""


ALIKE = 0.95
"""|Correlation| of two candidates' sensitivities above which the runs cannot tell them
apart."""


def _ljung_box_p(res: np.ndarray, lags: int = WHITENESS_LAGS) -> float:
    """Smallest Bonferroni-corrected Ljung-Box p-value over the series ``res[r, :, c]``:
    ``Q = n (n + 2) sum_k rho_k^2 / (n - k)`` over the first ``lags`` autocorrelations,
    against the chi-square tail with ``lags`` degrees of freedom (``scipy.stats.chi2``)."""
    from scipy.stats import chi2

    ps = []
    k = np.arange(1, lags + 1)
    for r in range(res.shape[0]):
        for c in range(res.shape[2]):
            x = res[r, :, c]
            x = x[np.isfinite(x)]
            n = x.shape[0]
            if n <= lags + 2:
                continue
            x = x - x.mean()
            den = float(np.sum(x**2))
            if den == 0:
                continue
            rho = np.array([np.sum(x[j:] * x[:-j]) for j in k]) / den
            q = n * (n + 2) * np.sum(rho**2 / (n - k))
            ps.append(float(chi2.sf(q, lags)))
    if not ps:
        return float("nan")
    return float(min(1.0, min(ps) * len(ps)))


def _bic(f: DynamicsFit) -> float:
    """Bayesian information criterion of a fit: chi-square + (fitted elements) ln(samples)."""
    return 2.0 * f.cost + len(f.element_names) * math.log(f.num_samples)
