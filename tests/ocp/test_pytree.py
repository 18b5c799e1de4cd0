"""Pytree helpers (vlwip_jax.ocp.pytree): ``discardable`` keeps a selected
candidate's gradient and gives a discarded one's as exactly zero."""

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.ocp.pytree import discardable


def _best_of(w, guard):
    """The lowest finite of two candidates ``w s^(2^k)``-like growths: the
    one of rate 3 overflows (inf, then nan) and is discarded."""
    def grow(rate):
        def step(x, _):
            x = x * x * rate * w  # closes over w: hoisted and differentiated
            return x, None
        return jax.lax.scan(step, jnp.asarray(1.1), None, length=12)[0]

    f = discardable(grow) if guard else grow
    vals = jax.vmap(f)(jnp.asarray([0.95, 3.0]))
    i = jnp.argmin(jnp.where(jnp.isfinite(vals), vals, jnp.inf))
    return vals[i]


def test_a_discarded_candidate_gives_zero_not_nan():
    g_plain = jax.grad(_best_of)(1.0, False)
    g_safe = jax.grad(_best_of)(1.0, True)
    assert np.isnan(g_plain)  # the discarded overflow poisons the plain gradient
    h = 1e-7
    fd = (_best_of(1.0 + h, False) - _best_of(1.0 - h, False)) / (2 * h)
    assert float(fd) != 0.0
    np.testing.assert_allclose(g_safe, fd, rtol=1e-5)
    # batched (vmap over the closed-over weight) and jitted alike
    ws = jnp.asarray([1.0, 0.99])
    g_b = jax.jit(jax.vmap(lambda w: jax.grad(_best_of)(w, True)))(ws)
    np.testing.assert_allclose(g_b[0], g_safe, rtol=1e-12)
    assert np.all(np.isfinite(g_b))


def test_a_selected_candidate_keeps_its_exact_gradient():
    f = lambda x, y: jnp.sin(x) * y**2  # noqa: E731
    for fn in (f, discardable(f)):
        gx, gy = jax.grad(fn, argnums=(0, 1))(0.3, 2.0)
        np.testing.assert_allclose([gx, gy], [np.cos(0.3) * 4.0, np.sin(0.3) * 4.0], rtol=1e-14)
