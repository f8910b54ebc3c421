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
