"""The Riccati recursion of (i)LQR with a box on the controls: one step, one scan.

Along a trajectory with dynamics Jacobians ``A_k`` (n, n), ``B_k`` (n, m) and
cost derivatives ``l_x, l_u, l_xx, l_uu, l_ux``, the quadratic value function
``V_k(dx) = V_x^T dx + dx^T V_xx dx / 2`` goes backwards from ``V_N = l_f``.
:func:`riccati_step` is one knot: the action-value terms, the control step of
the box QP ``min_du du^T (Q_uu + rho I) du / 2 + Q_u^T du`` over
``lower <= du <= upper`` (the QP solver is an argument, any of
:mod:`vlwip_jax.ocp.box_qp`), the feedback gain on the free controls, and
``V_k``. :func:`riccati_recursion` scans it over the horizon. The full iLQR
(:mod:`~vlwip_jax.ocp.ilqr`) and the real-time iteration
(:mod:`~vlwip_jax.ocp.realtime`) both run it.

The small products are written as broadcast-and-sum: at these sizes a CPU
dot call costs more than its arithmetic.
"""

from __future__ import annotations

from typing import Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
from jax import lax

from vlwip_jax.ocp.box_qp import BoxQPResult, solve_small

__all__ = ["LinearModel", "QuadraticModel", "ValueFunction", "BackwardPassResult",
           "BoxQPSolver", "riccati_step", "riccati_recursion"]

BoxQPSolver = Callable[..., BoxQPResult]
"""``(H (m, m), g (m,), lower (m,), upper (m,), x_init (m,)) -> BoxQPResult``."""


class LinearModel(NamedTuple):
    """Dynamics Jacobians along a trajectory: ``A`` (N, n, n), ``B`` (N, n, m)."""

    A: jax.Array
    B: jax.Array


class QuadraticModel(NamedTuple):
    """Cost derivatives along a trajectory.

    Stage terms ``lx`` (N, n), ``lu`` (N, m), ``lxx`` (N, n, n), ``luu``
    (N, m, m), ``lux`` (N, m, n); terminal ``vx`` (n,), ``vxx`` (n, n).
    """

    lx: jax.Array
    lu: jax.Array
    lxx: jax.Array
    luu: jax.Array
    lux: jax.Array
    vx: jax.Array
    vxx: jax.Array


class ValueFunction(NamedTuple):
    """Quadratic value function at a knot: gradient ``vx`` (n,), Hessian ``vxx`` (n, n)."""

    vx: jax.Array
    vxx: jax.Array


class BackwardPassResult(NamedTuple):
    """The control law ``du_k = kff_k + K_k dx_k``: ``K`` (N, m, n) gains (zero
    rows on clamped controls), ``kff`` (N, m) feed-forward steps, expected-decrease
    terms ``dv1 = sum kff^T Q_u`` and ``dv2 = sum kff^T Q_uu kff / 2`` (the model
    predicts ``dJ(alpha) = alpha dv1 + alpha^2 dv2``), ``ok`` () bool (every box
    QP well posed) and ``hess_scale`` () = mean ``|diag Q_uu|`` (the curvature
    scale the regularisation is compared with). :func:`riccati_step` returns
    one knot's: no leading ``N``, the sums and means over that knot only."""

    K: jax.Array
    kff: jax.Array
    dv1: jax.Array
    dv2: jax.Array
    ok: jax.Array
    hess_scale: jax.Array


def _mm(a, b):
    """``a @ b`` for small matrices as a broadcast-and-sum."""
    return jnp.sum(a[:, :, None] * b[None, :, :], axis=1)


def _mv(a, v):
    """``a @ v`` for a small matrix and vector as a broadcast-and-sum."""
    return jnp.sum(a * v[None, :], axis=1)


