"""Screening candidate effects against a run with a hidden effect
(jaxslip.identification.diagnosis)."""

import dataclasses
import types

import numpy as np
import pytest

import jaxslip as js
from jaxslip.identification.diagnosis import candidate_effects, screen_effects
from jaxslip.simulation.synthetic import synthetic_run
from jaxslip.vehicles import effects as fx

TORQUE = js.Trapezoid(peak=9.0, t_start=0.1, t_rise=1.0, t_hold=0.2, t_fall=0.5)
TS = np.linspace(0.0, 2.5, 126)
TRUE_CURVE = js.SmoothPiecewiseLinear(mu_peak=0.8, lambda_peak=0.15)
PARAMS = ["curve.mu_peak", "curve.lambda_peak"]


def measured(effects, seed=0):
    truth = js.AugmentedWheel(js.SingleWheel(curve=TRUE_CURVE, torque=TORQUE), tuple(effects))
    return synthetic_run(truth, TS, ["v", "thetadot"], seed=seed)


def start():
    # The baseline starts away from the truth; its traction parameters are refitted.
    return js.SingleWheel(
        curve=js.SmoothPiecewiseLinear(mu_peak=1.0, lambda_peak=0.2), torque=TORQUE
    )


def pick(model, *ids):
    return [c for c in candidate_effects(model, ["v", "thetadot"]) if fx.effect_id(c) in ids]


def test_candidates_start_neutral_with_the_models_mass():
    cands = candidate_effects(start(), ["v", "thetadot"])
    ids = [fx.effect_id(c) for c in cands]
    assert ids.count("sensor_bias") == 2 and "load_transfer" in ids
    rr = next(c for c in cands if fx.effect_id(c) == "rolling_resistance")
    assert float(rr.c_rr) == 0.0
    lt = next(c for c in cands if fx.effect_id(c) == "load_transfer")
    assert float(lt.mass) == 2.0 and float(lt.k) == 0.0
    robot_ids = [fx.effect_id(c) for c in candidate_effects(js.OmniRobot(), ["V1"])]
    assert "load_transfer" not in robot_ids


def test_hidden_rolling_resistance_is_named_and_the_gap_closes():
    run = measured([fx.RollingResistance(c_rr=0.03)])
    s = screen_effects(
        start(),
        run.ts,
        run.data,
        sigma=run.sigma,
        params=PARAMS,
        candidates=pick(start(), "rolling_resistance", "quadratic_drag"),
    )
    print(s.table())
    assert not s.baseline.at_noise_floor
    assert s.best is not None and s.best.effect == "rolling_resistance"
    assert s.best.at_noise_floor
    (c_rr,) = [v for p, v in s.best.values.items() if p.endswith(".c_rr")]
    assert c_rr == pytest.approx(0.03, rel=0.05)
    assert "rolling_resistance" in s.verdict


@pytest.mark.slow
@pytest.mark.parametrize(
    "hidden, name",
    [
        (fx.SensorBias(bias=0.05, channel="v"), "sensor_bias:v"),
        (fx.ActuatorLag(T=0.15), "actuator_lag"),
        (fx.QuadraticDrag(c_d=0.3), "quadratic_drag"),
    ],
)
def test_other_hidden_effects(hidden, name):
    run = measured([hidden])
    cands = pick(start(), "rolling_resistance", "quadratic_drag", "actuator_lag", "sensor_bias")
    s = screen_effects(start(), run.ts, run.data, sigma=run.sigma, params=PARAMS, candidates=cands)
    print(s.table())
    assert s.best is not None and s.best.effect == name and s.best.at_noise_floor


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_no_hidden_effect_no_false_positive(seed):
    run = measured([], seed=seed)
    cands = pick(start(), "rolling_resistance", "quadratic_drag", "actuator_lag", "sensor_bias")
    s = screen_effects(start(), run.ts, run.data, sigma=run.sigma, params=PARAMS, candidates=cands)
    assert s.baseline.at_noise_floor and s.best is None, s.table()


def test_errors():
    run = measured([])
    with pytest.raises(TypeError, match="SingleWheel or an OmniRobot"):
        screen_effects(js.IdealRollingWheel(), run.ts, run.data, sigma=run.sigma, params=PARAMS)
    with pytest.raises(ValueError, match="sigma"):
        screen_effects(start(), run.ts, run.data, sigma=None, params=PARAMS)


# --------------------------------------------------------------------------------------
# The workflow: several runs, greedy addition, held-out gap, windows, whiteness

from jaxslip.identification import diagnosis as dg  # noqa: E402
from jaxslip.identification.diagnosis import (  # noqa: E402
    _candidates,
    _decisions,
    _fits,
    _screening,
    _sparse,
    _statistics,
    _superset,
    _verdict,
)

pytestmark = pytest.mark.usefixtures("release_compiled_programs")


def test_residual_windows_find_a_planted_window_and_its_condition():
    rng = np.random.default_rng(0)
    ts = np.linspace(0.0, 10.0, 501)
    speed = np.where((ts > 4) & (ts < 6), 3.0, 0.5) + 0.01 * rng.standard_normal(ts.shape)
    res = rng.standard_normal((1, 501, 2))
    res[0, (ts > 4) & (ts < 6), 0] += 4.0  # the model misses something at high speed
    w = dg.residual_windows([ts], res, ["v", "w"], [{"speed": speed, "torque": 0 * ts + 1}],
                            ["run"])  # fmt: skip
    top = w["windows"][0]
    assert top["t_start"] == pytest.approx(4.0, abs=0.3) and top["t_end"] == pytest.approx(
        6.0, abs=0.3
    )
    assert top["channel"] == "v" and top["conditions"]["speed"] > 2.5
    assert list(w["correlations"])[0] == "speed" and w["correlations"]["speed"] > 0.3
    quiet = dg.residual_windows([ts], rng.standard_normal((1, 501, 2)), ["v", "w"],
                                [{"speed": speed}], ["run"])  # fmt: skip
    assert all(x["excess"] < 2.0 for x in quiet["windows"])


def test_whiteness_test_tells_white_from_correlated():
    rng = np.random.default_rng(1)
    white = rng.standard_normal((2, 400, 3))
    assert _statistics._ljung_box_p(white) > 1e-3
    ar = np.zeros((1, 400, 1))
    e = rng.standard_normal(400)
    for i in range(1, 400):
        ar[0, i, 0] = 0.6 * ar[0, i - 1, 0] + e[i]
    assert _statistics._ljung_box_p(ar) < 1e-6


