"""The real-time iteration's pieces (vlwip_jax.ocp.realtime)."""

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.ocp.ilqr import box_qp
from vlwip_jax.ocp.realtime import box_qp_enumerate


def test_box_qp_enumeration_equals_projected_newton():
    rng = np.random.default_rng(2)
    enum, ref_qp = jax.jit(box_qp_enumerate), jax.jit(box_qp)
    for _ in range(30):
        A = rng.normal(size=(2, 2))
        H = jnp.asarray(A @ A.T + 0.1 * np.eye(2))
        g = jnp.asarray(rng.normal(size=2) * 3)
        lo, hi = jnp.asarray([-1.0, -0.5]), jnp.asarray([1.0, 0.7])
        x, free, ok = enum(H, g, lo, hi)
        ref = ref_qp(H, g, lo, hi, jnp.zeros(2))
        assert bool(ok)
        np.testing.assert_allclose(x, ref.x, atol=1e-8)
        np.testing.assert_array_equal(free, ref.free)
    _, _, ok = enum(-H, g, lo, hi)
    assert not bool(ok)
