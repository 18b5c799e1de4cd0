"""The VL-WIP's closed-form physics for the planner and the MPC.

On flat ground without slip the reduced state ``y = [x, l, theta, xd, ld,
thetad]`` (:mod:`vlwip_jax.model.state`) has a 3 x 3 mass matrix whose Schur
complement is the constant ``m_w + I_w / R_w^2``: the accelerations and the
contact force are a few multiplications (equal to the KKT solve of
:func:`vlwip_jax.model.dynamics.ground_dynamics` to rounding). In flight the
centre of mass falls freely and the touchdown is an impulse on the wheel
alone. Also: the same reduced state through the KKT solve (:func:`ground_ode`),
the reference these closed forms are tested against. Continuous time only:
the tasks discretise (:mod:`vlwip_jax.ocp.integrators`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from vlwip_jax.model import dynamics as _dyn
from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.model.state import REDUCED_OF_FULL, S, Y, lift_ground_state

__all__ = ["reduced_ground_dynamics", "flight_accelerations", "ground_accelerations_full",
           "touchdown_impact", "guard_length", "reduced_ode", "flight_ode_full",
           "ground_ode_full", "ground_force_full", "ground_ode", "ground_force",
           "lying_dynamics", "lying_ode", "L_FLOOR_FRACTION"]


def reduced_ground_dynamics(params: VLWIPParams, y: jax.Array, u: jax.Array):
    """Accelerations and contact force on flat ground, no slip, closed form.

    Args:
      params: robot parameters.
      y: reduced state ``[x, l, theta, xd, ld, thetad]`` (6,) [m, m, rad, m/s, m/s, rad/s].
      u: ``[tau, f]`` (2,) [N m, N].

    Returns:
      ``(acc (3,) = [xdd, ldd, thetadd], lam (2,) = [lambda_x, lambda_z] [N])``,
      the same as :func:`vlwip_jax.model.dynamics.ground_dynamics` at the lifted
      state (``phi = x / R_w``, ``z = R_w``, ``zd = 0``).

    With ``qd = T [xd, ld, thetad]`` the reduced mass matrix ``T^T M T`` is
    ``[[m_t + I_w/R^2, m_b s, m_b l c], [m_b s, m_b, 0], [m_b l c, 0, m_b l^2]]``;
    eliminating ``ldd`` and ``thetadd`` leaves ``xdd (m_w + I_w / R^2) = r_0 -
    s r_1 - c r_2 / l``.
    """
    l, th, ld, thd = y[Y.l], y[Y.theta], y[Y.ld], y[Y.thetad]
    tau, f = u[0], u[1]
    p = params
    mb, R = p.m_b, p.R_w
    s, c = jnp.sin(th), jnp.cos(th)
    # T^T (S^T u - C qd - G)
    r0 = tau / R - (2.0 * mb * c * thd * ld - mb * l * s * thd**2)
    r1 = f - (-mb * l * thd**2 + p.g * mb * c)
    r2 = -tau - (2.0 * mb * l * thd * ld - p.g * mb * l * s)
    xdd = (r0 - s * r1 - c * r2 / l) / (p.m_w + p.I_w / R**2)
    ldd = (r1 - mb * s * xdd) / mb
    thdd = (r2 - mb * l * c * xdd) / (mb * l**2)
    # rows phi and z of M qdd + C qd + G - S^T u = J^T lam
    lam_x = (tau - p.I_w * xdd / R) / R
    lam_z = (mb * c * ldd - mb * l * s * thdd
             - 2.0 * mb * s * thd * ld - mb * l * c * thd**2 + p.g * p.m_t)
    return jnp.stack([xdd, ldd, thdd]), jnp.stack([lam_x, lam_z])


def flight_accelerations(params: VLWIPParams, s: jax.Array, u: jax.Array) -> jax.Array:
    """``qdd`` (5,) in flight, closed form (equal to
    :func:`vlwip_jax.model.dynamics.flight_dynamics` to rounding).

    In flight the centre of mass falls freely, ``(xdd_c, zdd_c) = (0, -g)``,
    and the body moves relative to the wheel as one particle of the reduced
    mass ``mu = m_b m_w / m_t`` in polar coordinates ``(l, theta)``:
    ``mu (ldd - l thetad^2) = f`` and ``mu (l^2 thetadd + 2 l ld thetad) =
    -tau`` (the motor's reaction on the leg); the wheel spins as
    ``I_w phidd = tau``. The wheel centre is the centre of mass minus
    ``(m_b / m_t) l (sin theta, cos theta)``.
    """
    p = params
    l, th, ld, thd = s[S.l], s[S.theta], s[S.ld], s[S.thetad]
    tau, f = u[0], u[1]
    mu = p.m_b * p.m_w / p.m_t
    ldd = f / mu + l * thd**2
    thdd = (-tau / mu - 2.0 * l * ld * thd) / l**2
    sn, cs = jnp.sin(th), jnp.cos(th)
    a_sin = ldd * sn + 2.0 * ld * thd * cs + l * thdd * cs - l * thd**2 * sn
    a_cos = ldd * cs - 2.0 * ld * thd * sn - l * thdd * sn - l * thd**2 * cs
    r = p.m_b / p.m_t
    return jnp.stack([-r * a_sin, -p.g - r * a_cos, tau / p.I_w, ldd, thdd])


def ground_accelerations_full(params: VLWIPParams, s: jax.Array, u: jax.Array):
    """``(qdd (5,), lambda (2,))`` on flat ground without slip, for the full
    state ``s = [q, qd]`` (10,), from :func:`reduced_ground_dynamics`
    (``zdd = 0``, ``phidd = xdd / R_w``)."""
    y = s[REDUCED_OF_FULL]
    acc, lam = reduced_ground_dynamics(params, guard_length(params, y), u)
    zero = jnp.zeros_like(acc[0])
    return jnp.stack([acc[0], zero, acc[0] / params.R_w, acc[1], acc[2]]), lam


def touchdown_impact(params: VLWIPParams, s: jax.Array):
    """The plastic touchdown of :func:`vlwip_jax.model.dynamics.touchdown_impact`
    in closed form: ``(s+ (10,), P (2,) [N s])``.

    The template is two point masses joined by a massless leg, so an impulse
    ``P`` at the wheel changes only the wheel's velocity (``P / m_w``) and its
    spin (``-R_w P_x / I_w``), not the body's: ``P_z = -m_w zd`` stops the
    wheel's fall, ``P_x = -(xd - R_w phid) / (1/m_w + R_w^2 / I_w)`` its slip,
    and ``ld``, ``thetad`` follow from the body's unchanged velocity.
    """
    p = params
    th, l = s[S.theta], s[S.l]
    xd, zd, phid, ld, thd = (s[i] for i in (S.xd, S.zd, S.phid, S.ld, S.thetad))
    Pz = -p.m_w * zd
    Px = -(xd - p.R_w * phid) / (1.0 / p.m_w + p.R_w**2 / p.I_w)
    sn, cs = jnp.sin(th), jnp.cos(th)
    qd = jnp.stack([xd + Px / p.m_w, zd + Pz / p.m_w, phid - p.R_w * Px / p.I_w,
                    ld - (Px * sn + Pz * cs) / p.m_w,
                    thd - (Px * cs - Pz * sn) / (p.m_w * l)])
    return jnp.concatenate([s[:5], qd]), jnp.stack([Px, Pz])


def _reduced_rhs(params: VLWIPParams, y, u):
    """``T^T (S^T u - C qd - G)`` (3,) in the reduced coordinates ``[x, l, theta]``."""
    l, th, ld, thd = y[Y.l], y[Y.theta], y[Y.ld], y[Y.thetad]
    tau, f = u[0], u[1]
    mb, R = params.m_b, params.R_w
    s, c = jnp.sin(th), jnp.cos(th)
    r0 = tau / R - (2.0 * mb * c * thd * ld - mb * l * s * thd**2)
    r1 = f - (-mb * l * thd**2 + params.g * mb * c)
    r2 = -tau - (2.0 * mb * l * thd * ld - params.g * mb * l * s)
    return r0, r1, r2


def lying_dynamics(params: VLWIPParams, y: jax.Array, u: jax.Array):
    """The robot lying on its support wheels: ``theta`` held, closed form.

    A vertical support force ``lambda_s`` acts at the point ``z + d cos(theta)``
    of the leg's outer tube (``d = params.support_distance``): on the
    generalized coordinates through that point's Jacobian, ``lambda_s [0, 1, 0,
    0, -d sin(theta)]`` (on ``z`` and ``theta``, not on ``l``). With ``thetadd =
    0`` the reduced equations give ``xdd``, ``ldd`` and ``lambda_s``; the body
    slides along the leg under ``f``. The support rolls: no horizontal force.

    Args:
      y: reduced state (6,) with ``thetad = 0`` (the lying phase keeps it).
      u: ``[tau, f]`` (2,).

    Returns:
      ``(acc (3,) = [xdd, ldd, 0], lam (2,) = ground force on the wheel [N],
      lam_s () = support force [N], >= 0 while the body really lies)``.
    """
    p = params
    y = guard_length(p, y)
    l, th = y[Y.l], y[Y.theta]
    mb, R = p.m_b, p.R_w
    s, c = jnp.sin(th), jnp.cos(th)
    r0, r1, r2 = _reduced_rhs(p, y, u)
    xdd = (r0 - s * r1) / (p.m_t + p.I_w / R**2 - mb * s**2)
    ldd = (r1 - mb * s * xdd) / mb
    lam_s = (r2 - mb * l * c * xdd) / (p.support_distance * s)
    lam_x = (u[0] - p.I_w * xdd / R) / R
    lam_z = mb * c * ldd + p.g * p.m_t - lam_s  # the z row, thetad = thetadd = 0
    zero = jnp.zeros_like(xdd)
    return jnp.stack([xdd, ldd, zero]), jnp.stack([lam_x, lam_z]), lam_s


def lying_ode(params: VLWIPParams, y: jax.Array, u: jax.Array) -> jax.Array:
    """``dy/dt`` (6,) while lying on the support (``thetad`` stays 0)."""
    acc, _, _ = lying_dynamics(params, y, u)
    return jnp.concatenate([y[Y.xd:], acc]).at[Y.theta].set(0.0)


L_FLOOR_FRACTION = 0.5  # the planner's dynamics see ``l >= L_FLOOR_FRACTION * l_min``


def guard_length(params: VLWIPParams, state: jax.Array) -> jax.Array:
    """``state`` (reduced (6,) or full (10,)) with the length that the
    dynamics see floored at ``L_FLOOR_FRACTION * l_min`` [m]. The model is
    singular at ``l = 0`` (``1 / l`` terms) and a rollout from a noisy start
    can undershoot the prismatic stop; inside the bounds nothing changes."""
    i = Y.l if state.shape[-1] == len(Y) else S.l
    return state.at[..., i].set(jnp.maximum(state[..., i], L_FLOOR_FRACTION * params.l_min))


def reduced_ode(params: VLWIPParams, y: jax.Array, u: jax.Array) -> jax.Array:
    """``dy/dt`` (6,) on flat ground, closed form, length guarded."""
    acc, _ = reduced_ground_dynamics(params, guard_length(params, y), u)
    return jnp.concatenate([y[Y.xd:], acc])


def flight_ode_full(params: VLWIPParams, s: jax.Array, u: jax.Array) -> jax.Array:
    """``ds/dt`` (10,) in flight, closed form, length guarded."""
    return jnp.concatenate([s[S.xd:], flight_accelerations(params, guard_length(params, s), u)])


def ground_ode_full(params: VLWIPParams, s: jax.Array, u: jax.Array) -> jax.Array:
    """``ds/dt`` (10,) on flat ground without slip, closed form."""
    return jnp.concatenate([s[S.xd:], ground_accelerations_full(params, s, u)[0]])


def ground_force_full(params: VLWIPParams, s: jax.Array, u: jax.Array) -> jax.Array:
    """Ground force ``[lambda_x, lambda_z]`` [N] at the full state, closed form."""
    return ground_accelerations_full(params, s, u)[1]


# -- the same reduced state through the generic KKT solve (reference model) ----------

def _kkt(params, y, u, generalized_force=None):
    q, qd = _dyn.split_state(lift_ground_state(params, y))
    return _dyn.ground_dynamics(params, q, qd, u, generalized_force)


def ground_ode(params: VLWIPParams, y: jax.Array, u: jax.Array) -> jax.Array:
    """``dy/dt`` (6,) of the reduced ground state by the KKT solve of
    :func:`vlwip_jax.model.dynamics.ground_dynamics`."""
    qdd = _kkt(params, y, u).qdd
    return jnp.concatenate([y[Y.xd:], qdd[jnp.array([S.x, S.l, S.theta])]])


def ground_force(params: VLWIPParams, y: jax.Array, u: jax.Array) -> jax.Array:
    """Contact force ``[lambda_x, lambda_z]`` [N] of the ground on the wheel (KKT)."""
    return _kkt(params, y, u).lam