def test_whiteness_p_value_is_the_exact_chi_square_tail():
    """Ljung-Box's Q by a loop written here, its p from SciPy's chi-square tail: in the far
    tail the Wilson-Hilferty approximation was 28 % off (2.16e-5 for 1.69e-5)."""
    from scipy.stats import chi2

    rng = np.random.default_rng(4)
    x = rng.standard_normal(600)
    x[1:] += 0.3 * x[:-1]  # mildly correlated: p far in the tail
    lags, n = dg.WHITENESS_LAGS, 600
    xc = x - x.mean()
    q = 0.0
    for k in range(1, lags + 1):
        q += (sum(xc[i] * xc[i - k] for i in range(k, n)) / sum(xc * xc)) ** 2 / (n - k)
    q *= n * (n + 2)
    p = _statistics._ljung_box_p(x[None, :, None])
    assert p == pytest.approx(chi2.sf(q, lags), rel=1e-9) and p < 1e-3
    # Bonferroni over series: two copies, twice the p.
    assert _statistics._ljung_box_p(np.stack([x, x])[:, :, None]) == pytest.approx(2 * p, rel=1e-9)


def test_condition_correlations_rank_ties_at_their_average():
    """A condition with few values (a direction, +-1): Spearman's rho of average ranks,
    computed here by hand, not the order in which tied samples happen to lie."""
    ts = np.arange(8) * 0.1
    direction = np.array([1.0, 1.0, -1.0, -1.0, 1.0, -1.0, 1.0, 1.0])
    res = np.array([0.2, 0.4, 1.6, 1.0, 0.3, 2.0, 0.5, 0.1])[None, :, None]
    w = dg.residual_windows([ts], res, ["v"], [{"direction": direction}], ["run"])

    def avg_ranks(a):
        return np.array([np.sum(a < v) + (np.sum(a == v) - 1) / 2 for v in a])

    energy = np.asarray(w["moving"][0])  # the moving mean square that is correlated
    want = np.corrcoef(avg_ranks(energy), avg_ranks(direction))[0, 1]
    assert w["correlations"]["direction"] == pytest.approx(want, abs=1e-12)


def _runs(effects, seed=0, n=2):
    """Spin (train) and a 2 s cruise (held out) of the wheel with ``effects`` hidden."""
    out = []
    progs = [("spin", TORQUE, 2.5), ("cruise", js.Trapezoid(peak=1.5, t_start=0.1, t_rise=0.5,
             t_hold=1.5, t_fall=0.2), 2.0)][:n]  # fmt: skip
    for k, (name, tq, dur) in enumerate(progs):
        ts = np.linspace(0.0, dur, int(dur * 40) + 1)
        sig = js.Sampled(times=ts, values=np.asarray(tq(ts)), method="linear")
        truth = js.AugmentedWheel(js.SingleWheel(curve=TRUE_CURVE, torque=sig), tuple(effects))
        run = synthetic_run(truth, ts, ["v", "thetadot"], seed=10 * seed + k)
        base = js.SingleWheel(curve=js.SmoothPiecewiseLinear(mu_peak=1.0, lambda_peak=0.2),
                              torque=sig)  # fmt: skip
        role = "train" if k == 0 else "validate"
        out.append(dg.MeasuredRun(name, base, ts, run.data, run.sigma, role=role))
    return out


def _cands(*ids):
    return pick(start(), *ids)


@pytest.mark.slow
def test_diagnose_names_a_hidden_lag_and_closes_the_heldout_gap():
    runs = _runs([fx.ActuatorLag(T=0.15)])
    d = dg.diagnose(runs, params=PARAMS, candidates=_cands("actuator_lag", "rolling_resistance",
                    "quadratic_drag"), max_effects=1, sparse_fallback=False)  # fmt: skip
    print(d.rounds[0].table())
    assert [n["id"] for n in d.named_effects] == ["actuator_lag"]
    assert d.named_effects[0]["parameters"]["T"]["value"] == pytest.approx(0.15, rel=0.05)
    assert d.heldout and max(d.gap_after.values()) < 1.5 < min(d.gap_before.values())
    assert d.status == "explained" and "actuator_lag" in d.verdict
    assert d.windows_before["windows"], "the baseline's misfit is located"


@pytest.mark.slow
def test_diagnose_names_two_hidden_effects_one_after_the_other():
    runs = _runs([fx.RollingResistance(c_rr=0.03), fx.SensorBias(bias=0.05, channel="v")])
    d = dg.diagnose(runs, params=PARAMS, max_effects=2)
    for r in d.rounds:
        print(r.table())
    assert sorted(n["label"] for n in d.named_effects) == ["rolling_resistance", "sensor_bias:v"]
    assert max(d.gap_after.values()) < 1.5


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_diagnose_no_false_positive(seed):
    d = dg.diagnose(_runs([], seed=seed), params=PARAMS, max_effects=2)
    assert d.named_effects == [] and d.status == "no_missing_effect", d.rounds[0].table()
    # A calibrated baseline at the noise floor is not screened at all.
    assert len(d.rounds) == 1 and d.rounds[0].candidates == []
    assert "round_1" in d.timings and d.timings["round_1"] < 1.0


@pytest.mark.slow
def test_unnamed_effect_is_found_by_sparse_regression():
    """A drive whose torque constant is 10 % low (a torque -0.1 tau on the wheel) is in no
    named effect: the diagnosis reports it as an unnamed term instead of a wrong name."""
    terms = fx.DiscoveredTerms(terms=("T: tau",), coefficients=np.asarray([-0.1]))
    runs = _runs([terms])
    runs_by_name = {r.name: r for r in runs}
    d = dg.diagnose(runs, params=PARAMS, max_effects=1)
    print(d.verdict)
    assert d.status == "unnamed_effect" and not d.named_effects, d.verdict
    terms = {t["term"]: t["coefficient"] for t in d.unnamed["terms"]}
    assert terms.get("T: tau") == pytest.approx(-0.1, rel=0.1)
    # The "after" trajectories are those of the model with the discovered term.
    for r in d.final_models:
        got, base = d.final_models[r]["measured"], d.baseline_models[r]["measured"]
        data = {c: np.asarray(x) for c, x in runs_by_name[r].data.items()}
        err = [max(np.sqrt(np.mean((tr[c] - data[c]) ** 2)) for c in data) for tr in (got, base)]
        assert err[0] < 0.2 * err[1]


def test_linear_term_elimination_keeps_the_terms_in_the_residual():
    """The sparse regression's term selection on the linearised problem: residuals made of
    two of eight collinear-ish library columns (plus unit noise and a free baseline
    parameter) keep exactly those two; a residual of noise alone keeps none."""
    rng = np.random.default_rng(3)
    n = 3000
    t = np.linspace(0.0, 1.0, n)
    B = np.stack([np.ones(n)], axis=1)
    U = np.stack([np.sin(2 * np.pi * (k + 1) * t) + 0.3 * t**k for k in range(8)], axis=1)
    noise = rng.standard_normal(n)
    r = -(U[:, 2] * 0.4 - U[:, 5] * 0.25 + 0.7 * B[:, 0]) + noise
    active, tv, coef = _sparse._linear_elimination(r, B, U)
    assert np.flatnonzero(active).tolist() == [2, 5], tv
    assert np.all(tv[active] > dg.SPARSE_T)
    np.testing.assert_allclose(coef[[2, 5]], [0.4, -0.25], atol=0.08)  # 3 SE (0.026)
    assert np.all(coef[~active] == 0.0)
    active, _, coef = _sparse._linear_elimination(noise, B, U)
    assert not active.any() and not coef.any()
    # The single-term prediction ranks a term in the residual first, at its coefficient.
    gains, single = _sparse._single_term_gains(-U[:, 2] + 0.1 * noise, B, U)
    assert int(np.argmax(gains)) == 2 and single[2] == pytest.approx(1.0, abs=0.01)


