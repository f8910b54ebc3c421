"""Fit fan-outs through an executor: multi-start fits and a diagnosis's candidate fits
give the same numbers as the in-process vmapped program; a failed task loses only its
own sub-models; the shared part reaches a worker once."""

import pickle
import warnings

import numpy as np
import pytest

import jaxslip as js
from jaxslip.identification import dynamics as identify
from jaxslip.simulation.executors import (
    ChunkFailed,
    DaskExecutor,
    InProcessExecutor,
    ProcessExecutor,
)
from jaxslip.vehicles import SingleWheel

CFG = js.SolverConfig(solver="Rodas4", rtol=1e-8, atol=1e-10, adjoint="forward")
PARAMS = ["curve.mu_peak", "curve.lambda_peak"]
TRUE = {"mu_peak": 0.8, "lambda_peak": 0.15}
# Starts on both sides of the optimum; the last one far off.
STARTS = [
    {"curve.mu_peak": 1.0, "curve.lambda_peak": 0.2},
    {"curve.mu_peak": 0.6, "curve.lambda_peak": 0.1},
    {"curve.mu_peak": 0.9},
]


@pytest.fixture(scope="module")
def run():
    ts = np.linspace(0.0, 2.0, 81)
    tq = js.Trapezoid(peak=9.0, t_start=0.1, t_rise=0.8, t_hold=0.2, t_fall=0.4)
    sig = js.Sampled(times=ts, values=np.asarray(tq(ts)), method="linear")
    true = SingleWheel(curve=js.SmoothPiecewiseLinear(**TRUE), torque=sig)
    sol = js.simulate(true, ts=ts, t1=ts[-1], config=CFG)
    rng = np.random.default_rng(3)
    data, sigma = {}, {}
    for c in ("v", "thetadot"):
        y = np.asarray(sol.state(c))
        s = 0.01 * np.maximum(np.abs(y), 0.01 * np.abs(y).max())
        data[c], sigma[c] = y + s * rng.standard_normal(y.shape), s
    start = SingleWheel(curve=js.SmoothPiecewiseLinear(mu_peak=1.0, lambda_peak=0.2), torque=sig)
    return start, ts, data, sigma


def _arrays(d):
    return {k: np.asarray(v) for k, v in d.items()}


def _fits_equal(allclose, a, b, rtol=1e-9):
    assert len(a) == len(b)
    for fa, fb in zip(a, b, strict=True):
        assert fa.status == fb.status and fa.num_steps == fb.num_steps
        assert allclose(_arrays(fa.values), _arrays(fb.values), rtol=rtol, atol=0.0)
        assert allclose(_arrays(fa.standard_errors), _arrays(fb.standard_errors), rtol=1e-6,
                        atol=0.0)  # fmt: skip
        assert fa.cost == pytest.approx(fb.cost, rel=rtol)


@pytest.mark.slow  # 43 s (three fit programs); the executors' map_shared, which carries the
# fan-out, stays tested by default below, and fit_nested under test_diagnose's screening
def test_multistart_fan_out_matches_one_program(run, allclose):
    start, ts, data, sigma = run
    kw = dict(params=PARAMS, starts=STARTS, sigma=sigma, config=CFG)
    here = identify.fit_multistart(start, ts, data, **kw)
    assert here.success and here.best is here.fits[here.best_index]
    assert here.best.values["curve.mu_peak"] == pytest.approx(TRUE["mu_peak"], rel=0.02)
    assert np.nanargmin(here.costs) == here.best_index
    # Through an executor, as tasks: the same fits, from the same compiled program (one
    # group of all three starts has the in-process batch's shape: no new compilation).
    n = identify.TRACE_COUNTS["fit_nested"]
    out = identify.fit_multistart(start, ts, data, executor=InProcessExecutor(), group_size=3,
                                  **kw)  # fmt: skip
    _fits_equal(allclose, out.fits, here.fits)
    assert out.best_index == here.best_index
    pytest.importorskip("distributed")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        with DaskExecutor("local", n_workers=1, processes=False) as ex:
            out = identify.fit_multistart(start, ts, data, executor=ex, group_size=3, **kw)
    _fits_equal(allclose, out.fits, here.fits)
    assert identify.TRACE_COUNTS["fit_nested"] == n


