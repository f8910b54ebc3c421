"""The loader's parametric optimisation (jaxslip.identification.loader_opt): the objective's
gradients against central finite differences and between forward and reverse mode, a few optimiser
steps lowering it without recompiling, and bad input refused by name."""

import dataclasses

import equinox as eqx
import jax
import numpy as np
import pytest

from jaxslip import float64_mode
from jaxslip.identification.loader_opt import loader_objective, optimise_loader, ride_too_short
from jaxslip.simulation import integrate as simulation
from jaxslip.simulation.integrate import SolverConfig

pytestmark = pytest.mark.usefixtures("release_compiled_programs")

# A short, coarse ride (an explicit solver compiles fast): level to x = 1.5 m, fully rough
# from 1.7 m, so the last third of 1 s at 15 km/h is on the class-E road.
TINY = dict(
    speed_kmh=15.0,
    road_class="E",
    seeds=[0],
    num_waves=8,
    fade_in=0.2,
    start=1.5,
    t1=1.0,
    n_save=13,
)
FORWARD = SolverConfig(solver="Tsit5", rtol=1e-10, atol=1e-12, max_steps=100_000, adjoint="forward")


def test_ride_too_short_says_how_long_it_must_be():
    assert ride_too_short(1.0, 15.0, 1.5, 0.2) is None
    msg = ride_too_short(0.5, 15.0, 1.5, 0.2)
    assert "t1 = 0.5 s is too short" in msg and "at least 0.76 s" in msg
    with pytest.raises(ValueError, match="too short"):
        loader_objective(("c2",), **{**TINY, "t1": 0.5})
    # A searched speed lowers the bar: the slowest speed decides.
    with pytest.raises(ValueError, match="at 5 km/h"):
        optimise_loader({"speed_kmh": (5.0, 20.0)}, steps=1, **TINY)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"bounds": {"tire": (1.0, 2.0)}}, "unknown: \\['tire'\\]"),
        ({"bounds": {"c2": (2.0e6, 1.0e6)}}, "lower < upper"),
        ({"bounds": {"c2": (1.0e6, 2.0e6)}, "initial": {"c2": 3.0e6}}, "strictly inside"),
        ({"bounds": {"c2": (1.0e6, 2.0e6)}, "weights": {"noise": 1.0}}, "allowed: acc"),
        ({"bounds": {"c2": (1.0e6, 2.0e6)}, "weights": {"acc": -1.0}}, "'acc'.*>= 0"),
        ({"bounds": {"c2": (1.0e6, 2.0e6)}, "gradient": "central"}, "'reverse' or 'forward'"),
    ],
)
def test_bad_input_is_refused_by_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        optimise_loader(steps=1, **TINY, **kwargs)


@pytest.mark.slow
def test_objective_gradient_matches_finite_differences_and_reverse_mode():
    names = ("c2", "delta")
    obj = loader_objective(names, config=FORWARD, **TINY)
    p = np.array([1.383e6, 0.2])
    with float64_mode():
        loss, (parts, _, ok, n_rough) = eqx.filter_jit(lambda o, q: o(q))(obj, p)
        assert bool(np.all(ok)) and int(n_rough[0]) >= 3
        assert np.isfinite(float(loss)) and float(parts["rms_seat_acc"]) > 0.1
        value = eqx.filter_jit(lambda o, q: o(q)[0])
        g_fwd = np.asarray(eqx.filter_jit(lambda o, q: jax.jacfwd(lambda r: o(r)[0])(q))(obj, p))
        h = 1e-4 * p
        fd = [
            (float(value(obj, p + h[i] * e)) - float(value(obj, p - h[i] * e))) / (2 * h[i])
            for i, e in enumerate(np.eye(2))
        ]
        np.testing.assert_allclose(g_fwd, fd, rtol=2e-3)
        # Reverse mode differentiates the same discrete solve; it agrees to the solver's
        # step-control noise (2.5e-6 seen).
        reverse = dataclasses.replace(FORWARD, adjoint="recursive_checkpoint")
        obj_r = loader_objective(names, config=reverse, **TINY)
        g_rev = np.asarray(eqx.filter_jit(lambda o, q: jax.grad(lambda r: o(r)[0])(q))(obj_r, p))
    np.testing.assert_allclose(g_rev, g_fwd, rtol=2e-5)