def _row(effect, delta_bic, gap):
    return dg.CandidateFit(effect, {}, {}, 100.0, 90, 100, 2, 0.0, delta_bic, 5.0, True, "ok",
                           gap={"v": gap})  # fmt: skip


def test_a_diagnosis_as_plain_numbers_and_as_a_report():
    # What summary.json, rounds.jsonl and report.md hold, from the library: a diagnosis
    # put together here (every number known), numpy scalars and NaN among its values.
    import json

    zeros = {"v": np.zeros(TS.shape), "thetadot": np.zeros(TS.shape)}
    sig = {"v": 0.01, "thetadot": 0.1}
    runs = [dg.MeasuredRun("spin", start(), TS, zeros, sig),
            dg.MeasuredRun("cruise", start(), TS, zeros, sig, role="validate")]  # fmt: skip
    base = dataclasses.replace(_row("baseline", 0.0, 2.0), whiteness_p=float("nan"))
    rr = dg.CandidateFit("rolling_resistance", {"base.curve.mu_peak": np.float64(0.8),
                         "effects.0.c_rr": np.float32(0.03)}, {"effects.0.c_rr": np.asarray(1e-3)},
                         90.0, 90, 100, 3, 0.0, -40.0, 0.0, True, "ok", whiteness_p=0.5,
                         gap={"v": 1.1}, detectable={"effects.0.c_rr": 0.003})  # fmt: skip
    s = dg.Screening(baseline=base, candidates=[rr], scores={"rolling_resistance": -35.0},
                     alike=[("rolling_resistance", "quadratic_drag", 0.97)])  # fmt: skip
    windows = {
        "windows": [{"run": "spin", "t_start": 0.1 * k, "t_end": 0.1 * k + 0.05,
                     "excess": 30.0 - k, "channel": "v",
                     "conditions": {"speed": 1.0, "slip": 0.1, "torque": 2.0}}
                    for k in range(25)],
        "correlations": {"speed": 0.8}, "threshold": 1.5, "per_channel_rms": {"v": 2.0},
        "moving": [np.ones(TS.shape)],
    }  # fmt: skip
    named = [{"id": "rolling_resistance", "label": "rolling_resistance", "description": "drag",
              "parameters": {"c_rr": {"value": 0.03, "standard_error": 0.001}},
              "excitation": "speed", "alternatives": []}]  # fmt: skip
    lc = dg.LocalChange("spin", 0.4, 1.2, 1.8, {"factor": 0.01, "t_on": 0.02, "t_off": 0.03},
                        4.4, 0.98, True, {}, fit=None)  # fmt: skip
    gaps = {"v": 2.0, "thetadot": 1.5}, {"v": 1.1, "thetadot": np.float32(0.9)}
    after = {**windows, "windows": []}
    d = dg.Diagnosis(named, None, base, rr, [s], windows, after, "found it", "explained", *gaps,
                     True, ["a note"], {"total": 12.5}, local_changes=[lc])  # fmt: skip

    out = d.to_dict()
    json.dumps(out, allow_nan=False)  # plain numbers, NaN as None
    assert out["verdict"] == "found it" and out["diagnosis_status"] == "explained"
    assert out["named_effects"] == named and out["gap_on"] == "held-out runs"
    assert type(out["gap_after"]["thetadot"]) is float
    assert out["gap_after"]["thetadot"] == pytest.approx(0.9)
    assert out["noise_floor"] == {"chi2_z": 0.0, "whiteness_p": 0.5, "at_noise_floor": True}
    before = out["residual_windows"]["before"]
    assert "moving" not in before and len(before["windows"]) == 20
    assert before["windows"][0]["excess"] == 30.0 and before["threshold"] == 1.5
    assert out["local_changes"] == [{"run": "spin", "effect": "local_adhesion", "factor": 0.4,
        "t_on_s": 1.2, "t_off_s": 1.8, "standard_errors": {"factor": 0.01, "t_on": 0.02,
        "t_off": 0.03}, "training_gap_before": 4.4, "training_gap_after": 0.98,
        "at_noise_floor": True, "formula": lc.formula}]  # fmt: skip
    assert out["identifiability"] == ["a note"] and out["timings_s"] == {"total": 12.5}
    (r1,) = out["rounds"]
    assert r1 == s.to_dict(1) and r1["round"] == 1 and r1["verdict"] == s.verdict
    assert r1["current"]["whiteness_p"] is None and r1["current"]["chi2_per_dof"] == 100 / 90
    (row,) = r1["candidates"]
    assert row["model"] == "rolling_resistance" and row["chi2_per_dof"] == 1.0
    assert row["fitted"] == {"effects.0.c_rr": pytest.approx(0.03)}  # the effects' only
    assert row["standard_errors"] == {"effects.0.c_rr": 0.001} and row["delta_bic"] == -40.0
    assert r1["alike"] == [["rolling_resistance", "quadratic_drag", 0.97]]
    assert r1["scores"] == {"rolling_resistance": -35.0}
    assert dataclasses.replace(d, heldout=False).to_dict()["gap_on"].startswith("training runs")
    assert d.ok and all(
        not dataclasses.replace(d, status=st).ok for st in ("partial", "unexplained", "stopped")
    )

    text = dg.report(d, runs, name="wheel")
    lines = text.splitlines()
    assert text.startswith("# Diagnosis: wheel\n\n**Verdict:** found it.\n") and text.endswith(
        "Wall time: 12.5 s.\n"
    )
    assert "Runs: spin (train, 126 samples), cruise (validate, 126 samples)" in lines
    assert "| v | 2.000 | 1.100 |" in lines and "| thetadot | 1.500 | 0.900 |" in lines
    assert "- **rolling_resistance** (drag): c_rr = 0.03 +- 0.001" in lines
    assert f"- `{lc.formula}`: training gap 4.4 -> 0.98 (at the noise floor)" in lines
    rows = [ln for ln in lines if ln.startswith("| spin |")]
    assert len(rows) == 10 and rows[0] == "| spin | 0.00 | 0.05 | 30 | v | 1 | 0.1 | 2 |"
    assert "Rank correlation of the residual energy with the conditions: speed +0.80" in lines
    assert f"## Round 1: {s.verdict}" in lines and s.table() in text
    assert "- a note" in lines and "- rolling_resistance: c_rr 0.003" in lines
    assert "## Effects refused" not in text and "## Unnamed effect" not in text


