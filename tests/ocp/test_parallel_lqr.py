"""ocp.parallel_lqr: the associative-scan LQR equals the Riccati recursion."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax.ocp import lqr
from vlwip_jax.ocp.box_qp import unconstrained_qp
from vlwip_jax.ocp.lqr import LinearModel, QuadraticModel
from vlwip_jax.ocp.parallel_lqr import parallel_lqr


def _riccati_numpy(A, B, c, lx, lu, lxx, luu, lux, vx, vxx):
    """The textbook recursion with defects, in NumPy, knot by knot."""
    N = A.shape[0]
    K, k, S, s = [None] * N, [None] * N, [None] * (N + 1), [None] * (N + 1)
    S[N], s[N] = vxx, vx
    for t in range(N - 1, -1, -1):
        g = s[t + 1] + S[t + 1] @ c[t]  # the value's gradient at the defect
        Qx, Qu = lx[t] + A[t].T @ g, lu[t] + B[t].T @ g
        Qxx = lxx[t] + A[t].T @ S[t + 1] @ A[t]
        Quu = luu[t] + B[t].T @ S[t + 1] @ B[t]
        Qux = lux[t] + B[t].T @ S[t + 1] @ A[t]
        K[t], k[t] = -np.linalg.solve(Quu, Qux), -np.linalg.solve(Quu, Qu)
        s[t] = Qx + K[t].T @ Quu @ k[t] + K[t].T @ Qu + Qux.T @ k[t]
        S[t] = Qxx + K[t].T @ Quu @ K[t] + K[t].T @ Qux + Qux.T @ K[t]
    return np.array(K), np.array(k), np.array(s), np.array(S)


def _problem(N, n, m, seed):
    r = np.random.default_rng(seed)

    def spd(count, d):
        M = r.standard_normal((count, d, d))
        return M @ np.swapaxes(M, 1, 2) + d * np.eye(d)

    A = np.eye(n) + 0.05 * r.standard_normal((N, n, n))
    B = 0.1 * r.standard_normal((N, n, m))
    c = 0.01 * r.standard_normal((N, n))
    quad = (r.standard_normal((N, n)), r.standard_normal((N, m)), spd(N, n), spd(N, m),
            0.1 * r.standard_normal((N, m, n)), r.standard_normal(n), spd(1, n)[0])
    return A, B, c, quad


@pytest.mark.parametrize("N, n, m", [(1, 2, 1), (7, 4, 2),
                                     pytest.param(21, 6, 2, marks=pytest.mark.slow)])
def test_parallel_lqr_equals_the_recursion_with_defects(N, n, m):
    A, B, c, quad = _problem(N, n, m, seed=N)
    K, k, s, S = _riccati_numpy(A, B, c, *quad)
    res = jax.jit(parallel_lqr)(LinearModel(jnp.asarray(A), jnp.asarray(B)),
                                QuadraticModel(*map(jnp.asarray, quad)), jnp.asarray(c))
    assert res.K.shape == (N, m, n) and res.kff.shape == (N, m) and res.vxx.shape == (N + 1, n, n)
    np.testing.assert_allclose(res.K, K, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(res.kff, k, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(res.vxx, S, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(res.vx, s, rtol=1e-9, atol=1e-9)


def test_parallel_lqr_equals_the_package_recursion_without_bounds():
    A, B, _, quad = _problem(8, 6, 2, seed=3)
    lin, q = LinearModel(jnp.asarray(A), jnp.asarray(B)), QuadraticModel(*map(jnp.asarray, quad))
    free = jnp.full((8, 2), jnp.inf)
    seq = jax.jit(lambda lin, q: lqr.riccati_recursion(lin, q, -free, free, 0.0,
                                                       unconstrained_qp))(lin, q)
    par = jax.jit(parallel_lqr)(lin, q)
    np.testing.assert_allclose(par.K, seq.K, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(par.kff, seq.kff, rtol=1e-9, atol=1e-12)
