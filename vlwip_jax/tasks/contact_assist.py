"""The contact-implicit jump's planning-only assist: a virtual floor under
the wheel over the terrain's feature, an upward force on the wheel centre
that the planner pays for in its cost (contact-invariant optimisation,
Mordatch et al. 2012). Not physics: the annealing walk prices it up until the
plan stays off it, then removes it (:mod:`vlwip_jax.tasks.contact_jump`)."""

from __future__ import annotations

from typing import NamedTuple

import jax

from vlwip_jax.model.state import S

__all__ = ["AssistData", "assist_window", "assist_force"]


class AssistData(NamedTuple):
    """The planning-only assist of
    :func:`~vlwip_jax.tasks.contact_jump.contact_jump_assist_problem` (a
    pytree): a virtual floor under the wheel over the terrain's feature, an
    upward force on the wheel centre (:func:`assist_force`)

        ``F = gain w(x) s softplus((k p - c zd) / s) sigmoid(p / delta)``,
        ``p = height - z`` (how far the wheel centre is below the floor),

    ``w`` a smooth window that is 1 over ``[start, end]`` [m] (logistic edges
    of ``width`` [m]), stiffness ``k`` [N/m], damping ``c`` [N s/m], ``s`` =
    ``softness`` [N], ``delta`` [m]; priced in the stage cost at ``dt price
    (F / scale)^2`` (``F`` at the knot). Not physics: the walk raises
    ``price`` until the plan stays off it, then drops it (``gain = 0``: no
    force, no price)."""

    start: jax.Array
    end: jax.Array
    width: jax.Array
    height: jax.Array
    stiffness: jax.Array
    damping: jax.Array
    softness: jax.Array
    delta: jax.Array
    price: jax.Array
    scale: jax.Array
    gain: jax.Array


def assist_window(assist: AssistData, x: jax.Array) -> jax.Array:
    """``w(x)`` in [0, 1] of the wheel-centre position ``x`` [m]."""
    return (jax.nn.sigmoid((x - assist.start) / assist.width)
            * jax.nn.sigmoid((assist.end - x) / assist.width))


def assist_force(assist: AssistData, q: jax.Array, qd: jax.Array) -> jax.Array:
    """The virtual floor's upward force ``F`` () [N] on the wheel centre at
    ``q, qd`` (5,) each (:class:`AssistData`)."""
    pen = assist.height - q[S.z]
    push = assist.softness * jax.nn.softplus(
        (assist.stiffness * pen - assist.damping * qd[S.z]) / assist.softness)
    return (assist.gain * assist_window(assist, q[S.x]) * push
            * jax.nn.sigmoid(pen / assist.delta))