def test_a_candidate_that_worsens_the_heldout_gap_is_vetoed():
    # Judged on the converged refit of each contender, best first.
    base = _row("baseline", 0.0, 2.0)
    worse = _row("quadratic_drag", -80.0, 1.8)  # batch fit: better held out...
    better = _row("rolling_resistance", -40.0, 2.5)
    s = dg.Screening(baseline=base, candidates=[worse, better, _row("x", -5.0, 1.0)])
    assert s.contenders == [worse, better] and s.best is worse
    refit = {"quadratic_drag": _row("quadratic_drag", -90.0, 2.6), "rolling_resistance":
             _row("rolling_resistance", -45.0, 1.1)}  # fmt: skip
    polished = []

    def polish(c):
        polished.append(c.effect)
        return refit[c.effect], [c.effect]

    (fit, effects), vetoed = _decisions._first_kept(s.contenders, polish, base)
    assert fit is refit["rolling_resistance"] and effects == ["rolling_resistance"]
    assert vetoed == [(refit["quadratic_drag"], "worsens the held-out gap")]
    assert polished == ["quadratic_drag", effects[0]]
    kept, vetoed = _decisions._first_kept([worse], polish, base)
    assert kept is None and [v for v, _ in vetoed] == [refit["quadratic_drag"]]
    # Out of time after the first refit: the others are not refitted.
    polished.clear()
    kept, vetoed = _decisions._first_kept(s.contenders, polish, base, out_of_time=lambda: True)
    assert kept is None and polished == ["quadratic_drag"]


def test_a_refit_outside_the_effects_physical_range_is_vetoed():
    # A refit that explains the runs with an unphysical size is a stand-in, not a name:
    # the next contender is refitted instead, and the veto says why.
    base = _row("baseline", 0.0, 2.0)
    fake = dataclasses.replace(_row("stribeck_friction", -90.0, 1.0), values={"effects.0.T_s":
                               -3.4}, standard_errors={"effects.0.T_s": 0.2})  # fmt: skip
    true = dataclasses.replace(_row("viscous_bearing", -80.0, 1.0), values={"effects.1.b": 0.02},
                               standard_errors={"effects.1.b": 1e-4})  # fmt: skip
    setup = types.SimpleNamespace(
        model_effects=(fx.StribeckFriction(), fx.ViscousBearingFriction())
    )

    def polish(c):
        return c, [0 if c is fake else 1]

    (fit, _), vetoed = _decisions._first_kept(
        [fake, true], polish, base, lambda f, idx: _decisions._implausible(setup, f, idx)
    )
    assert fit is true and [v for v, _ in vetoed] == [fake]
    assert vetoed[0][1].startswith("implausible: StribeckFriction.T_s = -3.4")
    assert _decisions._implausible(setup, true, [1]) == []


def test_an_implausible_refit_is_restarted_from_the_effects_other_starts(monkeypatch):
    # A Stribeck refit at an unphysical optimum (a negative viscous part standing in for the
    # decay) is refitted from w_s = 1 and 10 rad/s, the other values moved into their
    # ranges; the best plausible refit is kept even at a higher BIC.
    setup = types.SimpleNamespace(effects=(fx.StribeckFriction(),))
    setup.model_effects = setup.effects
    pre = "effects.0."
    bad = dataclasses.replace(
        _row("stribeck_friction", -90.0, 1.0),
        values={pre + "T_c": 0.044, pre + "T_s": -0.58, pre + "w_s": 0.019, pre + "b": -0.0017},
        standard_errors={pre + "T_s": 0.1, pre + "b": 1e-4},
    )
    starts = []

    def polish(setup, trial, start, ref_bic, num_free, **kw):
        starts.append(dict(start.values))
        w_s = start.values[pre + "w_s"]
        good = w_s == 1.0  # the fit from 1 rad/s is the truth; from 10, unphysical again
        v = {**start.values, pre + "T_s": 0.12 if good else -0.5}
        return dataclasses.replace(start, values=v, bic=bad.bic + (5.0 if good else 1.0))

    monkeypatch.setattr(_decisions, "_polish", polish)
    monkeypatch.setattr(_decisions, "_num_free", lambda setup, k: 4)
    got = _decisions._restarted(setup, [0], bad, 0.0)
    assert [s_[pre + "w_s"] for s_ in starts] == [1.0, 10.0]
    assert starts[0][pre + "b"] == 0.0 and starts[0][pre + "T_s"] == 0.0  # projected
    assert starts[0][pre + "T_c"] == 0.044
    assert got.values[pre + "T_s"] == 0.12 and got.bic == bad.bic + 5.0
    # A plausible refit is not restarted; an effect without restarts neither.
    starts.clear()
    fine = dataclasses.replace(bad, values={**bad.values, pre + "b": 0.001, pre + "T_s": 0.1})
    assert _decisions._restarted(setup, [0], fine, 0.0) is fine and starts == []
    # Beside another contender of BIC `beat`, a restart that stays above it is not kept.
    assert _decisions._restarted(setup, [0], bad, 0.0, beat=bad.bic + 4.0) is bad


def test_a_restart_is_given_up_after_a_chunk_that_is_unphysical_again_or_beaten(monkeypatch):
    # The restarts' refits look, after each chunk, at what they hold so far (measured: a
    # Stribeck friction standing in for quadratic drag and a sensor bias crawled back to
    # T_c < 0 through 4 chunks).
    setup = types.SimpleNamespace(effects=(fx.StribeckFriction(),))
    setup.model_effects = setup.effects
    pre = "effects.0."
    bad = dataclasses.replace(
        _row("stribeck_friction", -90.0, 1.0),
        values={pre + "T_c": -0.08, pre + "T_s": 0.25, pre + "w_s": 0.01, pre + "b": 0.007},
        standard_errors={pre + "T_c": 0.001},
    )
    hooks = []

    def polish(setup, trial, start, ref_bic, num_free, give_up, **kw):
        hooks.append(give_up)
        return start

    monkeypatch.setattr(_decisions, "_polish", polish)
    monkeypatch.setattr(_decisions, "_num_free", lambda setup, k: 4)
    _decisions._restarted(setup, [0], bad, 0.0, beat=1000.0)
    assert len(hooks) == 2

    def chunk(cost, **values):
        v = {pre + "T_c": 0.04, pre + "T_s": 0.12, pre + "w_s": 1.0, pre + "b": 0.0} | {
            pre + k: x for k, x in values.items()
        }
        return types.SimpleNamespace(cost=cost, element_names=list(v), num_samples=1000,
                                     values=v, standard_errors={k: 1e-3 for k in v})  # fmt: skip

    give_up = hooks[0]
    assert not give_up(chunk(100.0))  # plausible, below the other contender: go on
    assert give_up(chunk(100.0, T_c=-0.05))  # unphysical again
    assert give_up(chunk(600.0))  # 2 * 600 + 4 ln 1000 > 1000: the other contender wins


