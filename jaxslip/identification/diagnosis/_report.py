"""The diagnosis in words: the Markdown report of a :class:`Diagnosis` (:func:`report`)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from jaxslip.identification.diagnosis._results import Diagnosis, MeasuredRun
from jaxslip.identification.diagnosis._statistics import NOISE_FLOOR_Z, WHITENESS_ALPHA


def report(d: Diagnosis, runs: Sequence[MeasuredRun], *, name: str) -> str:
    """The diagnosis in words, as Markdown (the CLI's ``report.md``).

    Arguments:
        d: the diagnosis (:func:`diagnose`).
        runs: the runs it was given (their names, roles and sample counts are listed).
        name: the title (``# Diagnosis: NAME``).

    Returns:
        The verdict, the gaps per channel before and after (1 = noise floor), the final
        model's noise-floor tests, the named effects with their fitted values and
        alternatives, the refused effects, an unnamed effect or local change, the windows
        where the baseline disagrees (s) with their conditions, each round's table, the
        identifiability notes and the smallest detectable strengths; newline-terminated.
    """
    held = "held-out" if d.heldout else "training (no held-out run)"
    lines = [
        f"# Diagnosis: {name}",
        "",
        f"**Verdict:** {d.verdict}.",
        "",
        "Runs: " + ", ".join(f"{r.name} ({r.role}, {np.size(r.ts)} samples)" for r in runs),
        "",
        f"## Gap ({held} RMS of (model - data) / sigma; 1 = noise floor)",
        "",
        "| channel | before | after |",
        "|---|---|---|",
        *[
            f"| {c} | {d.gap_before[c]:.3f} | {d.gap_after.get(c, float('nan')):.3f} |"
            for c in d.gap_before
        ],
        "",
        f"Final model: chi-square z = {d.final.noise_floor_z:.2f} (< {NOISE_FLOOR_Z:g} at the "
        f"noise floor), whiteness p = {d.final.whiteness_p:.3g} (Ljung-Box, Bonferroni; > "
        f"{WHITENESS_ALPHA:g} white).",
        "",
        "## Named effects added",
        "",
    ]
    if d.named_effects:
        for n in d.named_effects:
            pars = ", ".join(
                f"{p} = {v['value']:.5g} +- {v['standard_error']:.2g}"
                for p, v in n["parameters"].items()
            )
            lines.append(f"- **{n['label']}** ({n['description']}): {pars}")
            for a in n.get("alternatives", []):
                apars = ", ".join(f"{p} = {v:.5g}" for p, v in a["parameters"].items())
                lines.append(
                    f"  - *or* **{a['label']}** ({a['description']}): {apars}; the two "
                    f"predict these runs alike (chi2 {a['prediction_chi2']:.2g} in noise "
                    f"units); to tell them apart: {a['excitation']}"
                )
    else:
        lines.append("- none")
    if d.vetoed:
        lines += ["", "## Effects refused (refitted, then not added)", ""]
        for v in d.vetoed:
            lines.append(
                f"- round {v['round']}: **{v['effect']}**: {v.get('reason', 'vetoed')} "
                f"(held-out gap {v['current_gap']:.3g} -> {v['gap']:.3g})"
            )
    if d.unnamed is not None:
        lines += ["", "## Unnamed effect (sparse regression of the residual dynamics)", ""]
        lines.append(f"- terms: `{d.unnamed['formula']}`; accepted: {d.unnamed['accepted']}")
    if d.local_changes:
        lines += ["", "## Local change (a time window of a run; no library effect)", ""]
        for lc in d.local_changes:
            lines.append(
                f"- `{lc.formula}`: training gap {lc.gap_before:.3g} -> {lc.gap_after:.3g} "
                f"({'at' if lc.at_noise_floor else 'above'} the noise floor)"
            )
    lines += ["", "## Where the baseline disagrees", ""]
    wb = d.windows_before
    lines.append(
        f"Windows where the moving mean square of the normalised residuals exceeds "
        f"{wb['threshold']:.3f}:"
    )
    lines.append("")
    lines.append("| run | from (s) | to (s) | peak excess | channel | speed | slip | torque |")
    lines.append("|---|---|---|---|---|---|---|---|")
    for w in wb["windows"][:10]:
        c = w["conditions"]
        lines.append(
            f"| {w['run']} | {w['t_start']:.2f} | {w['t_end']:.2f} | {w['excess']:.3g} "
            f"| {w['channel']} | {c['speed']:.3g} | {c['slip']:.3g} | {c['torque']:.3g} |"
        )
    lines.append("")
    lines.append(
        "Rank correlation of the residual energy with the conditions: "
        + ", ".join(f"{k} {v:+.2f}" for k, v in wb["correlations"].items())
    )
    for k, s in enumerate(d.rounds, 1):
        lines += ["", f"## Round {k}: {s.verdict}", "", s.table()]
    lines += ["", "## Identifiability and excitation", ""]
    if d.suggestions:
        lines += [f"- {s}" for s in d.suggestions]
    else:
        lines.append("- no two leading candidates explain the runs equally well.")
    # (no round: a diagnosis stopped by its time budget right after the calibration)
    weak = [c for c in d.rounds[0].candidates if c.detectable] if d.rounds else []
    if weak:
        lines += [
            "",
            "Smallest strength each candidate would show in these runs (3 standard "
            "errors at its fit):",
            "",
        ]
        for c in weak:
            lines.append(
                f"- {c.effect}: "
                + ", ".join(f"{p.split('.')[-1]} {v:.3g}" for p, v in c.detectable.items())
            )
    lines += ["", f"Wall time: {d.timings['total']:.1f} s."]
    return "\n".join(lines) + "\n"
