"""Small pytree helpers shared by the solvers."""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["all_finite", "tree_max", "tie"]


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