def test_an_effect_and_its_special_case_are_never_fitted_together():
    # Beside Stribeck friction, Coulomb and viscous friction add a direction that changes
    # no prediction: not candidates of the next round (nor partners of a vetoed Stribeck).
    m = start()
    cands = pick(m, "stribeck_friction", "coulomb_drivetrain_friction",
                 "viscous_bearing_friction", "rolling_resistance")  # fmt: skip
    labels = [dg.candidate_label(c) for c in cands]
    setup = types.SimpleNamespace(
        effects=tuple(cands), labels=labels, start_differs=lambda i: False
    )
    stri = labels.index("stribeck_friction")
    got, _ = _screening._finalists(setup, [stri], {}, None, 2)
    assert sorted(labels[i] for i in got) == ["rolling_resistance", "stribeck_friction"]
    got, _ = _screening._finalists(setup, [labels.index("viscous_bearing_friction")], {}, None, 2)
    assert "stribeck_friction" not in {labels[i] for i in got}
    assert _candidates._generalises("stribeck_friction", "coulomb_drivetrain_friction")
    assert not _candidates._generalises("coulomb_drivetrain_friction", "stribeck_friction")
    assert _candidates._generalises("actuator_rate_limit", "actuator_lag")


def test_effects_that_predict_the_runs_alike_are_one_ambiguous_finding():
    # Judged by the fits' predictions on the training runs (their normalised residuals
    # differ by the prediction difference in noise units), not by a BIC margin.
    import dataclasses
    import types

    rng = np.random.default_rng(0)
    noise = rng.standard_normal((2, 200, 2))

    def fitted(effect, delta_bic, shift):
        fit = types.SimpleNamespace(residuals=noise + shift)
        return dataclasses.replace(_row(effect, delta_bic, 1.0), fit=fit)

    chosen = fitted("coulomb_drivetrain_friction", -900.0, 0.0)
    twin = fitted("rolling_resistance_moment", -899.5, 0.01)  # chi2 apart: 800 * 1e-4
    other = fitted("rolling_resistance", -700.0, 0.3)  # predicts differently: chi2 72
    weak = fitted("quadratic_drag", -5.0, 0.0)  # predicts alike but explains nothing
    rows = [chosen, twin, other, weak]
    eq = _decisions._equivalents("coulomb_drivetrain_friction", rows)
    assert [c.effect for c, _ in eq] == ["rolling_resistance_moment"]
    assert eq[0][1] == pytest.approx(800 * 1e-4)
    # Nor is an effect that holds the chosen one as a special case and fits as it does.
    visc = fitted("viscous_bearing_friction", -900.0, 0.0)
    stri = fitted("stribeck_friction", -899.0, 0.01)
    assert _decisions._equivalents(visc.effect, [visc, stri]) == []
    assert [c.effect for c, _ in _decisions._equivalents(stri.effect, [stri, visc])] == [
        visc.effect
    ]
    # An alternative whose fit is not physical is none.
    assert _decisions._equivalents(chosen.effect, rows, lambda c: ["no"] if c is twin else []) == []
    assert _decisions._prediction_chi2(chosen, other) == pytest.approx(800 * 0.09)
    # A BIC margin far beyond the evidence threshold does not separate alike predictions.
    far = fitted("rolling_resistance_moment", -300.0, 0.01)
    assert [c.effect for c, _ in _decisions._equivalents(chosen.effect, [chosen, far])] == [
        far.effect
    ]
    named = [{"label": "coulomb_drivetrain_friction", "parameters": {"T_c": {"value": 0.176}},
              "excitation": "reversals", "alternatives": [{"label": "rolling_resistance_moment",
              "parameters": {"f": 0.0299}, "excitation": "several loads",
              "prediction_chi2": 0.08}]}]  # fmt: skip
    v = _verdict._verdict("ambiguous", named, None, chosen, chosen, 1)
    assert v.startswith("ambiguous")
    assert "coulomb_drivetrain_friction (T_c=0.176) or rolling_resistance_moment (f=0.0299)" in v
    assert "several loads" in v and "reversals" in v


def test_max_time_ends_the_diagnosis_after_the_calibration(tmp_path):
    # The screening test's model, data shapes, candidates, step budget (screen_effects'
    # default of 100, so the calibration's budget is the same) and free slots (one effect):
    # its compiled calibration is reused.
    run = measured([fx.RollingResistance(c_rr=0.03)])
    runs = [dg.MeasuredRun("train", start(), run.ts, run.data, run.sigma)]
    cands = pick(start(), "rolling_resistance", "quadratic_drag")
    d = dg.diagnose(
        runs, params=PARAMS, candidates=cands, max_time=0.0, max_steps=100, max_effects=1
    )
    assert d.status == "stopped" and d.rounds == [] and d.named_effects == []
    assert "time budget ran out after 0 round(s)" in d.verdict
    assert not d.final.at_noise_floor and "round_1" not in d.timings
    # The command line's report and the figures of a diagnosis without a round.
    from jaxslip.plot import diagnosis as plots

    report = dg.report(d, runs, name="stopped")
    assert "## Round" not in report and "Wall time" in report
    assert "## Effects refused" not in report
    veto = {"round": 1, "effect": "stribeck_friction", "reason": "implausible: T_s < 0",
            "gap": 1.0, "current_gap": 2.0}  # fmt: skip
    report = dg.report(dataclasses.replace(d, vetoed=[veto]), runs, name="stopped")
    assert "- round 1: **stribeck_friction**: implausible: T_s < 0 (held-out gap 2 -> 1)" in report
    plots.ranking(d, runs).savefig(tmp_path / "ranking.png", dpi=40)
    assert (tmp_path / "ranking.png").stat().st_size > 0
    fig = plots.fit(d, runs)
    assert [ax.get_ylabel() for ax in fig.axes] == ["v (m/s)", "thetadot (rad/s)"]
    assert {ax.get_xlabel() for ax in fig.axes} == {"t (s)"}
    for fig in (plots.residuals(d, runs), plots.conditions(d, runs)):
        assert all(ax.get_xlabel().endswith(")") for ax in fig.axes)
        assert all(ax.get_ylabel().endswith("(1)") for ax in fig.axes)
    ds = d.to_xarray(runs)
    assert ds["train_v_data"].attrs["units"] == "m/s"
    np.testing.assert_array_equal(ds["train_v_data"].values, run.data["v"])
    assert ds["train_thetadot_final"].dims == ("time_train",) and ds.attrs["status"] == "stopped"
    with pytest.raises(ValueError, match="max_time"):
        dg.diagnose(runs, params=PARAMS, candidates=cands, max_time=-1.0)


