"""Chunked, vmapped parameter sweeps into a resumable zarr store (jaxslip.sweep).

A 2 x 4 grid over (mu_peak, kp) of the model-based circle (Table I's closed loop, 2 s),
in chunks of 3 (so the last chunk holds 2 members and one padding copy), against a Python
loop of jaxslip.simulate + jaxslip.control.metrics.tracking_metrics per member.
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

import jaxslip as js
from jaxslip import Circle, ClosedLoop, ModelBased, OmniRobot, PiecewiseLinear
from jaxslip.control.metrics import tracking_metrics
from jaxslip.simulation.executors import AbstractExecutor, InProcessExecutor
from jaxslip.simulation.integrate import TRACE_COUNTS
from jaxslip.simulation.sweeps import Grid, MemberList, open_sweep

# Shared with test_omni_robot and test_analysis (one compiled closed-loop solve).
CONFIG = js.SolverConfig(solver="Rodas4", rtol=1e-9, atol=1e-11, max_steps=4096)
T1, N_SAVE, CHUNK = 2.0, 101, 3
GRID = {"mu_peak": [0.2, 0.8], "kp": [0.5, 1.0, 2.0, 4.0]}
METRICS = (
    "max_radial_error_m",
    "rms_tracking_error_m",
    "peak_abs_slip",
    "peak_abs_torque_Nm",
    "time_beyond_peak_s",
)


def build(p):
    kp = p["kp"]
    model = ClosedLoop(
        OmniRobot(curve=PiecewiseLinear(mu_peak=p["mu_peak"])),
        ModelBased(kp=kp, kv=2.0 * jnp.sqrt(kp)),
        Circle(radius=2.0, period=20.0),
    )
    return model, model.initial_state("rest")


def run_sweep(grid, **kw):
    kw = {
        "metrics": tracking_metrics,
        "t1": T1,
        "n_save": N_SAVE,
        "config": CONFIG,
        "chunk_size": CHUNK,
        "progress": False,
        **kw,
    }
    return js.sweep(build, grid, **kw)


_metrics = eqx.filter_jit(tracking_metrics)


def standalone(mu_peak, kp):
    """One member the ordinary way: simulate, then the metrics."""
    # NumPy scalars, not jnp.asarray(float) (weakly typed, which would recompile the solve).
    model, y0 = build({"mu_peak": np.float64(mu_peak), "kp": np.float64(kp)})
    sol = js.simulate(model, y0, t1=T1, n_save=N_SAVE, config=CONFIG)
    out = {k: float(v) for k, v in _metrics(model, sol).items()}
    return out, int(sol.result_codes()), int(sol.num_steps)


def member_index(ds, **params):
    mask = np.ones(ds.sizes["member"], dtype=bool)
    for k, v in params.items():
        mask &= ds[k].values == v
    (idx,) = np.nonzero(mask)
    assert idx.size == 1
    return int(idx[0])


class InterruptAfterFirstChunk(AbstractExecutor):
    """Runs the first chunk, then fails as a killed job would."""

    def map(self, task, chunks):
        for n, i in enumerate(chunks):
            if n == 1:
                raise RuntimeError("interrupted")
            yield i, task(i)


class Recording(InProcessExecutor):
    def __init__(self):
        self.chunks = []

    def map(self, task, chunks):
        for i, out in super().map(task, chunks):
            self.chunks.append(i)
            yield i, out


@pytest.fixture(scope="module")
def baseline():
    before = TRACE_COUNTS["sweep_chunk"]
    res = run_sweep(GRID)
    return res, TRACE_COUNTS["sweep_chunk"] - before


def test_sweep_equals_loop_of_simulate(baseline):
    res, _ = baseline
    ds = res.dataset
    assert ds.sizes == {"member": 8, "chunk": 3}
    assert res.complete and res.ok.all()
    np.testing.assert_array_equal(ds["mu_peak"], [0.2] * 4 + [0.8] * 4)  # first axis slowest
    np.testing.assert_array_equal(ds["kp"], GRID["kp"] * 2)
    for i in range(8):
        mu, kp = float(ds["mu_peak"][i]), float(ds["kp"][i])
        metrics, code, steps = standalone(mu, kp)
        assert code == 0 and int(ds["status"][i]) == 0
        # vmapped, rounding differs slightly, so the step sequences may differ by a step or two
        assert abs(int(ds["num_steps"][i]) - steps) <= 0.02 * steps
        for name in METRICS:
            np.testing.assert_allclose(
                ds[name].values[i],
                metrics[name],
                rtol=1e-9,
                atol=1e-12,
                err_msg=f"member {i} {name}",
            )
    # The grid spans real differences (mu_peak 0.2 slips past the peak, 0.8 does not).
    assert ds["time_beyond_peak_s"].values[:4].max() > 0 and ds["time_beyond_peak_s"][4:].max() == 0


def test_no_recompilation_across_chunks_or_for_new_values(baseline):
    res, traced = baseline
    assert traced == 1  # three chunks, the padded last one included: one trace
    before = TRACE_COUNTS["sweep_chunk"]
    other = run_sweep({"mu_peak": [0.3, 0.5], "kp": [0.7, 1.5, 2.5, 3.0]})
    assert TRACE_COUNTS["sweep_chunk"] == before
    assert other.complete and other.ok.all()
    # New values really were used: spot-check one member against its own solve.
    i = member_index(other.dataset, mu_peak=0.5, kp=2.5)
    metrics, _, _ = standalone(0.5, 2.5)
    np.testing.assert_allclose(
        other.dataset["max_radial_error_m"].values[i], metrics["max_radial_error_m"], rtol=1e-9
    )


def test_resume_computes_only_the_remaining_chunks(baseline, tmp_path):
    res, _ = baseline
    store = tmp_path / "sweep.zarr"
    with pytest.raises(RuntimeError, match="interrupted"):
        run_sweep(GRID, store=store, executor=InterruptAfterFirstChunk())
    partial = open_sweep(store)
    np.testing.assert_array_equal(partial["done"], [True, False, False])
    np.testing.assert_array_equal(partial["status"], [0, 0, 0, -1, -1, -1, -1, -1])
    assert np.isnan(partial["max_radial_error_m"].values[3:]).all()
    for name in METRICS:
        np.testing.assert_array_equal(partial[name].values[:3], res.dataset[name].values[:3])

    before = TRACE_COUNTS["sweep_chunk"]
    rec = Recording()
    resumed = run_sweep(GRID, store=store, executor=rec)
    assert rec.chunks == [1, 2]
    assert resumed.complete and resumed.store == store
    for name in (*METRICS, "status", "num_steps"):
        np.testing.assert_array_equal(resumed.dataset[name].values, res.dataset[name].values)
    # The store on disk holds the same, and a third run has nothing left to do.
    np.testing.assert_array_equal(
        open_sweep(store)["max_radial_error_m"], res.dataset["max_radial_error_m"]
    )
    rec = Recording()
    again = run_sweep(GRID, store=store, executor=rec)
    assert rec.chunks == [] and again.complete
    assert TRACE_COUNTS["sweep_chunk"] == before
    # Opened as a user would (xarray's defaults): consolidated metadata, a member index.
    import warnings

    import xarray as xr

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = xr.open_zarr(store)
    assert "member" in ds.indexes
    np.testing.assert_array_equal(ds["member"].values, np.arange(8))
    np.testing.assert_array_equal(
        ds.sel(member=5)["max_radial_error_m"], res.dataset["max_radial_error_m"].values[5]
    )


def test_a_different_sweep_on_the_same_store_raises(tmp_path):
    store = tmp_path / "one.zarr"
    one = MemberList.from_dict({"mu_peak": [0.8], "kp": [2.0]})
    run_sweep(one, store=store)
    run_sweep(one, store=store)  # the same sweep: resumes (nothing to do)
    for grid, kw in [
        (MemberList.from_dict({"mu_peak": [0.8], "kp": [3.0]}), {}),
        (GRID, {}),
        (one, {"chunk_size": 2}),
        (one, {"t1": 1.5}),
        (one, {"fingerprint": {"experiment": "other"}}),
    ]:
        with pytest.raises(ValueError, match="holds a different sweep"):
            run_sweep(grid, store=store, **kw)


def test_failed_member_is_flagged_and_the_others_are_unaffected(baseline):
    """kp = -1 makes kv = 2 sqrt(kp) NaN inside the traced builder (the controller's checks
    cannot see traced values), so that member's solve cannot take a step."""
    res, _ = baseline
    bad = run_sweep({"mu_peak": [0.2, 0.8], "kp": [0.5, -1.0, 2.0, 4.0]})
    ds = bad.dataset
    assert bad.complete
    np.testing.assert_array_equal(bad.ok, [True, False, True, True, True, False, True, True])
    failures = bad.failures()
    assert [f["member"] for f in failures] == [1, 5]
    assert [f["params"] for f in failures] == [
        {"mu_peak": 0.2, "kp": -1.0},
        {"mu_peak": 0.8, "kp": -1.0},
    ]
    assert all(f["result"] == "max_steps_reached" for f in failures)
    assert int(ds["num_steps"][1]) == CONFIG.max_steps
    for name in METRICS:  # no metric of a failed member is presented as a number
        assert np.isnan(ds[name].values[[1, 5]]).all(), name
    for i in (0, 2, 3, 4, 6, 7):  # same parameters as the baseline's members
        for name in METRICS:
            np.testing.assert_allclose(
                ds[name].values[i], res.dataset[name].values[i], rtol=1e-12, atol=0
            )
        assert abs(int(ds["num_steps"][i]) - int(res.dataset["num_steps"][i])) <= 0.02 * int(
            res.dataset["num_steps"][i]
        )