@pytest.mark.slow  # 24 s; a failed task keeping the others: test_map_shared_reports_failed_tasks...
def test_failed_group_keeps_the_others(run, monkeypatch, allclose):
    """Groups of two (the last one padded); the task of the last group raises."""
    start, ts, data, sigma = run
    real = identify._NestedGroup.__call__

    def poisoned(self, piece):
        if np.asarray(piece[2])[0, 0] == np.log(0.9):  # the group of start 2 (log mu_peak)
            raise RuntimeError("worker lost its GPU")
        return real(self, piece)

    monkeypatch.setattr(identify._NestedGroup, "__call__", poisoned)
    kw = dict(params=PARAMS, starts=STARTS, sigma=sigma, config=CFG)
    with pytest.warns(UserWarning, match=r"1 sub-model fits failed: sub-model 2 .*lost its GPU"):
        out = identify.fit_multistart(start, ts, data, executor=InProcessExecutor(),
                                      group_size=2, **kw)  # fmt: skip
    assert out.fits[2] is None and np.isnan(out.costs[2])
    assert out.fits[0].success and out.fits[1].success and out.best_index in (0, 1)
    monkeypatch.setattr(identify._NestedGroup, "__call__", real)
    here = identify.fit_multistart(start, ts, data, **kw)
    _fits_equal(allclose, out.fits[:2], here.fits[:2])


def test_multistart_errors(run):
    start, ts, data, sigma = run
    with pytest.raises(ValueError, match="at least one start"):
        identify.fit_multistart(start, ts, data, params=PARAMS, starts=[], sigma=sigma)
    with pytest.raises(ValueError, match=r"starts\[0\] names \['mass'\]"):
        identify.fit_multistart(start, ts, data, params=PARAMS, starts=[{"mass": 2.0}])
    with pytest.raises(ValueError, match="group_size must be a positive integer"):
        identify.fit_multistart(start, ts, data, params=PARAMS, starts=STARTS, group_size=0)


def _double(x):
    if x == 3:
        raise ValueError("three is poisoned")
    return 2 * x


def test_map_shared_reports_failed_tasks_and_ships_fn_once():
    got = dict(InProcessExecutor().map_shared(_double, [1, 2, 3, 4]))
    assert [got[i] for i in (0, 1, 3)] == [2, 4, 8]
    assert isinstance(got[2], ChunkFailed) and "three is poisoned" in got[2].message
    # Unpickled twice in one process (two tasks reaching one worker): one shared object,
    # so a jitted function inside it would be compiled once.
    from jaxslip.simulation.executors import _SharedTask

    blob = pickle.dumps(_SharedTask(identify._NestedGroup(None, None, 1, "fwd"), [0, 1]))
    assert pickle.loads(blob).fn is pickle.loads(blob).fn


@pytest.mark.slow
def test_screening_candidates_through_dask_threads(run, allclose):
    """The candidate fits of a screening round as Dask tasks (an in-process cluster of
    two threads): the same ranking and numbers as the vmapped round here."""
    pytest.importorskip("distributed")
    from jaxslip.identification import diagnosis as diagnose
    from jaxslip.vehicles import effects

    start, ts, data, sigma = run
    cands = [effects.RollingResistance(), effects.ViscousBearingFriction()]
    kw = dict(sigma=sigma, params=["curve.mu_peak"], candidates=cands, config=CFG,
              max_steps=30)  # fmt: skip
    here = diagnose.screen_effects(start, ts, data, **kw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        with DaskExecutor("local", n_workers=2, processes=False) as ex:
            there = diagnose.screen_effects(start, ts, data, executor=ex, **kw)
    assert [c.effect for c in there.candidates] == [c.effect for c in here.candidates]
    for a, b in zip(there.candidates, here.candidates, strict=True):
        assert a.bic == pytest.approx(b.bic, rel=1e-9, abs=1e-6)
        assert allclose(_arrays(a.values), _arrays(b.values), rtol=1e-8, atol=1e-12)


@pytest.mark.slow
def test_multistart_in_two_processes_matches(run, allclose):
    """Spawned worker processes (the shared problem pickled once per worker)."""
    start, ts, data, sigma = run
    kw = dict(params=PARAMS, starts=STARTS, sigma=sigma, config=CFG)
    here = identify.fit_multistart(start, ts, data, **kw)
    out = identify.fit_multistart(start, ts, data, executor=ProcessExecutor(2), **kw)
    _fits_equal(allclose, out.fits, here.fits, rtol=1e-8)