@pytest.mark.slow
def test_steps_lower_the_objective_and_a_second_run_does_not_recompile():
    config = dataclasses.replace(FORWARD, rtol=1e-6, atol=1e-8)
    common = dict(steps=3, learning_rate=0.3, gradient="forward", config=config, **TINY)
    seen = []
    res = optimise_loader(
        {"c2": (5.0e5, 2.5e6), "delta": (0.05, 0.6)},
        callback=lambda k, loss, p: seen.append((k, loss, p)),
        **common,
    )
    assert res.success and res.status == "max_steps"
    losses = res.history["loss"]
    assert len(losses) == 3 and [s[0] for s in seen] == [0, 1, 2]
    assert losses[-1] < losses[0]
    assert res.loss == pytest.approx(losses.min()) and res.loss < res.initial_loss
    assert 5.0e5 < res.params["c2"] < 2.5e6 and 0.05 < res.params["delta"] < 0.6
    assert res.initial_params == {"c2": 1.383e6, "delta": 0.2}
    # Other start values and another road of the same shape: the same compiled program.
    before = simulation.TRACE_COUNTS["simulate_batch"]
    res2 = optimise_loader(
        {"c2": (5.0e5, 2.5e6), "delta": (0.05, 0.6)},
        initial={"c2": 1.0e6},
        **{**common, "seeds": [3], "steps": 1},
    )
    assert simulation.TRACE_COUNTS["simulate_batch"] == before
    assert res2.initial_params["c2"] == 1.0e6 and np.isfinite(res2.loss)


def test_rides_as_a_dataset_carry_units_and_the_rides_coordinates():
    import types

    from jaxslip.identification.loader_opt import ride_models

    batch = ride_models([10.0, 20.0], [0.0], "D", [0], smooth=True)  # 4 rides, nothing solved
    n, nt = len(batch.index), 5
    names = type(batch.models).state_names
    sol = types.SimpleNamespace(
        ts=np.tile(np.linspace(0.0, 1.0, nt), (n, 1)),
        ys=np.zeros((n, nt, len(names))),
        result_codes=lambda: np.zeros(n, dtype=np.int8),
    )
    ds = batch.to_xarray(sol, {"p2": np.ones((n, nt)), "forward_speed": np.ones((n, nt))})
    assert dict(ds.sizes) == {"ride": n, "time": nt}
    assert ds["p2"].attrs["units"] == "1" and ds["forward_speed"].attrs["units"] == "m/s"
    assert all(ds[s].attrs["units"] for s in names)  # every state with its unit
    assert list(ds["speed_kmh"].values) == [r["speed_kmh"] for r in batch.index]
    assert list(ds["realisation"].values) == [0, -1, 0, -1]
    assert ds["time"].attrs["units"] == "s" and ds["status"].dtype == np.int16


# ------------------------------------------------------------------ tables and statuses


def _four_rides():
    """Two speeds x one load x (road 0, the smooth road): 4 rides, nothing solved."""
    from jaxslip.identification.loader_opt import ride_models

    return ride_models([10.0, 20.0], [0.0], "D", [0], smooth=True)