def test_to_grid_dims_and_coordinates(baseline):
    res, _ = baseline
    da = res.to_grid("max_radial_error_m")
    assert da.dims == ("mu_peak", "kp") and da.shape == (2, 4)
    np.testing.assert_array_equal(da["mu_peak"], GRID["mu_peak"])
    np.testing.assert_array_equal(da["kp"], GRID["kp"])
    for mu in GRID["mu_peak"]:
        for kp in GRID["kp"]:
            i = member_index(res.dataset, mu_peak=mu, kp=kp)
            assert float(da.sel(mu_peak=mu, kp=kp)) == res.dataset["max_radial_error_m"].values[i]
    status = res.to_grid("status")
    assert status.dims == ("mu_peak", "kp") and (status == 0).all()


def test_member_list_sweeps_zipped_members(baseline):
    res, _ = baseline
    members = MemberList.from_dict({"mu_peak": [0.8, 0.2, 0.8], "kp": [4.0, 1.0, 0.5]})
    assert members.size == 3 and members.shape == (3,) and members.names == ("mu_peak", "kp")
    before = TRACE_COUNTS["sweep_chunk"]
    out = run_sweep(members)
    assert TRACE_COUNTS["sweep_chunk"] == before  # same chunk shape: no recompilation
    ds = out.dataset
    assert ds.sizes == {"member": 3, "chunk": 1}
    np.testing.assert_array_equal(ds["kp"], [4.0, 1.0, 0.5])
    for i, (mu, kp) in enumerate(zip(ds["mu_peak"].values, ds["kp"].values, strict=True)):
        j = member_index(res.dataset, mu_peak=mu, kp=kp)
        for name in METRICS:
            np.testing.assert_allclose(
                ds[name].values[i], res.dataset[name].values[j], rtol=1e-12, atol=0
            )
    with pytest.raises(TypeError, match="MemberList"):
        out.to_grid("max_radial_error_m")