def test_a_refit_looks_at_the_clock_between_chunks_and_is_cut_short(monkeypatch):
    # The max_time test's problem. Chunked, the refit reaches the optimum of one long fit
    # (each chunk starts from the last one's); out of time, no chunk after the first.
    run = measured([fx.RollingResistance(c_rr=0.03)])
    runs = [dg.MeasuredRun("train", start(), run.ts, run.data, run.sigma)]
    setup = _superset._setup(runs, PARAMS, pick(start(), "rolling_resistance", "quadratic_drag"),
                      None, 100)  # fmt: skip
    i = setup.labels.index("rolling_resistance")
    nf = _superset._num_free(setup, 1)
    free = setup.base_paths + setup.cand_paths(i)
    f0 = _fits._fit_one(setup, free, setup.absent_values() | {f"effects.{i}.c_rr": 0.2}, nf, 1)
    row = _fits._record("rolling_resistance", f0, _fits._gaps(setup, [f0])[0], None, setup)
    whole = _fits._polish(setup, [i], row, row.bic, nf)
    calls = []
    fit_one = _fits._fit_one
    monkeypatch.setattr(_fits, "_fit_one", lambda *a: calls.append(a[4]) or fit_one(*a))
    monkeypatch.setattr(_fits, "POLISH_CHUNK", 2)
    chunked = _fits._polish(setup, [i], row, row.bic, nf)
    assert len(calls) > 1 and calls[0] == 2
    assert abs(chunked.chi2 - whole.chi2) < dg.DECIDE_STALL  # both stopped at the stall
    calls.clear()
    cut = []
    short = _fits._polish(setup, [i], row, row.bic, nf, out_of_time=lambda: True, cut=cut)
    assert calls == [2] and cut == ["the refit of rolling_resistance to convergence (cut short)"]
    assert short.chi2 <= row.chi2


def test_a_killed_diagnosis_resumes_from_its_checkpoint_to_the_same_result(tmp_path):
    # The max_time test's problem (its compiled calibration); one round, one effect.
    run = measured([fx.RollingResistance(c_rr=0.03)])
    runs = [dg.MeasuredRun("train", start(), run.ts, run.data, run.sigma)]
    kw = dict(
        params=PARAMS,
        candidates=pick(start(), "rolling_resistance", "quadratic_drag"),
        max_steps=100,
        max_effects=1,
    )
    ck = tmp_path / "diagnosis.ckpt"

    class Killed(Exception):
        pass

    def kill(k, s):  # the process dies once round 1's screening is done (and saved)
        raise Killed

    with pytest.raises(Killed):
        dg.diagnose(runs, checkpoint=ck, on_round=kill, **kw)
    assert ck.is_file()
    seen = []
    d = dg.diagnose(runs, checkpoint=ck, resume=True, on_round=lambda k, s: seen.append(k), **kw)
    assert seen == [1]  # the restored round is reported again, not screened again
    assert d.timings["resumed_after_round"] == 1.0 and "calibrate" in d.timings
    assert not ck.exists()  # removed once the diagnosis finished
    said = []
    whole = dg.diagnose(runs, progress=said.append, **kw)
    # what a long diagnosis tells a log as it goes, stage by stage
    assert said[0].startswith(f"calibrating {', '.join(PARAMS)} on 1 training runs")
    assert said[1].startswith("calibrated in ")
    assert "round 1: screening the effect library" in said
    assert any(m.startswith("fitting 2 candidates beside the current model: ") for m in said)
    assert any(m.startswith("refitting rolling_resistance: chi-square ") for m in said)
    assert d.status == whole.status == "explained" and d.verdict == whole.verdict
    assert d.named_effects == whole.named_effects
    assert d.gap_after == whole.gap_after and d.gap_before == whole.gap_before
    assert len(d.rounds) == len(whole.rounds) == 1

    # Another diagnosis' checkpoint (other runs) is not resumed: a warning, then afresh.
    with pytest.raises(Killed):
        dg.diagnose(runs, checkpoint=ck, on_round=kill, **kw)
    other = [dataclasses.replace(runs[0], data={c: 1.01 * x for c, x in run.data.items()})]
    assert dg.diagnosis_fingerprint(other, **kw) != dg.diagnosis_fingerprint(runs, **kw)
    with pytest.warns(UserWarning, match="other runs or settings"), pytest.raises(Killed):
        dg.diagnose(other, checkpoint=ck, resume=True, on_round=kill, **kw)
    ck.write_bytes(b"not a pickle")
    with pytest.warns(UserWarning, match="cannot be read"), pytest.raises(Killed):
        dg.diagnose(runs, checkpoint=ck, resume=True, on_round=kill, **kw)
    with pytest.raises(ValueError, match="checkpoint"):
        dg.diagnose(runs, resume=True, **kw)


def test_partial_verdict_says_what_is_explained_and_that_it_is_not_named():
    base, part = _row("baseline", 0.0, 50.0), _row("actuator_lag", -900.0, 15.0)
    v = _verdict._verdict("partial", [{"label": "actuator_lag"}], None, part, base, 1)
    assert v.startswith("partial: actuator_lag explains part of the misfit (held-out gap 50 -> 15)")
    assert "not named" in v and "above the noise floor" in v
    two = [{"label": "actuator_lag"}, {"label": "rolling_resistance"}]
    assert "rolling_resistance explain part" in _verdict._verdict(
        "partial", two, None, part, base, 2
    )


def test_first_round_candidates_start_from_the_calibration_unless_it_ran_to_an_extreme():
    from jaxslip.identification.diagnosis import MeasuredRun
    from jaxslip.identification.diagnosis._fits import _pushed_away
    from jaxslip.identification.diagnosis._superset import _setup

    run = measured([])
    m = start()  # mu_peak 1.0, lambda_peak 0.2
    setup = _setup([MeasuredRun("a", m, run.ts, run.data, run.sigma)], PARAMS, [], None, 5)
    assert not _pushed_away(setup, "base.curve.mu_peak", 0.8)  # a calibrated value: kept
    assert not _pushed_away(setup, "base.curve.lambda_peak", 0.5)
    assert _pushed_away(setup, "base.curve.lambda_peak", 1e-10)  # absorbed a missing lag
    assert _pushed_away(setup, "base.curve.mu_peak", -0.1)  # the other sign
    assert _pushed_away(setup, "base.curve.mu_peak", 3.5)
    assert not _pushed_away(setup, "effects.0.T", 1e-10)  # effects' values are never reset


