"""Box-constrained QPs ``min_x 0.5 x^T H x + g^T x`` s.t. ``lower <= x <= upper``.

The control step of every Riccati step (:mod:`vlwip_jax.ocp.lqr`) is such a
QP, with ``H = Q_uu + rho I`` (m, m). All solvers here share one signature,
``(H, g, lower, upper, x_init) -> BoxQPResult``, so that the recursion takes
any of them:

* :func:`box_qp`: projected Newton (any ``m``, iterative, warm-started);
* :func:`box_qp_enumerate`: exact in closed form by enumerating the ``3^m``
  faces of the box (small ``m``; no loop, a fixed cost);
* :func:`unconstrained_qp`: no box (one Cholesky).

:func:`solve_small` is ``A^-1 b`` for the small matrices of these QPs.
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.scipy.linalg import cho_solve

from vlwip_jax.ocp.pytree import tie

__all__ = ["BoxQPResult", "box_qp", "box_qp_enumerate", "unconstrained_qp", "solve_small"]


class BoxQPResult(NamedTuple):
    """Solution of a box QP: ``x`` (m,), ``free`` (m,) bool (not clamped at the
    solution), ``ok`` () bool (the Hessian's free block is positive definite
    and the result is finite)."""

    x: jax.Array
    free: jax.Array
    ok: jax.Array


def solve_small(A: jax.Array, b: jax.Array) -> jax.Array:
    """``A^-1 b`` for a small square ``A`` (m, m) and ``b`` (m,) or (m, k):
    explicit inverse for ``m <= 2`` (on a CPU a LAPACK call costs more than
    the arithmetic at these sizes), ``jnp.linalg.solve`` otherwise."""
    m = A.shape[0]
    if m == 1:
        return b / A[0, 0]
    if m == 2:
        det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
        inv = jnp.stack([jnp.stack([A[1, 1], -A[0, 1]]), jnp.stack([-A[1, 0], A[0, 0]])]) / det
        return inv @ b
    return jnp.linalg.solve(A, b)


def box_qp(H: jax.Array, g: jax.Array, lower: jax.Array, upper: jax.Array,
           x_init: jax.Array, max_iterations: int = 30, min_grad: float = 1e-12,
           min_rel_improve: float = 1e-14) -> BoxQPResult:
    """Projected Newton (Tassa et al. 2014, Alg. 3; Bertsekas 1982).

    At each iterate the clamped set is the bounds where the gradient pushes
    outward (and every component with ``lower == upper``); a Newton step on
    the free block (Cholesky) is followed by an Armijo search along the
    projected arc, from ``x_init`` (m,) clipped into the box. Exact once the
    active set is identified (finitely many iterations for a positive-definite
    ``H``). ``ok`` is False if the free block of ``H`` is not positive
    definite. Bounds may be infinite.
    """
    m = g.shape[0]
    eye = jnp.eye(m, dtype=H.dtype)
    fixed = lower >= upper
    steps = 0.6 ** jnp.arange(40, dtype=H.dtype)

    def value(x):
        return x @ g + 0.5 * x @ (H @ x)

    def clamped_set(x):
        grad = g + H @ x
        clamped = fixed | ((x <= lower) & (grad > 0)) | ((x >= upper) & (grad < 0))
        return clamped, grad

    def factor(free):
        Hf = jnp.where(free[:, None] & free[None, :], H, eye)
        L = jnp.linalg.cholesky(Hf)
        return L, jnp.all(jnp.isfinite(L))

    def body(state):
        x, v, it, _, stop_next, _, _ = state
        clamped, grad = clamped_set(x)
        free = ~clamped
        L, chol_ok = factor(free)
        rhs = jnp.where(free, g + H @ jnp.where(clamped, x, 0.0), 0.0)
        x_free = -cho_solve((L, True), rhs)
        search = jnp.where(free, x_free - x, 0.0)
        sdotg = search @ grad
        gnorm = jnp.linalg.norm(jnp.where(free, grad, 0.0))
        # Stop *before* moving, so that the free set always belongs to the final x.
        stop = (stop_next | jnp.all(clamped) | (gnorm < min_grad) | ~(sdotg < 0)
                | ~chol_ok | (it >= max_iterations - 1))
        cand = jnp.clip(x[None] + steps[:, None] * search[None], lower, upper)
        vals = jax.vmap(value)(cand)
        good = (vals - v) <= 0.1 * steps * sdotg
        any_good = jnp.any(good)
        idx = jnp.argmax(good)
        take = ~stop & any_good
        x_new = jnp.where(take, cand[idx], x)
        v_new = jnp.where(take, vals[idx], v)
        small = (v - v_new) <= min_rel_improve * jnp.abs(v_new)
        return x_new, v_new, it + 1, stop, ~any_good | small, free, chol_ok

    def cond(state):
        return ~state[3]

    x0 = jnp.clip(x_init, lower, upper)
    init = (x0, value(x0), 0, False, False, jnp.ones(m, bool), jnp.asarray(False))
    x, _, _, _, _, free, ok = lax.while_loop(cond, body, tie(init, g))
    return BoxQPResult(x, free, ok)


def box_qp_enumerate(H: jax.Array, g: jax.Array, lower: jax.Array, upper: jax.Array,
                     x_init: jax.Array | None = None) -> BoxQPResult:
    """Exact closed form for a positive-definite ``H`` and small ``m``.

    Every face of the box (each component free, at ``lower`` or at ``upper``:
    ``3^m`` faces) has a restricted minimiser in closed form; the best feasible
    one is the solution (every candidate is a feasible point, and the true
    minimiser is the restricted minimiser of its own face). No loops;
    ``x_init`` is not needed (accepted for the common signature). ``ok`` is
    False if ``H`` is not positive definite or the result is not finite.
    """
    del x_init
    m = g.shape[0]
    if m == 1:
        pd = H[0, 0] > 0
    elif m == 2:
        pd = (H[0, 0] > 0) & (H[0, 0] * H[1, 1] - H[0, 1] * H[1, 0] > 0)
    else:
        pd = jnp.all(jnp.linalg.eigvalsh(H) > 0)
    # the common case first: the unconstrained minimiser strictly inside the
    # box is the solution (and the all-free face, the first one enumerated)
    x_free = solve_small(H, -g)
    inside = pd & jnp.all((x_free > lower) & (x_free < upper) & jnp.isfinite(x_free))
    return lax.cond(inside, lambda: BoxQPResult(x_free, jnp.ones(m, bool), pd),
                    lambda: _enumerate_faces(H, g, lower, upper, pd))


def _enumerate_faces(H, g, lower, upper, pd) -> BoxQPResult:
    m = g.shape[0]
    codes = jnp.asarray(np.array(list(itertools.product((0, 1, 2), repeat=m))))  # (3^m, m)
    eye = jnp.eye(m, dtype=H.dtype)
    lo = jnp.where(jnp.isfinite(lower), lower, -1e300)
    hi = jnp.where(jnp.isfinite(upper), upper, 1e300)

    def candidate(code):
        free = code == 0
        xc = jnp.where(code == 1, lo, jnp.where(code == 2, hi, 0.0))
        Hm = jnp.where(free[:, None] & free[None, :], H, eye)
        rhs = jnp.where(free, -(g + H @ xc), xc)
        x = solve_small(Hm, rhs)
        feasible = jnp.all((x >= lo - 1e-12 * (1 + jnp.abs(lo)))
                           & (x <= hi + 1e-12 * (1 + jnp.abs(hi))))
        # a clamped component at an infinite bound is no candidate
        feasible = feasible & jnp.all(jnp.where(code == 1, jnp.isfinite(lower), True)) \
            & jnp.all(jnp.where(code == 2, jnp.isfinite(upper), True))
        x = jnp.clip(x, lo, hi)
        value = g @ x + 0.5 * x @ (H @ x)
        return x, free, jnp.where(feasible & jnp.isfinite(value), value, jnp.inf)

    xs, frees, values = jax.vmap(candidate)(codes)
    i = jnp.argmin(values)
    return BoxQPResult(xs[i], frees[i], pd & jnp.isfinite(values[i]))


def unconstrained_qp(H: jax.Array, g: jax.Array, lower=None, upper=None,
                     x_init=None) -> BoxQPResult:
    """``x = -H^-1 g`` by Cholesky, every component free; the bounds and
    ``x_init`` are ignored (accepted for the common signature)."""
    del lower, upper, x_init
    L = jnp.linalg.cholesky(H)
    ok = jnp.all(jnp.isfinite(L))
    return BoxQPResult(-cho_solve((L, True), g), jnp.ones(g.shape, bool), ok)