def test_chunk_members_one_at_a_time(baseline):
    """``SolverConfig.group_size=1`` solves a chunk's members one after another: the same
    metrics as the lockstep chunk; the store's fingerprint only names the field when set,
    so stores written before it existed still resume."""
    import dataclasses

    from jaxslip.simulation.sweeps import _solver_identity

    res, _ = baseline
    members = MemberList.from_dict({"mu_peak": [0.8, 0.2], "kp": [4.0, 1.0]})
    one = dataclasses.replace(CONFIG, group_size=1)
    ds = run_sweep(members, config=one).dataset
    for i, (mu, kp) in enumerate(zip(ds["mu_peak"].values, ds["kp"].values, strict=True)):
        j = member_index(res.dataset, mu_peak=mu, kp=kp)
        assert int(ds["status"][i]) == 0
        for name in METRICS:
            np.testing.assert_allclose(
                ds[name].values[i], res.dataset[name].values[j], rtol=1e-8, atol=1e-11
            )
    assert "group_size" not in _solver_identity(CONFIG)
    assert _solver_identity(one)["group_size"] == 1


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: MemberList.from_dict({"a": [1.0, 2.0], "b": [1.0]}), "one common length"),
        (lambda: MemberList.from_dict({"a": [[1.0, 2.0]]}), "1-D"),
        (lambda: MemberList.from_dict({}), "1-D"),
        (lambda: MemberList.from_dict({"a": [1.0, float("nan")]}), "'a' must be finite"),
        (lambda: Grid.from_dict({"a": []}), "'a' must be a non-empty 1-D"),
        (lambda: Grid.from_dict({"a": [[1.0]]}), "'a' must be a non-empty 1-D"),
        (lambda: Grid.from_dict({"a": [1.0, float("inf")]}), "'a' must be finite"),
        (lambda: Grid.from_dict({}), "at least one axis"),
        (lambda: run_sweep(GRID, chunk_size=0), "chunk_size"),
    ],
)
def test_bad_grids_raise(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_grid_members_are_in_c_order():
    g = Grid.from_dict({"a": [1.0, 2.0], "b": [10.0, 20.0, 30.0]})
    assert g.shape == (2, 3) and g.size == 6 and g.names == ("a", "b")
    m = g.members()
    np.testing.assert_array_equal(m["a"], [1, 1, 1, 2, 2, 2])
    np.testing.assert_array_equal(m["b"], [10, 20, 30, 10, 20, 30])