def test_residuals_of_the_noise_size_but_correlated_are_not_a_partial_finding():
    # Quantised encoders: the chi-square test passes, the whiteness test fails. Nothing is
    # left to explain in size, so the verdict names nothing and says why the test failed.
    from jaxslip.identification.diagnosis import CandidateFit
    from jaxslip.identification.diagnosis._verdict import _correlated_at_floor, _verdict

    def fit(z, p):
        return CandidateFit("baseline", {}, {}, 1.0, 1, 1, 1, 1.0, 0.0, z, True, "ok",
                            whiteness_p=p, gap={"v": 0.98})  # fmt: skip

    quantised, white, big = fit(-2.4, 1e-9), fit(-0.5, 0.3), fit(8.0, 1e-9)
    assert _correlated_at_floor(quantised)
    assert not quantised.at_noise_floor
    assert not _correlated_at_floor(white) and not _correlated_at_floor(big)
    text = _verdict("no_missing_effect", [], None, quantised, quantised, 1)
    assert "no missing effect" in text and "correlated (Ljung-Box p = 1e-09)" in text
    assert "correlated" not in _verdict("no_missing_effect", [], None, white, white, 0)


def test_finalists_take_a_forced_start_candidate_only_when_its_prediction_ranks(monkeypatch):
    # The rule alone (the fits replaced by given scores; the slow test below fits them).
    from jaxslip.identification import diagnosis as dg

    run = measured([])
    cands = pick(start(), "rolling_resistance", "quadratic_drag", "actuator_lag", "torque_limit")
    setup = _superset._setup([dg.MeasuredRun("a", start(), run.ts, run.data, run.sigma)], PARAMS,
                      cands, None, 5)  # fmt: skip
    lab = setup.labels.index
    rr, qd, lag, lim = (lab(n) for n in ("rolling_resistance", "quadratic_drag",
                                         "actuator_lag", "torque_limit"))  # fmt: skip
    monkeypatch.setattr(_screening, "_scores", lambda *a: ({rr: -50.0, qd: -10.0}, 100.0, 252))
    probed = {lag: -60.0, lim: -20.0}
    monkeypatch.setattr(_screening, "_probe_scores", lambda s, c, v, nf, todo, chi2, n: {
        i: probed[i] for i in todo})  # fmt: skip
    picks, scores = _screening._finalists(setup, [], {}, 1, 5)
    assert picks == [lag, rr] and scores[lim] == -20.0  # the limit ranks below the bar
    probed[lag] = -40.0
    assert _screening._finalists(setup, [], {}, 1, 5)[0] == [rr]
    probed[lim] = -55.0
    assert _screening._finalists(setup, [lag], {}, 1, 5)[0] == [lim, rr]  # (lag is in the model)


@pytest.mark.slow  # 20-30 s (its own superset); the rule: the test above
def test_a_lag_or_limit_is_fitted_only_when_its_prediction_from_its_start_ranks():
    # Candidates that start away from absent have no score test; one evaluation at their
    # start predicts their Gauss-Newton optimum, and they join the prescreened only if it
    # ranks among them. Against a hidden rolling resistance neither the lag nor the limit does.
    from jaxslip.identification.diagnosis import MeasuredRun
    from jaxslip.identification.diagnosis._fits import _calibrate
    from jaxslip.identification.diagnosis._screening import _finalists
    from jaxslip.identification.diagnosis._superset import _num_free, _setup

    run = measured([fx.RollingResistance(c_rr=0.03)])
    cands = pick(start(), "rolling_resistance", "quadratic_drag", "actuator_lag", "torque_limit")
    setup = _setup([MeasuredRun("a", start(), run.ts, run.data, run.sigma)], PARAMS, cands,
                   None, 5)  # fmt: skip
    nf = _num_free(setup, 1)
    cal = _calibrate(setup, nf)
    picks, scores = _finalists(setup, [], dict(cal.values), 1, nf)
    labels = setup.labels
    assert [labels[i] for i in picks] == ["rolling_resistance"]
    forced = [labels.index("actuator_lag"), labels.index("torque_limit")]
    assert all(np.isfinite(scores[i]) and scores[i] > scores[picks[0]] for i in forced)


def test_a_spent_budget_skips_the_local_change_fits():
    from jaxslip.identification.diagnosis import MeasuredRun
    from jaxslip.identification.diagnosis._local import _local_changes
    from jaxslip.identification.diagnosis._superset import _setup

    run = measured([])
    setup = _setup([MeasuredRun("a", start(), run.ts, run.data, run.sigma)], PARAMS, [], None, 5)
    windows = {"windows": [{"run": "a", "excess": 3.0, "t_start": 0.5, "t_end": 0.9}]}

    def cal(size):  # a calibration whose residuals are ``size`` times the noise
        return types.SimpleNamespace(
            fit=types.SimpleNamespace(residuals=np.full((1, len(run.ts), 2), size))
        )

    assert _local_changes(setup, PARAMS, cal(3.0), windows, None, 5, lambda: True) is None
    assert _local_changes(setup, PARAMS, cal(3.0), {"windows": []}, None, 5, lambda: True) == []
    # A run the baseline leaves at the noise floor has nothing to fit (no fit is tried).
    assert _local_changes(setup, PARAMS, cal(1.0), windows, None, 5, lambda: False) == []


