"""Complementarity-free contact for the VL-WIP on a 1-D terrain profile.

A time-stepping contact model in the spirit of W. Jin, "Complementarity-free
multi-contact modeling and optimization for dexterous manipulation" (2024,
arXiv:2408.07855): the contact impulses of a step come in closed form from the
state, with no complementarity problem and no iterative solve.

In a step of length ``h`` with contact-free end velocity ``v*`` the exact
impulses solve the dual of the contact QP,

    min_{lam in cone}  1/2 lam^T A lam + lam^T b,   A = J M^-1 J^T,
    b = J v* + [phi / h, 0],

(``J`` stacks each contact's normal and tangential rows, ``phi`` the signed gap;
the ``phi / h`` term lets the step close an open gap but not more; an existing
penetration is corrected by a fraction ``erp`` per step). Jin replaces
``A`` by ``I / sigma``, one projected-gradient step from zero. With a scalar
``sigma`` the friction impulse of that step is ``2 sigma mu^2 v_t``: a viscous
friction, weak for small ``mu`` (the step is stable only for
``sigma lambda_max(A) < 2``, so ``sigma`` cannot be raised), and the wheel
creeps by centimetres per second under traction. Here the preconditioner is
each contact's own 2 x 2 block ``A_kk`` instead, which a 2-D cone lets us
invert exactly in closed form:

1. stick: ``p = -A_kk^-1 b_k``; kept if it lies in the cone ``|p_t| <= mu p_n``;
2. else slide: ``lam_t = s mu lam_n`` with ``s = sign(p_t)``, and ``lam_n`` from
   the normal row, ``lam_n = -b_n / (A_nn + s mu A_nt)``;
3. the normal impulse is made unilateral with a softplus (width
   ``ContactParams.smoothing``, a velocity), so make/break is smooth.

The contacts (wheel, support wheels, two end stops) are visited once each, in
a fixed order, each seeing the velocity left by the ones before (one sweep of
block Gauss-Seidel). Each visit minimises the dual exactly over its block, so
the sweep never adds energy beyond the gap correction and is stable for any
set of active contacts, unlike Jin's scalar step; with a single contact it is
the exact solution: rolling without slip, Coulomb friction ``|lam_t| = mu lam_n``
when sliding.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["ContactParams", "DiscContact", "Impulses", "disc_contact", "disc_contacts", "impulses"]


class ContactParams(NamedTuple):
    """Parameters of the contact model (a pytree; differentiable).

    Attributes:
      smoothing: width of the softplus that makes the normal impulse
        unilateral, expressed as a velocity [m/s] (impulse times ``A_nn``).
        It smooths make/break for gradients; a contact that is open by a gap
        ``d`` still feels ``~exp(-d / (h smoothing))`` of an impulse, and one
        that carries a load ``F`` is biased by about ``smoothing exp(-F A_nn h
        / smoothing)``, negligible at rest. Default 0.01 m/s.
      erp: error reduction per step for an existing penetration [-]. An open
        gap enters as ``phi / h`` (the step may close it, not more); a
        penetration as ``erp * phi / h``: correcting it fully in one step
        would turn 3 mm of penetration into a 3 m/s bounce at h = 1 ms.
        Default 0.2 (a penetration decays by 20% per step).
    """

    smoothing: Any = 0.01
    erp: Any = 0.2


class DiscContact(NamedTuple):
    """Closest-point contact frame of a disc on a terrain profile.

    Attributes:
      gap: signed distance between disc and terrain [m] (negative: penetration).
      point: closest terrain point ``[x, h(x)]`` [m].
      normal: unit terrain normal at ``point``, pointing up (from the slope).
      tangent: unit tangent ``[n_z, -n_x]`` (towards +x on flat ground).
    """

    gap: jax.Array
    point: jax.Array
    normal: jax.Array
    tangent: jax.Array


# Closest-point search: a coarse grid over +/-1.25 radii around the centre, a
# fine grid over +/-1 coarse spacing around the best coarse point (sharp pit
# rims defeat Newton alone), then Newton steps. The grids are float64 NumPy
# whatever the setting at import: a jnp array made at import takes that
# moment's dtype, so a caller that enabled float64 after importing (the
# CLI's scoped ``enable_x64``) searched float32-rounded grids, and its plans
# differed from a script's with the same inputs.
with jax.enable_x64(True):
    _COARSE = np.asarray(jnp.linspace(-1.25, 1.25, 41))  # [radii]
    _FINE = np.asarray(jnp.linspace(-1.0, 1.0, 41))  # [coarse spacings]
_NEWTON_STEPS = 3


def disc_contact(terrain, center: jax.Array, radius, exclude=None) -> DiscContact:
    """Contact frame of a disc of ``radius`` [m] centred at ``center = [x, z]``
    [m] on ``terrain`` (any object with a scalar ``height(x)``).

    The closest terrain point minimises ``D(s) = (x - s)^2 + (z - h(s))^2``:
    the best point of a coarse and then a fine grid, then Newton steps on
    ``D'(s) = 0`` (each clamped to the fine spacing; a gradient step where
    ``D''`` is not positive). The normal comes from the slope ``h'(s)`` there.
    A fixed number of operations: no data-dependent loop. With ``exclude``
    (an x [m]), the search skips points within half a radius of it: this finds
    the second contact of a disc in a concave corner (pit floor and wall).
    Exact for profiles
    whose curvature radius exceeds the disc's near the contact; elsewhere
    (a sharp rim) within ~0.1 mm of a brute-force search.
    """
    x, z = center[0], center[1]
    h = terrain.height
    dh = jax.grad(h)
    d2h = jax.grad(dh)

    def best(candidates):
        dist2 = (candidates - x) ** 2 + (z - jax.vmap(h)(candidates)) ** 2
        return jax.lax.stop_gradient(candidates[jnp.argmin(dist2)])

    coarse_grid, fine_grid = jnp.asarray(_COARSE), jnp.asarray(_FINE)
    coarse_spacing = (coarse_grid[1] - coarse_grid[0]) * radius
    coarse = x + coarse_grid * radius
    if exclude is not None:  # a second contact, away from the first one
        far = jnp.abs(coarse - exclude) > 0.5 * radius
        coarse = jnp.where(far, coarse, coarse[jnp.argmax(far)])
    s = best(coarse)
    s = best(s + fine_grid * coarse_spacing)
    spacing = (fine_grid[1] - fine_grid[0]) * coarse_spacing

    def newton(s, _):
        hs, slope, curv = h(s), dh(s), d2h(s)
        grad = (s - x) - (z - hs) * slope
        hess = 1.0 + slope**2 - (z - hs) * curv
        step = jnp.where(hess > 1e-3, grad / jnp.where(hess > 1e-3, hess, 1.0), grad)
        return s - jnp.clip(step, -spacing, spacing), None

    s, _ = jax.lax.scan(newton, s, None, length=_NEWTON_STEPS)
    hs, slope = h(s), dh(s)
    inv_norm = jax.lax.rsqrt(1.0 + slope**2)
    normal = jnp.stack([-slope * inv_norm, inv_norm])
    tangent = jnp.stack([normal[1], -normal[0]])
    point = jnp.stack([s, hs])
    # Distance to the found point (an upper bound on the true distance if the
    # search fell short), signed by the side of the surface the centre is on.
    offset = center - point
    distance = jnp.sqrt(offset @ offset + 1e-18)
    gap = jnp.where(normal @ offset >= 0.0, distance, -distance) - radius
    return DiscContact(gap=gap, point=point, normal=normal, tangent=tangent)


def disc_contacts(terrain, center: jax.Array, radius) -> DiscContact:
    """The closest contact of a disc and the closest one at least half a radius
    away from it (a disc wedged in a corner touches twice), stacked along a
    leading axis of 2. On a smooth profile the second is an open contact."""
    first = disc_contact(terrain, center, radius)
    second = disc_contact(terrain, center, radius, exclude=first.point[0])
    return jax.tree.map(lambda a, b: jnp.stack([a, b]), first, second)


class Impulses(NamedTuple):
    """Contact impulses of one step.

    Attributes:
      velocity: velocity at the end of the step, ``v* + M^-1 J^T lam``, (nv,).
      normal: normal impulse per contact, shape (K,) [N s], ``>= 0``.
      tangential: tangential impulse per contact along its tangent, (K,) [N s],
        ``|tangential| <= mu * normal``.
    """

    velocity: jax.Array
    normal: jax.Array
    tangential: jax.Array


def _block_impulse(A, b, mu, smoothing):
    """Closed-form impulse ``[lam_n, lam_t]`` of one contact: the minimiser of
    ``1/2 lam^T A lam + lam^T b`` over the 2-D friction cone (see module doc).
    ``A`` (2, 2) in (normal, tangent) coordinates, ``b`` (2,) [m/s]."""
    a_nn, a_nt, a_tt = A[0, 0], A[0, 1], A[1, 1]
    det = a_nn * a_tt - a_nt**2
    stick_n = -(a_tt * b[0] - a_nt * b[1]) / det
    stick_t = -(a_nn * b[1] - a_nt * b[0]) / det
    sign = jnp.where(stick_t >= 0.0, 1.0, -1.0)
    # Where friction couples strongly into the normal (mu |a_nt| ~ a_nn, the
    # Painleve regime) the exact sliding impulse is unbounded: cap the gain.
    slide_den = jnp.maximum(a_nn + sign * mu * a_nt, 0.5 * a_nn)
    slide_n = -b[0] / slide_den
    in_cone = jnp.abs(stick_t) <= mu * stick_n
    lam_n = jnp.where(in_cone, stick_n, slide_n)
    # Unilateral normal impulse, smoothed in velocity units (lam_n * a_nn).
    width = jnp.maximum(smoothing, 1e-12)
    lam_n = width * jax.nn.softplus(lam_n * a_nn / width) / a_nn
    cone = mu * lam_n
    lam_t = jnp.where(in_cone, jnp.clip(stick_t, -cone, cone), sign * cone)
    return lam_n, lam_t


def impulses(
    M: jax.Array,
    v_free: jax.Array,
    gaps: jax.Array,
    normals: jax.Array,
    tangents: jax.Array,
    mus: jax.Array,
    dt,
    params: ContactParams,
    sweeps: int = 1,
) -> Impulses:
    """Closed-form contact impulses for ``K`` contacts, ``sweeps`` block
    Gauss-Seidel sweeps in the order given.

    Args:
      M: mass matrix, (nv, nv).
      v_free: contact-free velocity at the end of the step, (nv,).
      gaps: signed gaps, (K,) [m].
      normals: rows ``J_n`` mapping velocity to normal contact velocity, (K, nv).
      tangents: rows ``J_t`` for the tangential contact velocity, (K, nv);
        a zero row (with ``mu = 0``) makes a frictionless contact.
      mus: friction coefficients, (K,).
      dt: time step [s].
      params: :class:`ContactParams`.
      sweeps: number of sweeps (static int >= 1). One sweep leaves a residual
        where contacts act in series (the body on the leg's end stop on the
        wheel on the ground: each visit undoes part of the other's), which the
        next step's penetration correction returns as a bounce; every further
        sweep revisits each contact with the others' impulses held and
        shrinks that residual (by about ``m_b / m_t`` per sweep for the end
        stop in series with the ground).
    """
    if not (isinstance(sweeps, int) and sweeps >= 1):
        raise ValueError(f"sweeps must be an int >= 1, got {sweeps!r}")
    K = gaps.shape[0]
    J = jnp.stack([normals, tangents], axis=1)  # K, 2, nv
    Minv_JT = jnp.linalg.solve(M, J.reshape(2 * K, -1).T).T.reshape(K, 2, -1)
    # A frictionless contact has a zero tangent row: keep its block invertible.
    blocks = jnp.einsum("kiv,kjv->kij", J, Minv_JT) + jnp.diag(jnp.array([0.0, 1e-12]))
    v = v_free
    lam_n, lam_t, bias = [], [], []
    for k in range(K):  # static and short: the contacts of one robot
        gap = jnp.maximum(gaps[k], 0.0) + params.erp * jnp.minimum(gaps[k], 0.0)
        bias.append(jnp.stack([gap / dt, 0.0]))
        b = J[k] @ v + bias[k]
        n_k, t_k = _block_impulse(blocks[k], b, mus[k], params.smoothing)
        v = v + Minv_JT[k].T @ jnp.stack([n_k, t_k])
        lam_n.append(n_k)
        lam_t.append(t_k)
    if sweeps == 1:
        return Impulses(velocity=v, normal=jnp.stack(lam_n), tangential=jnp.stack(lam_t))

    def sweep(_, carry):  # a rolled loop: one sweep's program, whatever the count
        v, lam = carry
        for k in range(K):
            v = v - Minv_JT[k].T @ lam[k]  # the others' impulses held
            lam_k = jnp.stack(_block_impulse(blocks[k], J[k] @ v + bias[k], mus[k],
                                             params.smoothing))
            v = v + Minv_JT[k].T @ lam_k
            lam = lam.at[k].set(lam_k)
        return v, lam

    lam = jnp.stack([jnp.stack(lam_n), jnp.stack(lam_t)], axis=1)  # K, 2
    v, lam = jax.lax.fori_loop(1, sweeps, sweep, (v, lam))
    return Impulses(velocity=v, normal=lam[:, 0], tangential=lam[:, 1])
