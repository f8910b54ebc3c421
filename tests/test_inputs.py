"""Input signals (``jaxslip.vehicles.inputs``): values at known times, interpolation against NumPy,
smoothness against the reported breakpoints, and validation."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxslip.vehicles.inputs import SIGNALS, Constant, Sampled, Step, Trapezoid

TS = np.array([0.0, 0.5, 1.2, 2.0, 3.0])
VS = np.array([0.0, 1.0, -1.0, 2.0, 0.5])


def test_constant():
    c = Constant(2.5)
    np.testing.assert_array_equal(c(jnp.array([-1.0, 0.0, 7.0])), 2.5)
    assert c.breakpoints().shape == (0,)
    assert float(jax.grad(lambda t: c(t))(1.0)) == 0.0


def test_step():
    s = Step(t_step=1.0, before=2.0, after=5.0)
    np.testing.assert_array_equal(s(jnp.array([-3.0, 0.999, 1.0, 1.001, 9.0])), [2, 2, 5, 5, 5])
    np.testing.assert_array_equal(s.breakpoints(), [1.0])
    default = Step()
    assert float(default(-0.1)) == 0.0 and float(default(0.0)) == 1.0


def test_trapezoid_values_and_breakpoints():
    tr = Trapezoid(peak=2.0, t_start=0.5, t_rise=1.0, t_hold=2.0, t_fall=0.5, base=0.1)
    t = np.array([0.0, 0.5, 1.0, 1.5, 2.5, 3.5, 3.75, 4.0, 5.0])
    # Written out: base until 0.5, up to 2 by 1.5, held to 3.5, down to base by 4.
    expected = [0.1, 0.1, 0.1 + 0.5 * 1.9, 2.0, 2.0, 2.0, 0.1 + 0.5 * 1.9, 0.1, 0.1]
    np.testing.assert_allclose(tr(t), expected, rtol=1e-15)
    np.testing.assert_allclose(tr.breakpoints(), [0.5, 1.5, 3.5, 4.0])
    # Slopes of the ramps.
    assert float(jax.grad(tr)(1.0)) == pytest.approx(1.9)
    assert float(jax.grad(tr)(3.7)) == pytest.approx(-3.8)
    assert float(jax.grad(tr)(2.5)) == 0.0
    # No plateau: a triangle.
    tri = Trapezoid(peak=1.0, t_start=0.0, t_rise=1.0, t_hold=0.0, t_fall=2.0)
    np.testing.assert_allclose(tri(jnp.array([0.5, 1.0, 2.0, 3.0])), [0.5, 1.0, 0.5, 0.0])


def test_trapezoid_validation():
    with pytest.raises(ValueError, match="t_rise"):
        Trapezoid(t_rise=0.0)
    with pytest.raises(ValueError, match="t_fall"):
        Trapezoid(t_fall=-1.0)
    with pytest.raises(ValueError, match="t_hold"):
        Trapezoid(t_hold=-0.5)


def test_sampled_linear_equals_np_interp():
    s = Sampled(TS, VS)
    t = np.linspace(-1.0, 4.0, 1001)
    np.testing.assert_allclose(s(t), np.interp(t, TS, VS), rtol=1e-14, atol=1e-15)
    np.testing.assert_array_equal(s.breakpoints(), TS)
    # Gradient w.r.t. the samples is the interpolation weights.
    g = jax.grad(lambda v: Sampled(TS, v)(0.85))(jnp.asarray(VS))
    np.testing.assert_allclose(g, [0, 0.5, 0.5, 0, 0], atol=1e-15)


def test_sampled_cubic_passes_through_samples_and_is_c1():
    s = Sampled(TS, VS, method="cubic")
    np.testing.assert_allclose(s(TS), VS, atol=1e-14)
    ds = jax.grad(s)
    d = 1e-9
    for t in TS[1:-1]:
        assert float(ds(t - d)) == pytest.approx(float(ds(t + d)), rel=1e-6, abs=1e-6)
    # Held constant outside the samples.
    np.testing.assert_allclose(s(jnp.array([-5.0, 10.0])), [VS[0], VS[-1]])
    # Not simply linear: the cubic differs from np.interp between samples.
    mid = 0.5 * (TS[1:] + TS[:-1])
    assert np.max(np.abs(np.asarray(s(mid)) - np.interp(mid, TS, VS))) > 1e-2
    # Under jit and vmap over a batch of sample values.
    batch = eqx.filter_vmap(lambda v: Sampled(jnp.asarray(TS), v, method="cubic"))(
        jnp.stack([jnp.asarray(VS), 2 * jnp.asarray(VS)])
    )
    out = eqx.filter_jit(eqx.filter_vmap(lambda m: m(jnp.asarray(TS))))(batch)
    np.testing.assert_allclose(out, np.stack([VS, 2 * VS]), atol=1e-13)


SIGNAL_CASES = [
    Constant(1.0),
    Step(t_step=1.3, before=-1.0, after=2.0),
    Trapezoid(peak=2.0, t_start=0.5, t_rise=1.0, t_hold=0.75, t_fall=0.5),
    Sampled(TS, VS),
    Sampled(TS, VS, method="cubic"),
]


@pytest.mark.parametrize("sig", SIGNAL_CASES, ids=lambda s: f"{type(s).__name__}")
def test_signal_is_c1_away_from_its_breakpoints(sig):
    """Value or slope jumps only at reported breakpoints (the solver steps onto them)."""
    # A grid, plus every time where one of these signals could have a corner (samples,
    # trapezoid corners, step), so that an unreported kink is probed exactly.
    corners = np.concatenate([TS, [0.5, 1.5, 2.25, 2.75, 1.3]])
    t = np.concatenate([np.linspace(-0.73, 4.21, 400), corners])
    d = 1e-7
    f = jax.jit(jax.vmap(sig))
    df = jax.jit(jax.vmap(jax.grad(sig)))
    jumps = (np.abs(np.asarray(f(t + d) - f(t - d))) > 1e-5) | (
        np.abs(np.asarray(df(t + d) - df(t - d))) > 1e-4
    )
    # Also probe exactly at each breakpoint: each reported one should be a real kink or jump.
    bps = np.asarray(sig.breakpoints())
    near = np.array([np.any(np.abs(bps - x) < 0.02) for x in t]) if bps.size else np.zeros(t.size)
    assert not np.any(jumps & ~near.astype(bool)), t[jumps & ~near.astype(bool)]
    kinks = np.concatenate([t, bps])
    probe = np.abs(np.asarray(df(kinks + 1e-9) - df(kinks - 1e-9))) > 1e-4
    probe |= np.abs(np.asarray(f(kinks + 1e-9) - f(kinks - 1e-9))) > 1e-6
    for b in bps:
        i = t.size + int(np.nonzero(bps == b)[0][0])
        assert probe[i], f"breakpoint {b} is not a kink"


def test_sampled_validation():
    with pytest.raises(ValueError, match="strictly increasing"):
        Sampled(np.array([0.0, 1.0, 1.0, 2.0]), np.zeros(4))
    with pytest.raises(ValueError, match="strictly increasing"):
        Sampled(np.array([0.0, 2.0, 1.0]), np.zeros(3))
    with pytest.raises(ValueError, match=r"shapes \(5,\) and \(4,\)"):
        Sampled(TS, VS[:4])
    with pytest.raises(ValueError, match="equal length"):
        Sampled(np.array([0.0]), np.array([1.0]))
    with pytest.raises(ValueError, match="equal length"):
        Sampled(np.zeros((2, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="finite"):
        Sampled(TS, np.array([0.0, np.nan, 0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="method"):
        Sampled(TS, VS, method="quadratic")


def test_signal_registry():
    assert SIGNALS["trapezoid"] is Trapezoid
    assert set(SIGNALS.names()) == {"constant", "step", "trapezoid", "sampled"}
    with pytest.raises(KeyError, match="allowed: constant, sampled, step, trapezoid"):
        SIGNALS["ramp"]