def riccati_step(value: ValueFunction, A, B, lx, lu, lxx, luu, lux, lower, upper,
                 k_warm, reg, qp: BoxQPSolver) -> tuple[ValueFunction, BackwardPassResult]:
    """``V_{k+1} -> (V_k, control law at k)``.

    ``Q_x = l_x + A^T V_x``, ``Q_u = l_u + B^T V_x``, ``Q_xx = l_xx + A^T V_xx A``,
    ``Q_uu = l_uu + B^T V_xx B``, ``Q_ux = l_ux + B^T V_xx A``; ``kff`` solves
    the box QP with Hessian ``Q_uu + reg I`` and step bounds ``lower``,
    ``upper`` (m,) by ``qp`` (warm-started from ``k_warm`` (m,));
    ``K = -(Q_uu + reg I)_ff^-1 Q_ux,f`` on the free rows, 0 on the clamped;
    ``V_x = Q_x + K^T Q_uu kff + K^T Q_u + Q_ux^T kff``,
    ``V_xx = Q_xx + K^T Q_uu K + K^T Q_ux + Q_ux^T K``.
    """
    vx, vxx = value
    eye_m = jnp.eye(luu.shape[0], dtype=luu.dtype)
    qx = lx + _mv(A.T, vx)
    qu = lu + _mv(B.T, vx)
    vxx_a = _mm(vxx, A)
    qxx = lxx + _mm(A.T, vxx_a)
    quu = luu + _mm(B.T, _mm(vxx, B))
    qux = lux + _mm(B.T, vxx_a)
    quu = 0.5 * (quu + quu.T)
    h = quu + reg * eye_m
    kff, free, ok = qp(h, qu, lower, upper, k_warm)
    h_free = jnp.where(free[:, None] & free[None, :], h, eye_m)
    K = -solve_small(h_free, jnp.where(free[:, None], qux, 0.0))
    K = jnp.where(free[:, None], K, 0.0)
    # K^T (Q_uu K + Q_ux): one product fewer than the sum of the docstring's terms
    vx_new = qx + _mv(K.T, _mv(quu, kff) + qu) + _mv(qux.T, kff)
    vxx_new = qxx + _mm(K.T, _mm(quu, K) + qux) + _mm(qux.T, K)
    vxx_new = 0.5 * (vxx_new + vxx_new.T)
    step = BackwardPassResult(K, kff, kff @ qu, 0.5 * kff @ _mv(quu, kff), ok,
                              jnp.mean(jnp.abs(jnp.diag(quu))))
    return ValueFunction(vx_new, vxx_new), step


def riccati_recursion(lin: LinearModel, quad: QuadraticModel, lower: jax.Array,
                      upper: jax.Array, reg, qp: BoxQPSolver,
                      k_warm: Optional[jax.Array] = None) -> BackwardPassResult:
    """:func:`riccati_step` from ``V_N = (quad.vx, quad.vxx)`` back to knot 0.

    ``lower``, ``upper`` (N, m): bounds on the control *step* ``du_k`` (the
    box minus the current controls); ``k_warm`` (N, m): the QP's warm start
    (default zeros); ``reg`` (): regularisation added to ``Q_uu``.
    """
    if k_warm is None:
        k_warm = jnp.zeros_like(lower)

    def step(carry, inp):
        value, ok = carry
        A, B, lx, lu, lxx, luu, lux, lo, hi, kw = inp
        value, knot = riccati_step(value, A, B, lx, lu, lxx, luu, lux, lo, hi, kw, reg, qp)
        return (value, ok & knot.ok), knot

    inputs = (lin.A, lin.B, quad.lx, quad.lu, quad.lxx, quad.luu, quad.lux, lower, upper, k_warm)
    (_, ok), knots = lax.scan(step, (ValueFunction(quad.vx, quad.vxx), jnp.asarray(True)),
                              inputs, reverse=True)
    return BackwardPassResult(knots.K, knots.kff, jnp.sum(knots.dv1), jnp.sum(knots.dv2), ok,
                              jnp.mean(knots.hess_scale))
