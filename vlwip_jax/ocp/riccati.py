"""The discrete algebraic Riccati equation, differentiable in its weights.

:func:`dare` solves ``P = Q + A^T P A - A^T P B (R + B^T P B)^{-1} B^T P A``
by the structure-preserving doubling algorithm (Chu, Fan, Lin, Wang 2004):
iteration ``k`` holds the Riccati value iteration's ``P`` over a horizon of
``2^k`` steps, so a fixed, small number of iterations (no
data-dependent loop) converges quadratically; every operation is a linear
solve, so ``jax.grad``/``jax.jvp`` through it give the derivative of ``P``
w.r.t. ``A, B, Q, R``. An MPC's LQR terminal cost built from weights that
are data (and tuned by gradient) uses it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["dare"]


def dare(A: jax.Array, B: jax.Array, Q: jax.Array, R: jax.Array,
         iterations: int = 20) -> jax.Array:
    """``P`` (n, n) of the DARE for ``x+ = A x + B u``, stage cost ``x^T Q x
    + u^T R u`` (``A`` (n, n), ``B`` (n, m), ``Q`` (n, n) >= 0, ``R`` (m, m)
    > 0). ``iterations`` (static) doubling steps: the value iteration over
    ``2^iterations`` steps (20: a million). A state the cost does not see and
    the dynamics do not feed back (e.g. a position in a speed-tracking cost)
    keeps a zero row and column, as in value iteration; if ``(A, B)`` is not
    stabilisable the result is not finite."""
    n = A.shape[0]
    eye = jnp.eye(n, dtype=A.dtype)
    G = B @ jnp.linalg.solve(R, B.T)

    def step(_, c):
        Ak, Gk, Hk = c
        M = eye + Gk @ Hk
        MA = jnp.linalg.solve(M, Ak)
        MG = jnp.linalg.solve(M, Gk)
        An = Ak @ MA
        Gn = Gk + Ak @ MG @ Ak.T
        Hn = Hk + Ak.T @ Hk @ MA
        return An, 0.5 * (Gn + Gn.T), 0.5 * (Hn + Hn.T)

    _, _, P = jax.lax.fori_loop(0, int(iterations), step, (A, 0.5 * (G + G.T), 0.5 * (Q + Q.T)))
    return P
