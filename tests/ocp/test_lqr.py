"""The Riccati recursion (vlwip_jax.ocp.lqr): the textbook LQR gains, and the
same step whichever box QP solves it."""

import functools

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax import ocp
from vlwip_jax.ocp.box_qp import box_qp, box_qp_enumerate, unconstrained_qp
from vlwip_jax.ocp.lqr import ValueFunction, riccati_recursion, riccati_step

N, NX, NU = 40, 4, 2


def lq_problem(seed):
    rng = np.random.default_rng(seed)
    A = np.eye(NX) + 0.1 * rng.normal(size=(NX, NX))
    B = 0.1 * rng.normal(size=(NX, NU))
    Q = np.diag(rng.uniform(0.5, 2.0, NX))
    R = np.diag(rng.uniform(0.1, 1.0, NU))
    return A, B, Q, R, 10.0 * np.eye(NX), rng.normal(size=NX)


def lq_models(A, B, Q, R, Qf, x0):
    """Linear and quadratic models of ``x+ = A x + B u``, cost ``x^T Q x / 2 +
    u^T R u / 2``, terminal ``x^T Qf x / 2``, along the rollout of ``U = 0``."""
    dyn = lambda x, u, k, d: d[0] @ x + d[1] @ u  # noqa: E731
    cost = lambda x, u, k, d: 0.5 * x @ d[2] @ x + 0.5 * u @ d[3] @ u  # noqa: E731
    terminal = lambda x, d: 0.5 * x @ d[4] @ x  # noqa: E731
    data = tuple(jnp.asarray(a) for a in (A, B, Q, R, Qf))
    U = jnp.zeros((N, NU))
    X = ocp.rollout(dyn, jnp.asarray(x0), U, data)
    return ocp.linearize(dyn, X, U, data), ocp.quadratize(cost, terminal, X, U, data), X


def textbook_gains(A, B, Q, R, Qf):
    P, gains = Qf, []
    for _ in range(N):
        K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ A + A.T @ P @ B @ K
        gains.append(K)
    return np.array(gains[::-1]), P


def test_unbounded_recursion_gives_the_lqr_gains_and_optimal_step():
    A, B, Q, R, Qf, x0 = lq_problem(0)
    lin, quad, X = lq_models(A, B, Q, R, Qf, x0)
    inf = jnp.full((N, NU), jnp.inf)
    bp = riccati_recursion(lin, quad, -inf, inf, 0.0, unconstrained_qp)
    gains, P0 = textbook_gains(A, B, Q, R, Qf)
    assert bool(bp.ok)
    np.testing.assert_allclose(bp.K, gains, atol=1e-10)
    # from U = 0 the full step reaches the optimum: the decrease the model
    # predicts is the whole cost above the optimal x0^T P0 x0 / 2
    J0 = 0.5 * sum(x @ Q @ x for x in np.asarray(X[:-1])) + 0.5 * X[-1] @ Qf @ X[-1]
    np.testing.assert_allclose(-(bp.dv1 + bp.dv2), J0 - 0.5 * x0 @ P0 @ x0, rtol=1e-10)


def test_every_box_qp_gives_the_same_recursion():
    A, B, Q, R, Qf, x0 = lq_problem(1)
    lin, quad, _ = lq_models(A, B, Q, R, Qf, 0.05 * x0)
    inf = jnp.full((N, NU), jnp.inf)
    lo, hi = jnp.full((N, NU), -0.5), jnp.full((N, NU), 0.5)
    recursion = jax.jit(riccati_recursion, static_argnames="qp")
    free_ref = recursion(lin, quad, -inf, inf, 1e-3, unconstrained_qp)
    for qp in (box_qp, box_qp_enumerate):
        free = recursion(lin, quad, -inf, inf, 1e-3, qp)
        for a, b in zip(free, free_ref):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)
    newton = recursion(lin, quad, lo, hi, 1e-3, functools.partial(box_qp, max_iterations=50))
    closed = recursion(lin, quad, lo, hi, 1e-3, box_qp_enumerate)
    assert bool(newton.ok) and bool(closed.ok)
    kff = np.asarray(closed.kff)
    clamped = np.isclose(np.abs(kff), 0.5, rtol=0, atol=1e-12)
    assert clamped.any() and (~clamped).any()  # the box binds at some knots only
    for a, b in zip(newton, closed):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-10)
    assert np.all(np.asarray(closed.K)[clamped] == 0.0)  # clamped controls get no feedback
    assert np.all(np.abs(np.asarray(closed.K)[~clamped]) > 0.0)


def test_one_step_is_the_textbook_update():
    A, B, Q, R, Qf, _ = lq_problem(2)
    rng = np.random.default_rng(5)
    vx, lx, lu = rng.normal(size=NX), rng.normal(size=NX), rng.normal(size=NU)
    value, knot = riccati_step(ValueFunction(jnp.asarray(vx), jnp.asarray(Qf)), A, B, lx, lu,
                               Q, R, np.zeros((NU, NX)), -np.inf * np.ones(NU),
                               np.inf * np.ones(NU), np.zeros(NU), 0.0, unconstrained_qp)
    quu, qux = R + B.T @ Qf @ B, B.T @ Qf @ A
    qu, qx, qxx = lu + B.T @ vx, lx + A.T @ vx, Q + A.T @ Qf @ A
    K, kff = -np.linalg.solve(quu, qux), -np.linalg.solve(quu, qu)
    np.testing.assert_allclose(knot.K, K, rtol=1e-10)
    np.testing.assert_allclose(knot.kff, kff, rtol=1e-10)
    np.testing.assert_allclose(value.vxx, qxx - qux.T @ np.linalg.solve(quu, qux), rtol=1e-10)
    np.testing.assert_allclose(value.vx, qx + qux.T @ kff, rtol=1e-10)
    np.testing.assert_allclose(knot.dv1 + knot.dv2, -0.5 * qu @ np.linalg.solve(quu, qu),
                               rtol=1e-10)
