"""The verdict of a diagnosis and its identifiability notes, in words."""

from __future__ import annotations

from typing import Any

from jaxslip.identification.diagnosis._candidates import candidate_label
from jaxslip.identification.diagnosis._results import CandidateFit, _fmt
from jaxslip.identification.diagnosis._statistics import (
    BIC_EVIDENCE,
    NOISE_FLOOR_Z,
    WHITENESS_ALPHA,
)


def _relevant(alike, rounds):
    """Alike pairs that matter: among the best few candidates of some round."""
    top = set()
    for s in rounds:
        top |= {c.effect for c in s.candidates[:3] if c.delta_bic < -BIC_EVIDENCE}
    seen, out = set(), []
    for a, b, rho in alike:
        if (a in top or b in top) and (a, b) not in seen:
            seen.add((a, b))
            out.append((a, b, rho))
    return out


def _suggest(alike: list[tuple[str, str, float]], effects) -> list[str]:
    by = {}
    for e in effects:
        by[candidate_label(e)] = getattr(type(e), "excitation", "")
    out = []
    for a, b, rho in alike:
        ea, eb = by.get(a, ""), by.get(b, "")
        out.append(
            f"{a} and {b} look alike in these runs (sensitivity correlation {rho:+.3f}): "
            f"{a} is excited by {ea or 'its own conditions'}; {b} by {eb or 'its own'}; a run "
            "that excites one and not the other tells them apart"
        )
    return out


def _finding(n: dict[str, Any]) -> str:
    vals = n["parameters"]
    txt = ", ".join(
        f"{p}={_fmt(v['value'] if isinstance(v, dict) else v)}" for p, v in vals.items()
    )
    return f"{n['label']} ({txt})"


def _correlated_at_floor(c: CandidateFit) -> bool:
    """The residuals' size is the noise's (chi-square test passed) but they are correlated
    (the whiteness test failed): quantised or coloured measurement noise, or an effect too
    small for the runs to name. Nothing is left to explain in size, so the fit is not
    ``partial``; the verdict says so."""
    return c.noise_floor_z < NOISE_FLOOR_Z and c.whiteness_p < WHITENESS_ALPHA


def _correlation_note(c: CandidateFit) -> str:
    if not _correlated_at_floor(c):
        return ""
    return (
        f"; the residuals have the noise's size (z = {c.noise_floor_z:.1f}) but are correlated "
        f"(Ljung-Box p = {c.whiteness_p:.2g}): quantised or coloured measurement noise, or an "
        "effect too small for these runs to name"
    )


def _verdict(status, named, unnamed, final, baseline, n_rounds, local=()) -> str:
    text = _verdict_text(status, named, unnamed, final, baseline, n_rounds, local)
    if status in ("no_missing_effect", "explained", "ambiguous"):
        text += _correlation_note(final)
    return text


def _verdict_text(status, named, unnamed, final, baseline, n_rounds, local=()) -> str:
    if status == "local_effect":
        parts = "; ".join(lc.formula for lc in local)
        before = max(lc.gap_before for lc in local)
        after = max(lc.gap_after for lc in local)
        return (
            "local effect: no effect of the library explains the runs; the ground's adhesion "
            f"changes in a time window: {parts} (training gap {before:.3g} -> {after:.3g}, at "
            "the noise floor); not named"
        )
    ids = ", ".join(n["label"] for n in named)
    gaps = f"held-out gap {baseline.gap_rms:.3g} -> {final.gap_rms:.3g}"
    if status == "stopped":
        found = f"so far {ids} ({gaps})" if ids else "no effect so far"
        return (
            f"stopped: the time budget ran out after {n_rounds} round(s); {found}; the "
            f"residuals are {'at' if final.at_noise_floor else 'above'} the noise floor"
        )
    if status == "partial":
        return (
            f"partial: {ids} {'explains' if len(named) == 1 else 'explain'} part of the "
            f"misfit ({gaps}), but the residuals are "
            f"still above the noise floor (z = {final.noise_floor_z:.1f}); not named, "
            "something else is missing (see the residual windows)"
        )
    if status == "no_missing_effect":
        if _correlated_at_floor(final):
            return "no missing effect found: no candidate explains the residuals"
        return "the baseline is at the noise floor: no missing effect found"
    if status == "explained":
        return f"missing effect(s): {ids}; the residuals are at the noise floor"
    if status == "ambiguous":
        parts = []
        for n in named:
            if not n["alternatives"]:
                parts.append(n["label"])
                continue
            options = [_finding(n)] + [_finding(a) for a in n["alternatives"]]
            worst = max(a["prediction_chi2"] for a in n["alternatives"])
            tell = "; ".join(f"{a['label']}: {a['excitation']}" for a in n["alternatives"])
            parts.append(
                f"one of {' or '.join(options)} (equivalent on these runs: their predictions "
                f"differ by chi2 {worst:.2g} in noise units; what separates them: "
                f"{n['label']}: {n['excitation']}; {tell})"
            )
        return (
            f"ambiguous: missing effect(s) {'; '.join(parts)}; the residuals are at the noise floor"
        )
    if status == "unnamed_effect":
        pre = f"named: {ids}; " if ids else ""
        return (
            f"{pre}no library effect explains the rest: an unnamed effect "
            f"{unnamed['formula']} brings the residuals to the noise floor"
        )
    pre = f"named: {ids}; " if ids else ""
    if final.at_noise_floor:
        return (
            f"{pre}the training residuals are at the noise floor, but the held-out run "
            "fits worse than with the baseline: a wrong or overfitted effect"
        )
    tried = "; sparse regression did not explain them either" if unnamed else ""
    return (
        f"{pre}the residuals are still above the noise floor (z = "
        f"{final.noise_floor_z:.1f}) and no candidate explains them{tried}"
    )
