"""The LQR backward pass in parallel over time: an associative scan.

The sequential Riccati recursion (:mod:`~vlwip_jax.ocp.lqr`) runs ``N``
dependent steps of a dozen small operations each; on a CPU each operation
costs a fixed dispatch time far above its arithmetic at these sizes, and on a
GPU the steps cannot use the device's width. Särkkä and García-Fernández
("Temporal parallelization of dynamic programming and linear quadratic
control", IEEE TAC 2023) write the value functions as an associative
combination of per-knot elements, so an associative scan
(:func:`jax.lax.associative_scan`) forms all ``N`` of them in ``O(log N)``
levels of operations batched over the knots.

Problem (the conventions of :mod:`~vlwip_jax.ocp.lqr`): minimise
``sum_k lx^T dx + lu^T du + dx^T lxx dx / 2 + du^T luu du / 2 + du^T lux dx``
plus ``vx^T dx_N + dx_N^T vxx dx_N / 2`` subject to ``dx_{k+1} = A dx + B du
+ c`` (``c`` the defects, zero for a rollout). The cross and linear control
terms are removed by ``du = dv - luu^-1 (lux dx + lu)``; the elements are then
those of the paper's Lemma for a cost ``x^T J x / 2 - eta^T x`` per knot and
the control weight ``luu``. No control bounds: the box QP of the sequential
pass does not decompose this way (bounds go into the augmented Lagrangian's
rows when this pass is used).
"""

from __future__ import annotations

from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
from jax import lax

from vlwip_jax.ocp.lqr import LinearModel, QuadraticModel

__all__ = ["ParallelLQRResult", "parallel_lqr"]


class ParallelLQRResult(NamedTuple):
    """The control law ``du_k = kff_k + K_k dx_k``: ``K`` (N, m, n), ``kff``
    (N, m); the value functions ``V_k(dx) = vx_k^T dx + dx^T vxx_k dx / 2``
    at every knot, ``vx`` (N+1, n), ``vxx`` (N+1, n, n)."""

    K: jax.Array
    kff: jax.Array
    vx: jax.Array
    vxx: jax.Array


class _Element(NamedTuple):
    # the conditional value function of a stretch of knots (the paper's
    # A, b, C, eta, J), batched over a leading axis
    A: jax.Array
    b: jax.Array
    C: jax.Array
    eta: jax.Array
    J: jax.Array


def _tr(x):
    return jnp.swapaxes(x, -1, -2)


def _combine(i: _Element, j: _Element) -> _Element:
    """``i`` (earlier) then ``j`` (later), batched."""
    eye = jnp.eye(i.A.shape[-1], dtype=i.A.dtype)
    # (I + C_i J_j)^-1 and its transpose's counterpart (I + J_j C_i)^-1
    W = jnp.linalg.inv(eye + i.C @ j.J)
    AjW = j.A @ W
    A = AjW @ i.A
    b = (AjW @ (i.b + (i.C @ j.eta[..., None])[..., 0])[..., None])[..., 0] + j.b
    C = AjW @ i.C @ _tr(j.A) + j.C
    Wt = _tr(W)  # (I + J_j C_i)^-1 = ((I + C_i J_j)^-1)^T for symmetric C, J
    AiWt = _tr(i.A) @ Wt
    eta = (AiWt @ (j.eta - (j.J @ i.b[..., None])[..., 0])[..., None])[..., 0] + i.eta
    J = AiWt @ j.J @ i.A + i.J
    return _Element(A, b, C, eta, 0.5 * (J + _tr(J)))


def parallel_lqr(lin: LinearModel, quad: QuadraticModel,
                 c: Optional[jax.Array] = None) -> ParallelLQRResult:
    """The unconstrained LQR solution of ``(lin, quad)`` with defects ``c``
    (N, n) (default zero), by an associative scan over the knots.

    ``quad.luu`` must be positive definite at every knot (add the
    regularisation before). Same gains and value functions as the sequential
    recursion to rounding; ``O(log N)`` sequential levels instead of ``N``.
    """
    A, B = lin.A, lin.B
    N, n = A.shape[0], A.shape[-1]
    c = jnp.zeros((N, n), A.dtype) if c is None else c
    R = 0.5 * (quad.luu + _tr(quad.luu))
    Rinv_M = jnp.linalg.solve(R, quad.lux)  # (N, m, n)
    Rinv_r = jnp.linalg.solve(R, quad.lu[..., None])[..., 0]  # (N, m)
    # du = dv - R^-1 (M dx + r): dynamics and cost in (dx, dv), no cross term
    A_bar = A - B @ Rinv_M
    c_bar = c - (B @ Rinv_r[..., None])[..., 0]
    Q_bar = quad.lxx - _tr(quad.lux) @ Rinv_M
    q_bar = quad.lx - (_tr(quad.lux) @ Rinv_r[..., None])[..., 0]
    C = B @ jnp.linalg.solve(R, _tr(B))
    elems = _Element(A_bar, c_bar, 0.5 * (C + _tr(C)), -q_bar, 0.5 * (Q_bar + _tr(Q_bar)))
    last = _Element(jnp.zeros((1, n, n), A.dtype), jnp.zeros((1, n), A.dtype),
                    jnp.zeros((1, n, n), A.dtype), -quad.vx[None], quad.vxx[None])
    elems = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), elems, last)
    # suffix combinations e_k x e_{k+1} x ... x e_N: scan the reversed sequence
    # with the arguments swapped (the accumulated one is the later stretch)
    flipped = jax.tree_util.tree_map(lambda a: a[::-1], elems)
    suffix = lax.associative_scan(lambda later, earlier: _combine(earlier, later), flipped)
    suffix = jax.tree_util.tree_map(lambda a: a[::-1], suffix)
    vxx, vx = suffix.J, -suffix.eta  # (N+1, n, n), (N+1, n)
    S, s = vxx[1:], vx[1:]
    BtS = _tr(B) @ S
    H = R + BtS @ B
    K_v = -jnp.linalg.solve(H, BtS @ A_bar)
    k_v = -jnp.linalg.solve(H, (_tr(B) @ ((S @ c_bar[..., None])[..., 0] + s)[..., None]))[..., 0]
    return ParallelLQRResult(K_v - Rinv_M, k_v - Rinv_r, vx, vxx)