@pytest.mark.slow
def test_a_named_effect_is_judged_again_beside_the_effects_named_after_it():
    # Stribeck friction named first (a round in which a second effect was still missing),
    # then a sensor bias: with the bias in, Coulomb friction (the truth) and the moment form
    # of rolling resistance (at one load, the same torque) predict the runs as Stribeck
    # does, and are its alternatives; a swap that fits much better replaces it.
    from jaxslip.identification.diagnosis import MeasuredRun, Screening
    from jaxslip.identification.diagnosis._fits import _fit_one, _gaps, _record
    from jaxslip.identification.diagnosis._superset import _num_free

    run = measured([fx.CoulombDrivetrainFriction(T_c=0.3), fx.SensorBias(bias=0.05, channel="v")])
    m = start()
    ids = ("coulomb_drivetrain_friction", "stribeck_friction", "rolling_resistance_moment",
           "sensor_bias")  # fmt: skip
    cands = [c for c in pick(m, *ids) if dg.candidate_label(c) != "sensor_bias:thetadot"]
    setup = _superset._setup(
        [MeasuredRun("a", m, run.ts, run.data, run.sigma)], PARAMS, cands, None, 5
    )
    lab = setup.labels.index
    cou, stri, mom, bias = (lab(n) for n in ("coulomb_drivetrain_friction", "stribeck_friction",
                            "rolling_resistance_moment", "sensor_bias:v"))  # fmt: skip
    nf = _num_free(setup, 2)

    def fitted(effects, steps):
        free = setup.base_paths + [p for i in effects for p in setup.cand_paths(i)]
        v = setup.absent_values() | {f"effects.{i}.{p}": x for i in effects
                                     for p, x in setup.start[i].items()}  # fmt: skip
        f = _fit_one(setup, free, v, nf, steps)
        return _record("sensor_bias:v", f, _gaps(setup, [f])[0], None, setup)

    # The round that named Stribeck: Coulomb and the moment explained much there as well.
    rows = [dataclasses.replace(_row(setup.labels[i], -100.0, 1.0), usable=True,
            values={f"effects.{i}.{p}": x for p, x in setup.start[i].items()})
            for i in (cou, mom)]  # fmt: skip
    rounds = [Screening(baseline=_row("baseline", 0.0, 1.0), candidates=rows)]

    final = fitted([stri, bias], 200)
    current = [stri, bias]
    same, alts = _decisions._swaps(setup, current, final, rounds, {"stribeck_friction": 0})
    print({k: [(c.effect, d2) for c, d2 in v] for k, v in alts.items()})
    assert current == [stri, bias] and same is final  # no swap fits much better
    got = dict((c.effect, d2) for c, d2 in alts["stribeck_friction"])
    assert set(got) == {"coulomb_drivetrain_friction", "rolling_resistance_moment"}
    assert all(d2 < dg.EQUIVALENT_CHI2 for d2 in got.values())

    # Stribeck stopped far from its optimum: Coulomb or the moment (either may be a hair
    # lower) fits much better beside the bias and takes its place.
    early = fitted([stri, bias], 2)
    current = [stri, bias]
    new, alts = _decisions._swaps(setup, current, early, rounds, {"stribeck_friction": 0})
    assert current[1] == bias and current[0] in (cou, mom)
    assert new.bic < early.bic - dg.BIC_EVIDENCE
    named, other = setup.labels[current[0]], setup.labels[({cou, mom} - {current[0]}).pop()]
    assert other in {c.effect for c, _ in alts[named]}
    assert "stribeck_friction" not in {c.effect for c, _ in alts[named]}


def test_a_first_contender_is_paired_only_after_a_heldout_veto():
    first = _row("actuator_lag", -90.0, 2.6)
    worsens = [(first, "worsens the held-out gap")]
    assert _decisions._pairs_first(worsens, first, 0, 2)
    assert not _decisions._pairs_first(worsens, first, 1, 2)  # no room for two more effects
    assert not _decisions._pairs_first([(first, "implausible: ActuatorLag.T = -0.2")], first, 0, 2)
    other = _row("quadratic_drag", -80.0, 2.7)
    assert not _decisions._pairs_first([(other, "worsens the held-out gap")], first, 0, 2)
    assert not _decisions._pairs_first([], first, 0, 2)


def test_partners_are_ranked_by_the_score_test_beside_the_first(monkeypatch):
    # The rule alone (scores given; the slow test below computes them): the model with the
    # first contender in is the one each partner is scored against, and a candidate that
    # starts away from absent is ranked by its predicted optimum from there.
    run = measured([])
    cands = pick(start(), "rolling_resistance", "quadratic_drag", "actuator_lag", "torque_limit")
    setup = _superset._setup([dg.MeasuredRun("a", start(), run.ts, run.data, run.sigma)], PARAMS,
                      cands, None, 5)  # fmt: skip
    ids = ("rolling_resistance", "quadratic_drag", "actuator_lag", "torque_limit")
    rr, qd, lag, lim = (setup.labels.index(n) for n in ids)
    seen = {}

    def scores(s, current, values, nf):
        seen["current"], seen["values"] = list(current), dict(values)
        return {rr: -50.0, qd: -70.0}, 100.0, 252

    monkeypatch.setattr(_decisions, "_scores", scores)
    monkeypatch.setattr(_decisions, "_probe_scores", lambda s, c, v, nf, todo, chi2, n: {
        i: -60.0 for i in todo})  # fmt: skip
    first = _row("actuator_lag", -90.0, 2.6)
    first = dataclasses.replace(first, values={f"effects.{lag}.T": 0.15})
    order = _decisions._partner_order(
        setup, [], lag, first, 5, dg.Screening(baseline=first, candidates=[])
    )
    assert order == [qd, lim, rr]
    assert seen["current"] == [lag] and seen["values"][f"effects.{lag}.T"] == 0.15


@pytest.mark.slow
def test_the_second_hidden_effect_ranks_first_beside_the_first():
    # A lag and rolling resistance hidden: against the baseline the lag explains most and
    # takes the resistance's place; beside the fitted lag, the resistance is what is left.
    from jaxslip.identification.diagnosis._decisions import _partner_order
    from jaxslip.identification.diagnosis._fits import (
        _calibrate,
        _candidate_start,
        _fit_one,
        _record,
    )
    from jaxslip.identification.diagnosis._superset import _num_free, _setup

    runs = _runs([fx.ActuatorLag(T=0.15), fx.RollingResistance(c_rr=0.03)], n=1)
    cands = _cands("actuator_lag", "rolling_resistance", "stribeck_friction",
                   "coulomb_drivetrain_friction", "quadratic_drag")  # fmt: skip
    setup = _setup(runs, PARAMS, cands, None, 5)
    nf = _num_free(setup, 2)
    cal = _calibrate(setup, nf)
    lag = setup.labels.index("actuator_lag")
    free, v = _candidate_start(setup, [], dict(cal.values), lag)
    f = _fit_one(setup, free, v, nf, 200)
    first = _record("actuator_lag", f, {}, float("inf"), setup)
    order = [setup.labels[i] for i in _partner_order(setup, [], lag, first, nf, None)]
    # Stribeck friction (a resisting torque, and more) may rank above it: the pair refits
    # decide (on the shipped runs, sixth against the baseline: outside the pairs tried).
    assert order.index("rolling_resistance") < 2 < order.index("quadratic_drag"), order


def test_an_alternative_that_holds_another_alternative_is_not_listed(monkeypatch):
    # Named: the rolling moment; alike: Coulomb friction and a Stribeck friction. The
    # Stribeck friction holds the Coulomb friction as a special case: it is that friction.
    d2 = {"coulomb_drivetrain_friction": 0.01, "stribeck_friction": 0.02, "quadratic_drag": 50.0}
    monkeypatch.setattr(_decisions, "_prediction_chi2", lambda ref, c: d2[c.effect])
    rows = [dataclasses.replace(_row(e, -90.0, 1.0), fit=object()) for e in (
        "rolling_resistance_moment", "coulomb_drivetrain_friction", "stribeck_friction",
        "quadratic_drag")]  # fmt: skip
    alts = _decisions._equivalents("rolling_resistance_moment", rows)
    assert [c.effect for c, _ in alts] == ["coulomb_drivetrain_friction"]
    # Without the Coulomb friction in the set, the Stribeck friction is an alternative.
    alts = _decisions._equivalents("rolling_resistance_moment", [rows[0], rows[2]])
    assert [c.effect for c, _ in alts] == ["stribeck_friction"]
