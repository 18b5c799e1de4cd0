"""The DARE by doubling (vlwip_jax.ocp.riccati): the fixed point of the
Riccati equation, the same as value iteration, and its derivative in ``Q``."""

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.ocp.riccati import dare


def _system(seed, n=4, m=2):
    """An open-loop unstable, controllable system and positive weights."""
    rng = np.random.default_rng(seed)
    A = np.eye(n) + 0.2 * rng.normal(size=(n, n))
    B = rng.normal(size=(n, m))
    Q = np.diag(rng.uniform(0.5, 2.0, n))
    R = np.diag(rng.uniform(0.1, 1.0, m))
    return A, B, Q, R


def _value_iteration(A, B, Q, R, steps=5000):
    P = Q.copy()
    for _ in range(steps):
        P = Q + A.T @ P @ A - A.T @ P @ B @ np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return P


def test_dare_is_the_riccati_fixed_point_and_value_iteration_limit():
    for seed in range(3):
        A, B, Q, R = _system(seed)
        assert np.max(np.abs(np.linalg.eigvals(A))) > 1  # the value iteration has work to do
        P = np.asarray(dare(*(jnp.asarray(a) for a in (A, B, Q, R))))
        residual = Q + A.T @ P @ A - A.T @ P @ B @ np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A) - P
        assert np.max(np.abs(residual)) < 1e-9 * np.max(np.abs(P))
        np.testing.assert_allclose(P, _value_iteration(A, B, Q, R), rtol=1e-9, atol=1e-9)
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        assert np.max(np.abs(np.linalg.eigvals(A - B @ K))) < 1  # the stabilising solution


def test_unweighted_uncoupled_state_keeps_a_zero_row():
    """A position that the cost does not see and that feeds nothing back
    (x+ = x + dt v): zero row and column, as in value iteration."""
    dt = 0.1
    A = np.array([[1.0, dt], [0.0, 1.0]])
    B = np.array([[0.0], [dt]])
    P = np.asarray(dare(jnp.asarray(A), jnp.asarray(B), jnp.diag(jnp.array([0.0, 1.0])),
                        jnp.eye(1)))
    np.testing.assert_allclose(P[0], 0.0, atol=1e-12)
    assert P[1, 1] > 0


def test_derivative_in_q_matches_central_differences():
    A, B, Q, R = (jnp.asarray(a) for a in _system(4))
    dq = jnp.diag(jnp.array([1.0, -0.5, 0.3, 2.0]))

    def f(s):
        return dare(A, B, Q + s * dq, R)

    _, jvp = jax.jvp(f, (0.0,), (1.0,))
    h = 1e-5
    fd = (f(h) - f(-h)) / (2 * h)
    np.testing.assert_allclose(np.asarray(jvp), np.asarray(fd), rtol=1e-6, atol=1e-8)
    g = jax.grad(lambda s: jnp.sum(f(s)))(0.0)
    np.testing.assert_allclose(float(g), float(jnp.sum(jvp)), rtol=1e-10)
