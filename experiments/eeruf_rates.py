"""EERUF's claims, measured: erroneous-reading and missed-obstacle rates against firing rate.

Borenstein & Koren report that EERUF fires 5 to 10 times faster than conventional schedules
with one to two orders of magnitude fewer erroneous readings. This script runs the
Monte-Carlo of :func:`jaxslip.sensing.sonar.rate_sweep` (random rooms with poles of 8 mm to 0.1 m and
another robot; crosstalk, Poisson noise, a periodic foreign robot; both schedules on the
same scenes and noise) for several seeds and writes

* ``experiments/results/sonar/eeruf_rates.json``: every rate with its standard error, per seed
  and pooled;
* ``experiments/results/sonar/eeruf_rates.md``: the table;
* ``experiments/results/sonar/eeruf_rates.png``: the rates against the firing rate.

    python experiments/eeruf_rates.py [--trials 64] [--periods 40] [--seeds 3] [--quick]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

from jaxslip.sensing import sonar  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "sonar"
T_P = [1.0, 0.5, 0.3, 0.2, 0.15, 0.1, 0.07, 0.05, 0.035]
"""Periods, s: from the crosstalk-free conventional period (0.99 s with the defaults) down
to just above T_wind + EERUF's largest alternation (34 ms)."""


def summarise(sweep: sonar.RateSweep) -> dict:
    out = {"T_p_s": sweep.T_p.tolist(), "firing_rate_hz": (1.0 / sweep.T_p).tolist()}
    for name in ("conventional", "eeruf"):
        d = {}
        for key, num, den in (
            ("error_rate", "errors", "firings"),
            ("raw_error_rate", "errors_raw", "firings"),
            ("missed_rate", "missed", "obstacle_firings"),
            ("accepted_rate", "accepted", "firings"),
            ("crosstalk_rate", "crosstalk", "firings"),
            ("poisson_rate", "poisson", "firings"),
            ("foreign_rate", "foreign", "firings"),
        ):
            p, se = sweep.rate(name, num, den)
            d[key], d[key + "_se"] = p.tolist(), se.tolist()
        out[name] = d
    return out


def speedups(res: dict) -> dict:
    """Speed-up at equal error: the highest EERUF firing rate whose error rate is at most the
    conventional schedule's at its crosstalk-free (slowest) period, over that period's rate;
    and the error ratio conventional / EERUF at each rate."""
    f = np.asarray(res["firing_rate_hz"])
    ec = np.asarray(res["conventional"]["error_rate"])
    ee = np.asarray(res["eeruf"]["error_rate"])
    ok = ee <= ec[0]
    best = float(f[ok].max() / f[0]) if ok.any() else None
    # Conventional: highest rate with error at most 1.5 x its slowest-rate error.
    conv_ok = ec <= 1.5 * ec[0]
    return {
        "eeruf_rate_at_conventional_safe_error_over_safe_rate": best,
        "eeruf_limited_by_tested_range": bool(ok[-1]),
        "conventional_max_rate_within_1.5x_of_safe_error_hz": float(f[conv_ok].max()),
        "error_ratio_conventional_over_eeruf": (ec / np.maximum(ee, 1e-12)).tolist(),
    }


def plot(res: dict, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    f = np.asarray(res["firing_rate_hz"])
    fig = Figure(figsize=(11, 4.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(1, 2)
    for name, c in (("conventional", "C3"), ("eeruf", "C0")):
        d = res[name]
        ax1.errorbar(f, d["error_rate"], yerr=d["error_rate_se"], color=c, marker="o",
                     capsize=3, label=f"{name}: accepted erroneous readings")  # fmt: skip
        ax2.errorbar(f, d["missed_rate"], yerr=d["missed_rate_se"], color=c, marker="s",
                     capsize=3, label=name)  # fmt: skip
    d = res["eeruf"]
    ax1.plot(f, d["raw_error_rate"], color="C0", ls=":", label="eeruf: before the T_delta test")
    ax1.set(xscale="log", yscale="log", xlabel="firing rate per sensor 1/T_p [Hz]",
            ylabel="erroneous readings per firing", title="(a) erroneous readings (T_err)")  # fmt: skip
    ax1.legend(fontsize=8)
    ax1.grid(True, which="both", alpha=0.3)
    ax2.set(xscale="log", xlabel="firing rate per sensor 1/T_p [Hz]",
            ylabel="fraction of obstacle firings without a correct reading",
            title="(b) true obstacles missed")  # fmt: skip
    ax2.legend(fontsize=8)
    ax2.grid(True, which="both", alpha=0.3)
    fig.suptitle("EERUF vs conventional firing, 24-sensor ring (Monte-Carlo, 1 SE bars)")
    fig.savefig(path, dpi=120)


def table(res: dict) -> str:
    lines = [
        "| T_p [s] | rate [Hz] | conv. errors | EERUF errors | ratio | conv. missed | EERUF missed |",
        "|---|---|---|---|---|---|---|",
    ]
    c, e = res["conventional"], res["eeruf"]
    ratio = res["speedups"]["error_ratio_conventional_over_eeruf"]
    for i, tp in enumerate(res["T_p_s"]):
        lines.append(
            f"| {tp:g} | {1 / tp:.3g} | {c['error_rate'][i]:.4f} +- {c['error_rate_se'][i]:.4f} "
            f"| {e['error_rate'][i]:.4f} +- {e['error_rate_se'][i]:.4f} | {ratio[i]:.1f} "
            f"| {c['missed_rate'][i]:.3f} +- {c['missed_rate_se'][i]:.3f} "
            f"| {e['missed_rate'][i]:.3f} +- {e['missed_rate_se'][i]:.3f} |"
        )
    return "\n".join(lines)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=64)
    ap.add_argument("--periods", type=int, default=40)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="16 trials, 2 seeds (a smoke run)")
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args(argv)
    if a.quick:
        a.trials, a.seeds = 16, 2
    a.out.mkdir(parents=True, exist_ok=True)
    ring, noise = sonar.SonarRing(), sonar.NoiseModel()
    t0 = time.perf_counter()
    sweeps = [
        sonar.rate_sweep(jax.random.key(seed), ring, noise, T_P, a.trials, a.periods)
        for seed in range(a.seeds)
    ]
    res = summarise(sonar.pool_rate_sweeps(sweeps))
    res["per_seed"] = [summarise(s) for s in sweeps]
    res["speedups"] = speedups(res)
    res["setup"] = {
        "trials_per_seed": a.trials,
        "periods": a.periods,
        "seeds": a.seeds,
        "T_wind_s": float(ring.T_wind),
        "conventional_crosstalk_free_T_p_s": float(sonar.conventional_period(ring)),
        "noise": {
            k: float(getattr(noise, k))
            for k in (
                "noise_rate",
                "foreign_period",
                "foreign_exposure",
                "jitter",
                "error_tolerance",
            )
        },  # fmt: skip
        "wall_time_s": time.perf_counter() - t0,
    }
    (a.out / "eeruf_rates.json").write_text(json.dumps(res, indent=1))
    (a.out / "eeruf_rates.md").write_text(table(res) + "\n")
    plot(res, a.out / "eeruf_rates.png")
    print(table(res))
    print(json.dumps(res["speedups"], indent=1))
    return res


if __name__ == "__main__":
    main()
