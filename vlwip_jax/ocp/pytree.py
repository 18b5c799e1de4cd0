"""Small pytree helpers shared by the solvers."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

__all__ = ["all_finite", "tree_max", "tie", "discardable"]


def all_finite(tree) -> jax.Array:
    """``()`` bool: every element of every leaf is finite."""
    leaves = jax.tree_util.tree_leaves(tree)
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))


def tree_max(tree) -> jax.Array:
    """``()`` the largest element over all leaves, ``0`` for empty leaves
    (NaN propagates)."""
    leaves = jax.tree_util.tree_leaves(tree)
    return jnp.max(jnp.stack([jnp.max(x, initial=0.0) for x in leaves]))


def tie(tree, ref):
    """``tree`` unchanged in value, but every leaf made to depend on ``ref``.

    Under ``vmap`` a ``while_loop`` whose initial carry is partly unbatched
    is re-batched until the carry's batched-ness is stable, and every
    re-batching re-batches the nested loops inside: with five nested loops
    that multiplies the lowering time. Starting every carry leaf batched
    whenever ``ref`` is avoids it (a no-op outside ``vmap``)."""
    ref = jnp.asarray(ref)
    false = jnp.isnan(jnp.sum(ref)) & False

    def f(x):
        x = jnp.asarray(x)
        if x.dtype == jnp.bool_:
            return x | false
        return x + false.astype(x.dtype)

    return jax.tree_util.tree_map(f, tree)


def discardable(f):
    """``f`` (a function of arrays/pytrees to a pytree) as a *candidate* that
    a caller may select or discard: the same values, and the same reverse-mode
    derivative, except that a zero output cotangent -- a candidate the
    caller did not select -- gives exactly zero input cotangents, whatever
    non-finite values ``f`` met on the way.

    A line search that rolls out several step sizes and keeps the best needs
    it: a rejected trial whose rollout diverged (finite states, then ``inf``,
    then ``nan``) is discarded by ``where``/indexing, so its output cotangent
    is zero, but the reverse pass still multiplies that zero by the trial's
    infinite Jacobians, ``0 * inf = nan``, and the NaN reaches everything the
    trial was computed from (the weights under ``jax.grad``). Values closed
    over by ``f`` are hoisted (``jax.closure_convert``) and differentiated
    too. Reverse mode only (a ``custom_vjp``)."""

    def call(*args):
        g, consts = jax.closure_convert(f, *args)
        return _guarded(g, *args, *consts)

    return call


@functools.partial(jax.custom_vjp, nondiff_argnums=(0,))
def _guarded(g, *args):
    return g(*args)


def _guarded_fwd(g, *args):
    return jax.vjp(g, *args)


def _guarded_bwd(g, vjp, ct):
    used = jnp.asarray(False)
    for leaf in jax.tree_util.tree_leaves(ct):
        if jnp.issubdtype(leaf.dtype, jnp.inexact):
            used = used | jnp.any(leaf != 0)
    grads = vjp(ct)

    def zero_unless_used(x):
        if not jnp.issubdtype(x.dtype, jnp.inexact):
            return x  # float0: an integer or boolean input
        return jnp.where(used, x, jnp.zeros_like(x))

    return jax.tree_util.tree_map(zero_unless_used, grads)


_guarded.defvjp(_guarded_fwd, _guarded_bwd)