def test_speed_table_averages_the_rough_rides_that_succeeded():
    from jaxslip.identification import loader_opt as LO

    batch = _four_rides()  # rides: (10, road 0), (10, smooth), (20, road 0), (20, smooth)
    rows = [
        {"ok": True, "liftoff_rear": 0.2, "liftoff_front": 0.0, "speed_ratio": 0.99},
        {"ok": True, "liftoff_rear": 0.0, "liftoff_front": 0.0, "speed_ratio": 1.0},
        {"ok": False, "liftoff_rear": 0.5, "liftoff_front": 0.1, "speed_ratio": 0.9},
        {"ok": True, "liftoff_rear": 0.0, "liftoff_front": 0.0, "speed_ratio": 1.0},
    ]
    table = LO.speed_table(batch, rows)
    # 20 km/h: its only rough ride failed, so no row; the smooth twin is never averaged.
    assert table == [{"speed_kmh": 10.0, "payload_kg": 0.0, "liftoff_rear": 0.2,
                      "liftoff_front": 0.0, "speed_loss_pct": pytest.approx(1.0),
                      "realisations": 1}]  # fmt: skip
    values, defs = LO.speed_table_metrics(table)
    assert values == {"liftoff_rear_10kmh_0kg": 0.2, "liftoff_front_10kmh_0kg": 0.0,
                      "speed_loss_pct_10kmh_0kg": pytest.approx(1.0)}  # fmt: skip
    assert set(defs) == set(values) and "%" in defs["speed_loss_pct_10kmh_0kg"]


def test_ride_status_names_the_failed_rides():
    import types

    from jaxslip.identification.loader_opt import ride_status

    def sol(codes):
        names = {0: "successful", 1: "max_steps_reached"}
        return types.SimpleNamespace(
            status_names=lambda: np.asarray([names[c] for c in codes], dtype=object),
            failures=lambda: [
                {"member": i, "result": names[c], "message": "too many steps"}
                for i, c in enumerate(codes)
                if c
            ],  # fmt: skip
            num_steps=np.asarray([10, 30, 20][: len(codes)]),
        )

    assert ride_status(sol([0, 0, 0])) == {
        "ok": True, "result": "successful", "message": "",
        "stats": {"num_steps_max": 30, "num_rides": 3},
    }  # fmt: skip
    st = ride_status(sol([0, 1, 1]))
    assert not st["ok"] and st["result"] == "max_steps_reached"
    assert st["message"] == ("ride 1: max_steps_reached (too many steps); "
                             "ride 2: max_steps_reached (too many steps)")  # fmt: skip


def test_ride_figures_from_the_dataset_are_the_arrays_figures():
    import types

    from jaxslip.plot import loader as draw

    batch = _four_rides()
    n, nt = len(batch.index), 5
    sol = types.SimpleNamespace(
        ts=np.tile(np.linspace(0.0, 1.0, nt), (n, 1)),
        ys=np.zeros((n, nt, len(type(batch.models).state_names))),
        result_codes=lambda: np.zeros(n, dtype=np.int8),
    )
    out = {f"p{i}": np.outer(np.arange(n) + i, np.ones(nt)) for i in (1, 2, 3, 4)}
    out["forward_speed"] = np.outer(np.arange(n) + 1.0, np.ones(nt))
    ds = batch.to_xarray(sol, out)
    fig = draw.ride_pressures(ds, batch, ["p2", "p4"], realisation=0, title="rear")
    assert fig.get_suptitle() == "rear" and len(fig.axes) == 2
    np.testing.assert_allclose(fig.axes[0].lines[1].get_ydata(), out["p2"][2])  # 20 km/h, road 0
    np.testing.assert_allclose(fig.axes[1].lines[0].get_xdata(), np.linspace(0.0, 1.0, nt))
    rows = [{"mean_speed_kmh": 3.6 * v} for v in (1.0, 2.0, 3.0, 8.0)]  # smooth twins: 2, 8
    fig = draw.ride_speed(ds, batch, rows, realisation=0)
    np.testing.assert_allclose(fig.axes[0].lines[0].get_ydata(), 1.0 / 2.0)
    np.testing.assert_allclose(fig.axes[0].lines[1].get_ydata(), 3.0 / 8.0)


# ------------------------------------------------------------------ before and after


def _result(initial, chosen, status="max_steps"):
    from jaxslip.identification.loader_opt import LoaderOptResult

    return LoaderOptResult(
        params=chosen, initial_params=initial, loss=1.0, initial_loss=2.0, parts={},
        initial_parts={}, history={"loss": np.array([2.0, 1.0])}, status=status,
        message="ran 2 evaluations", best_iteration=1,
    )  # fmt: skip


