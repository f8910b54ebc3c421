"""vmap_skip_one: a batch of one runs the unbatched function, with the batch axis kept."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxslip._batching import vmap_skip_one


class Scaled(eqx.Module):
    gain: jax.Array
    name: str = eqx.field(static=True)

    def __call__(self, x):
        return {"y": self.gain * x, "label": self.name}


def _apply(m, x, shared):
    out = m(x)
    return out["y"] + shared, out["label"]


@pytest.mark.parametrize("batch", [1, 3])
def test_equals_filter_vmap(batch, allclose):
    m = Scaled(gain=jnp.arange(1.0, batch + 1.0), name="m")
    x = jnp.arange(batch * 2.0).reshape(batch, 2)
    shared = jnp.array([10.0, 20.0])
    axes = (eqx.if_array(0), 0, None)
    got = vmap_skip_one(_apply, axes)(m, x, shared)
    want = eqx.filter_vmap(_apply, in_axes=axes)(m, x, shared)
    assert allclose(got, want, rtol=0, atol=0)
    assert got[0].shape == (batch, 2) and got[1] == "m"


@pytest.mark.parametrize("batch", [1, 2])
def test_pytree_prefix_axes(batch, allclose):
    # As eqx.filter_vmap takes them: a prefix of the argument with 0 / None at its leaves
    # (the nested fit maps a problem's free-index and fixed-value fields only).
    m = Scaled(gain=jnp.arange(1.0, batch + 1.0), name="m")
    pair = (m, jnp.array([3.0, 4.0]))
    spec = (Scaled(gain=0, name="m"), None)
    x = jnp.arange(batch * 2.0).reshape(batch, 2)

    def f(p, x):
        return p[0](x)["y"] + p[1]

    got = vmap_skip_one(f, (spec, 0))(pair, x)
    want = eqx.filter_vmap(f, in_axes=(spec, 0))(pair, x)
    assert allclose(got, want, rtol=0, atol=0) and got.shape == (batch, 2)


def test_a_batch_of_one_is_not_batched():
    # A loop whose stopping test depends on the mapped value: vmapped, its test is
    # batched (one flag per member, the members stepped in lockstep under selects); a
    # batch of one skips that rewrite and keeps the plain loop with one flag.
    def f(x):
        return jax.lax.while_loop(lambda y: y.sum() < 10.0, lambda y: 2.0 * y, x)

    def flag_shape(batch):
        jaxpr = jax.make_jaxpr(vmap_skip_one(f, (0,)))(jnp.ones((batch, 2)))
        (loop,) = [e for e in jaxpr.eqns if e.primitive.name == "while"]
        return loop.params["cond_jaxpr"].out_avals[0].shape

    assert flag_shape(2) == (2,) and flag_shape(1) == ()
    out = jax.jit(vmap_skip_one(f, (0,)))(jnp.ones((1, 2)))
    np.testing.assert_array_equal(out, 8 * np.ones((1, 2)))


def test_mismatched_axes_are_refused():
    with pytest.raises(ValueError, match="in_axes has 1 entries for 2 arguments"):
        vmap_skip_one(lambda a, b: a, (0,))(jnp.ones(1), jnp.ones(1))
    with pytest.raises(ValueError, match="in_axes of 0 or None"):
        vmap_skip_one(lambda a: a, (1,))(jnp.ones((1, 1)))
