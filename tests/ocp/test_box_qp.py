"""Box QPs (vlwip_jax.ocp.box_qp): projected Newton and closed-form enumeration
against a brute force over the active sets and against each other."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax.ocp import box_qp as qp

box_qp = jax.jit(qp.box_qp)
box_qp_enumerate = jax.jit(qp.box_qp_enumerate)


def brute_force(H, g, lo, hi):
    """Every active set (each component free, at its lower or upper bound):
    the best feasible restricted minimiser (numpy)."""
    m = g.shape[0]
    best, best_val = None, np.inf
    for sides in itertools.product((-1, 0, 1), repeat=m):
        x = np.zeros(m)
        free = [i for i in range(m) if sides[i] == 0]
        fix = [i for i in range(m) if sides[i] != 0]
        if any(not np.isfinite(hi[i]) for i in fix if sides[i] == 1):
            continue
        for i in fix:
            x[i] = lo[i] if sides[i] < 0 else hi[i]
        if free:
            rhs = g[free] + H[np.ix_(free, fix)] @ x[fix]
            x[free] = -np.linalg.solve(H[np.ix_(free, free)], rhs)
        if np.all(x >= lo - 1e-12) and np.all(x <= hi + 1e-12):
            val = 0.5 * x @ H @ x + g @ x
            if val < best_val:
                best, best_val = x, val
    return best


@pytest.mark.parametrize("seed", range(5))
def test_box_qp_matches_enumeration(seed):
    """Projected Newton (and the closed form) vs brute force over all 3^m
    active sets (m = 3)."""
    rng = np.random.default_rng(seed)
    m = 3
    M = rng.normal(size=(m, m))
    H = M @ M.T + 0.1 * np.eye(m)
    g = 3 * rng.normal(size=m)
    lo, hi = -np.ones(m), np.array([1.0, 0.5, np.inf])
    best = brute_force(H, g, lo, hi)
    res = box_qp(jnp.asarray(H), jnp.asarray(g), jnp.asarray(lo), jnp.asarray(hi),
                 jnp.zeros(m))
    assert bool(res.ok)
    np.testing.assert_allclose(res.x, best, atol=1e-10)
    closed = box_qp_enumerate(jnp.asarray(H), jnp.asarray(g), jnp.asarray(lo), jnp.asarray(hi))
    assert bool(closed.ok)
    np.testing.assert_allclose(closed.x, best, atol=1e-10)


def test_box_qp_reports_indefinite_hessian():
    H = jnp.diag(jnp.array([1.0, -1.0, 2.0]))
    res = box_qp(H, jnp.ones(3), -jnp.ones(3) * jnp.inf, jnp.ones(3) * jnp.inf, jnp.zeros(3))
    assert not bool(res.ok)
    assert not bool(box_qp_enumerate(H, jnp.ones(3), -jnp.ones(3), jnp.ones(3)).ok)


def test_box_qp_enumeration_equals_projected_newton():
    rng = np.random.default_rng(2)
    for _ in range(30):
        A = rng.normal(size=(2, 2))
        H = jnp.asarray(A @ A.T + 0.1 * np.eye(2))
        g = jnp.asarray(rng.normal(size=2) * 3)
        lo, hi = jnp.asarray([-1.0, -0.5]), jnp.asarray([1.0, 0.7])
        x, free, ok = box_qp_enumerate(H, g, lo, hi)
        ref = box_qp(H, g, lo, hi, jnp.zeros(2))
        assert bool(ok)
        np.testing.assert_allclose(x, ref.x, atol=1e-8)
        np.testing.assert_array_equal(free, ref.free)
    _, _, ok = box_qp_enumerate(-H, g, lo, hi)
    assert not bool(ok)


def test_unconstrained_qp_and_solve_small():
    rng = np.random.default_rng(3)
    for m in (1, 2, 3):
        A = rng.normal(size=(m, m))
        H = jnp.asarray(A @ A.T + 0.1 * np.eye(m))
        g = jnp.asarray(rng.normal(size=m))
        res = qp.unconstrained_qp(H, g)
        assert bool(res.ok) and bool(jnp.all(res.free))
        np.testing.assert_allclose(res.x, -np.linalg.solve(H, g), rtol=1e-10)
        b = jnp.asarray(rng.normal(size=(m, 4)))
        np.testing.assert_allclose(qp.solve_small(H, b), np.linalg.solve(H, b), rtol=1e-10)
    assert not bool(qp.unconstrained_qp(-jnp.eye(2), jnp.ones(2)).ok)