def test_optimisation_summary_is_plain_data():
    import json

    s = _result({"c2": 1.0e6}, {"c2": 2.0e6}).summary()
    assert s["loss_history"] == [2.0, 1.0] and s["params"] == {"c2": 2.0e6}
    assert s["status"] == "max_steps" and s["best_iteration"] == 1
    assert json.loads(json.dumps(s)) == s


@pytest.mark.slow
def test_compare_rides_rides_the_initial_and_the_chosen_machine():
    from jaxslip.identification import loader_opt as LO
    from jaxslip.simulation.integrate import simulate_batch

    ride = {k: TINY[k] for k in ("speed_kmh", "road_class", "seeds", "num_waves", "fade_in",
                                 "start", "t1", "n_save")}  # fmt: skip
    cmp = LO.compare_rides(_result({"c2": 1.383e6}, {"c2": 1.0e6, "ballast_x": -1.5}),
                           config=FORWARD, **ride)  # fmt: skip
    # The ride after, built and solved by hand: the same rows.
    batch = LO.ride_models(
        [15.0],
        [0.0],
        "E",
        [0],
        smooth=False,
        num_waves=8,
        fade_in=0.2,
        start=1.5,
        params={"c2": 1.0e6, "ballast_position": (-1.5, 0.0, 0.0)},
    )
    sol = simulate_batch(batch.models, t1=1.0, n_save=13, config=FORWARD)
    rows, out = LO.ride_metrics(batch, sol)
    assert cmp.rows["after"][0]["rms_seat_acc"] == pytest.approx(rows[0]["rms_seat_acc"], rel=1e-9)
    ds = cmp.dataset
    assert dict(ds.sizes) == {"ride": 1, "time": 13}
    np.testing.assert_allclose(ds["p2_after"].values, out["p2"], rtol=1e-9)
    assert ds["p2_before"].attrs["units"] == "1"
    assert ds["seat_acc_z_after"].attrs["units"] == "m/s^2"
    assert not np.allclose(ds["p2_before"].values, ds["p2_after"].values)  # softer, ballasted
    assert int(ds["status"].values[0]) == 0 and "speed_kmh" not in ds.coords
    assert cmp.rides_status["ok"] and cmp.status["result"] == "max_steps"
    values, _ = cmp.metrics()
    assert values["rms_seat_acc_after"] == pytest.approx(rows[0]["rms_seat_acc"], rel=1e-9)


def test_ride_comparison_status_and_figures():
    from jaxslip.identification.loader_opt import RIDE_METRICS, RideComparison

    def row(x):
        return {k: x for k in RIDE_METRICS}

    rows = {"before": [row(1.0), row(3.0)], "after": [row(0.5), row(1.5)]}  # two roads
    ok = {"ok": True, "result": "successful", "message": "", "stats": {"num_rides": 2}}
    bad = {"ok": False, "result": "max_steps_reached", "message": "ride 1: ...",
           "stats": {"num_rides": 2}}  # fmt: skip
    cmp = RideComparison(_result({}, {}), {}, rows, ok, None)
    assert cmp.status == {"ok": True, "result": "max_steps", "message": "ran 2 evaluations",
                          "stats": {"num_rides": 2}}  # fmt: skip
    values, defs = cmp.metrics()
    assert values["rms_seat_acc_before"] == 2.0 and values["min_p_rear_after"] == 1.0
    assert "speed_ratio_before" not in values and set(values) == set(defs)
    assert list(values)[: len(RIDE_METRICS) - 1] == [
        f"{k}_before" for k in RIDE_METRICS if k != "speed_ratio"
    ]  # all before, then all after: summary.json's order
    assert "before the optimisation" in defs["rms_seat_acc_before"]
    failed = RideComparison(_result({}, {}, status="failed"), {}, rows, ok, None)
    assert not failed.status["ok"] and failed.status["result"] == "failed"
    ride_failed = RideComparison(_result({}, {}), {}, rows, bad, None).status
    assert not ride_failed["ok"] and ride_failed["result"] == "max_steps_reached"
    assert ride_failed["message"] == "ride 1: ..."
