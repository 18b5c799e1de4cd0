"""Equations of motion of the VL-WIP (Dinev et al., IROS 2020, Sec. II, Appendix).

Generalised coordinates ``q = [x, z, phi, l, theta]`` (wheel centre, wheel angle,
prismatic length, body pitch from the vertical, positive towards +x), velocities
``qd`` and controls ``u = [tau, f]`` (wheel torque [N m], prismatic force [N]).
The body is a point mass at ``x_b = x + l sin(theta)``, ``z_b = z + l cos(theta)``.

    M(q) qdd + C(q, qd) qd + G(q) = S^T u + J_c^T lambda

Three forward-dynamics modes:

* :func:`flight_dynamics` -- no contact (``lambda = 0``);
* :func:`ground_dynamics` -- rigid, non-slipping contact with flat ground at
  ``z = R_w`` (``J_c qdd = 0``), with ``lambda`` from the KKT system;
* :func:`contact_step` -- a time step of the complementarity-free contact model
  (:mod:`vlwip_jax.model.contact`) on an arbitrary terrain profile.

All functions are pure ``jax.numpy`` functions of a :class:`VLWIPParams` and
arrays; they ``jit``, ``vmap`` and differentiate.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from vlwip_jax.model import contact as _contact
from vlwip_jax.model.params import VLWIPParams

__all__ = [
    "NQ", "NU", "mass_matrix", "coriolis_matrix", "gravity_vector",
    "selection_matrix", "contact_jacobian", "body_position", "body_velocity",
    "center_of_mass", "center_of_mass_velocity", "kinetic_energy",
    "potential_energy", "total_energy", "bias_forces", "flight_dynamics",
    "ground_dynamics", "GroundSolution", "flight_ode", "ground_ode",
    "touchdown_impact", "contact_step", "ContactStep",
    "split_state",
]

NQ = 5  # [x, z, phi, l, theta]
NU = 2  # [tau, f]


def split_state(state: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``state = [q, qd]`` of shape (..., 10) -> ``(q, qd)``, each (..., 5)."""
    return state[..., :NQ], state[..., NQ:]


def mass_matrix(params: VLWIPParams, q: jax.Array) -> jax.Array:
    """Mass matrix ``M(q)``, shape (5, 5) [kg, kg m, kg m^2] (paper eq. 2)."""
    _, _, _, l, th = q
    s, c = jnp.sin(th), jnp.cos(th)
    mb, mt = params.m_b, params.m_t
    zero = jnp.zeros_like(l)
    return jnp.array([
        [mt + zero, zero, zero, mb * s, mb * l * c],
        [zero, mt + zero, zero, mb * c, -mb * l * s],
        [zero, zero, params.I_w + zero, zero, zero],
        [mb * s, mb * c, zero, mb + zero, zero],
        [mb * l * c, -mb * l * s, zero, zero, mb * l**2],
    ])


def coriolis_matrix(params: VLWIPParams, q: jax.Array, qd: jax.Array) -> jax.Array:
    """Coriolis/centrifugal matrix ``C(q, qd)``, shape (5, 5) (paper eq. 3)."""
    _, _, _, l, th = q
    thd = qd[4]
    s, c = jnp.sin(th), jnp.cos(th)
    mb = params.m_b
    zero = jnp.zeros_like(l)
    return jnp.array([
        [zero, zero, zero, 2 * mb * c * thd, -mb * l * s * thd],
        [zero, zero, zero, -2 * mb * s * thd, -mb * l * c * thd],
        [zero, zero, zero, zero, zero],
        [zero, zero, zero, zero, -mb * l * thd],
        [zero, zero, zero, 2 * mb * l * thd, zero],
    ])


def gravity_vector(params: VLWIPParams, q: jax.Array) -> jax.Array:
    """Gravity vector ``G(q) = dU/dq``, shape (5,) [N, N m] (paper eq. 4)."""
    _, _, _, l, th = q
    g, mb = params.g, params.m_b
    zero = jnp.zeros_like(l)
    return jnp.array([
        zero, g * params.m_t + zero, zero, g * mb * jnp.cos(th), -g * mb * l * jnp.sin(th)
    ])


def selection_matrix(params: VLWIPParams) -> jax.Array:
    """Actuation selection ``S``, shape (2, 5): ``S^T u = [0, 0, tau, f, -tau]``.

    The wheel torque acts on the wheel and, as a reaction, on the body."""
    del params
    return jnp.array([[0.0, 0.0, 1.0, 0.0, -1.0], [0.0, 0.0, 0.0, 1.0, 0.0]])


def contact_jacobian(params: VLWIPParams, q: jax.Array) -> jax.Array:
    """Jacobian ``J_c`` of the wheel's contact-point velocity on flat ground,
    shape (2, 5): rows ``[x_c_dot, z_c_dot]`` (paper eq. 6)."""
    del q
    R = params.R_w
    return jnp.array([[1.0, 0.0, -R, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0, 0.0]])


def bias_forces(params: VLWIPParams, q: jax.Array, qd: jax.Array) -> jax.Array:
    """``C(q, qd) qd + G(q)``, shape (5,)."""
    return coriolis_matrix(params, q, qd) @ qd + gravity_vector(params, q)


# -- kinematics and energy ---------------------------------------------------

def body_position(params: VLWIPParams, q: jax.Array) -> jax.Array:
    """Body point-mass position ``[x_b, z_b]`` [m]."""
    del params
    x, z, _, l, th = q
    return jnp.array([x + l * jnp.sin(th), z + l * jnp.cos(th)])


def body_velocity(params: VLWIPParams, q: jax.Array, qd: jax.Array) -> jax.Array:
    """Body point-mass velocity ``[xd_b, zd_b]`` [m/s]."""
    return jax.jvp(lambda q_: body_position(params, q_), (q,), (qd,))[1]


def center_of_mass(params: VLWIPParams, q: jax.Array) -> jax.Array:
    """Centre of mass of wheel and body ``[x_com, z_com]`` [m]."""
    return (params.m_w * q[:2] + params.m_b * body_position(params, q)) / params.m_t


def center_of_mass_velocity(params: VLWIPParams, q: jax.Array, qd: jax.Array) -> jax.Array:
    """Centre-of-mass velocity [m/s]."""
    return jax.jvp(lambda q_: center_of_mass(params, q_), (q,), (qd,))[1]


def kinetic_energy(params: VLWIPParams, q: jax.Array, qd: jax.Array) -> jax.Array:
    """``T = qd^T M(q) qd / 2`` [J]."""
    return 0.5 * qd @ mass_matrix(params, q) @ qd


def potential_energy(params: VLWIPParams, q: jax.Array) -> jax.Array:
    """``U = m_w g z + m_b g z_b`` [J]."""
    return params.g * (params.m_w * q[1] + params.m_b * body_position(params, q)[1])


def total_energy(params: VLWIPParams, q: jax.Array, qd: jax.Array) -> jax.Array:
    """Mechanical energy ``T + U`` [J]."""
    return kinetic_energy(params, q, qd) + potential_energy(params, q)


# -- forward dynamics ----------------------------------------------------------

def flight_dynamics(
    params: VLWIPParams, q: jax.Array, qd: jax.Array, u: jax.Array
) -> jax.Array:
    """Accelerations ``qdd`` (5,) in flight: ``M qdd = S^T u - C qd - G``."""
    rhs = selection_matrix(params).T @ u - bias_forces(params, q, qd)
    return jnp.linalg.solve(mass_matrix(params, q), rhs)


class GroundSolution(NamedTuple):
    """Rigid ground contact: ``qdd`` (5,) and world-frame force ``lam = [lam_x, lam_z]`` [N]."""

    qdd: jax.Array
    lam: jax.Array


def ground_dynamics(
    params: VLWIPParams, q: jax.Array, qd: jax.Array, u: jax.Array,
    generalized_force: jax.Array | None = None,
) -> GroundSolution:
    """Forward dynamics on flat ground with the hard constraints ``z = R_w`` and
    no slip (``xd = R_w phid``), i.e. ``J_c qdd = 0`` (``J_c`` is constant).

    Solves the KKT system ``[[M, -J^T], [J, 0]] [qdd; lam] = [S^T u - C qd - G
    + F; 0]``, with ``F`` an optional further generalised force (5,) (e.g. a
    support under the body). The contact force is returned whatever its sign;
    the unilateral condition ``lam_z >= 0`` and the friction cone are path
    constraints for the planner.
    """
    M = mass_matrix(params, q)
    J = contact_jacobian(params, q)
    rhs = selection_matrix(params).T @ u - bias_forces(params, q, qd)
    if generalized_force is not None:
        rhs = rhs + generalized_force
    kkt = jnp.block([[M, -J.T], [J, jnp.zeros((2, 2), M.dtype)]])
    sol = jnp.linalg.solve(kkt, jnp.concatenate([rhs, jnp.zeros(2, rhs.dtype)]))
    return GroundSolution(qdd=sol[:NQ], lam=sol[NQ:])


def flight_ode(params: VLWIPParams, state: jax.Array, u: jax.Array) -> jax.Array:
    """State derivative ``d[q, qd]/dt`` (10,) in flight."""
    q, qd = split_state(state)
    return jnp.concatenate([qd, flight_dynamics(params, q, qd, u)])


def ground_ode(params: VLWIPParams, state: jax.Array, u: jax.Array) -> jax.Array:
    """State derivative ``d[q, qd]/dt`` (10,) on rigid flat ground. ``J_c qdd = 0``
    makes ``z``, ``zd`` and ``xd - R_w phid`` linear invariants, which RK4 keeps
    exactly (up to round-off)."""
    q, qd = split_state(state)
    return jnp.concatenate([qd, ground_dynamics(params, q, qd, u).qdd])


def touchdown_impact(params: VLWIPParams, state: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Plastic, non-slipping touchdown on flat ground.

    ``qd+ = qd- + M^-1 J^T P`` with the impulse ``P = -(J M^-1 J^T)^-1 J qd-``
    [N s] (world frame ``[P_x, P_z]``), which removes the wheel's vertical
    speed and its slip (``J qd+ = 0``); positions are unchanged.
    Returns ``(state+ (10,), P (2,))``."""
    q, qd = split_state(state)
    M = mass_matrix(params, q)
    J = contact_jacobian(params, q)
    Minv_JT = jnp.linalg.solve(M, J.T)
    P = -jnp.linalg.solve(J @ Minv_JT, J @ qd)
    return jnp.concatenate([q, qd + Minv_JT @ P]), P


class ContactStep(NamedTuple):
    """One step of the complementarity-free contact model.

    Attributes:
      q, qd: state after the step, each (5,).
      wheel_force: average world-frame force of the ground on the wheel over
        the step, ``[lam_x, lam_z]`` [N].
      support_force: the same for the body's second set of wheels [N].
      wheel_gap: signed wheel-terrain distance before the step [m]
        (negative: penetration).
    """

    q: jax.Array
    qd: jax.Array
    wheel_force: jax.Array
    support_force: jax.Array
    wheel_gap: jax.Array


def contact_step(
    params: VLWIPParams,
    terrain,
    q: jax.Array,
    qd: jax.Array,
    u: jax.Array,
    dt: float,
    contact_params: _contact.ContactParams | None = None,
    generalized_force: jax.Array | None = None,
    body_inertia: float = 0.0,
    sweeps: int = 1,
) -> ContactStep:
    """Advance the state by ``dt`` [s] with contact on ``terrain``.

    Semi-implicit (symplectic) Euler time stepping, the scheme the contact
    model is defined in: the free velocity ``v* = qd + dt M^-1 (S^T u - C qd -
    G)`` is corrected by contact impulses computed in closed form
    (:func:`vlwip_jax.model.contact.impulses`), then ``q+ = q + dt v+``.

    Contacts: the wheel (disc of radius ``R_w``) on the terrain, with Coulomb
    friction ``mu``, at its closest point and, for concave corners, at the
    closest point half a radius away from that; the body's second set of wheels (a free-rolling disc of
    radius ``R_w`` at the body point, so that the robot rests at
    ``theta = -pi/2`` when lying down) on the terrain, without friction; and
    the prismatic joint's end stops ``l_min <= l <= l_max``.

    ``generalized_force`` (5,) [N, N, N m, N, N m], optional: an external
    force on ``q`` added to the actuators' (e.g. a planner's virtual force; a
    vertical force ``F`` on the wheel centre is ``F e_z``).

    ``body_inertia`` [kg m^2]: the simulated body's own pitch inertia about its
    centre of mass (the body turns with ``theta``, so it adds to ``M[theta,
    theta]``). 0: the template's point mass, the model every planner and
    controller uses; a positive value simulates a real body, e.g. the MuJoCo
    scene's box (:func:`vlwip_jax.sim.mujoco_model.body_pitch_inertia`).

    ``sweeps`` (static int): Gauss-Seidel sweeps of the contact impulses
    (:func:`vlwip_jax.model.contact.impulses`); 1 leaves a body dropped onto
    the leg's end stop bouncing off it (``docs/contact.md``).
    """
    cp = _contact.ContactParams() if contact_params is None else contact_params
    M = mass_matrix(params, q)
    if not (isinstance(body_inertia, (int, float)) and body_inertia == 0):  # 0: the
        M = M.at[4, 4].add(body_inertia)  # template's program, unchanged to the last bit
    force = selection_matrix(params).T @ u - bias_forces(params, q, qd)
    if generalized_force is not None:
        force = force + generalized_force
    v_free = qd + dt * jnp.linalg.solve(M, force)

    wheel = _contact.disc_contacts(terrain, q[:2], params.R_w)  # two, see there
    support = _contact.disc_contact(terrain, body_position(params, q), params.R_w)
    R = params.R_w
    x_b_jac = jnp.array([1.0, 0.0, 0.0, jnp.sin(q[4]), q[3] * jnp.cos(q[4])])
    z_b_jac = jnp.array([0.0, 1.0, 0.0, jnp.cos(q[4]), -q[3] * jnp.sin(q[4])])
    e_l = jnp.array([0.0, 0.0, 0.0, 1.0, 0.0])
    zeros = jnp.zeros(NQ)

    # Normal and tangential rows (contact-point velocity along n and t).
    # The wheel spins with phid (positive: rolling towards +x), so its contact
    # point moves at (x_dot, z_dot) + phid * R * (-n_z, n_x).
    wn, wt = wheel.normal, wheel.tangent  # (2, 2) each
    wheel_n = jnp.concatenate([wn, jnp.zeros((2, 3))], axis=1)
    wheel_t = jnp.concatenate([wt, jnp.full((2, 1), -R), jnp.zeros((2, 2))], axis=1)
    sn = support.normal
    support_n = sn[0] * x_b_jac + sn[1] * z_b_jac

    # Order of the Gauss-Seidel sweep: end stops first, ground contacts last,
    # so the sweep's residual goes into the joint limit, not the ground.
    zero = 0.0 * wheel.gap[0]
    gaps = jnp.stack([q[3] - params.l_min, params.l_max - q[3], support.gap, wheel.gap[0], wheel.gap[1]])
    normals = jnp.stack([e_l, -e_l, support_n, wheel_n[0], wheel_n[1]])
    tangents = jnp.stack([zeros, zeros, zeros, wheel_t[0], wheel_t[1]])
    mus = jnp.stack([zero, zero, zero, params.mu + zero, params.mu + zero])

    impulse = _contact.impulses(M, v_free, gaps, normals, tangents, mus, dt, cp, sweeps=sweeps)
    qd_next = impulse.velocity
    q_next = q + dt * qd_next
    wheel_force = (impulse.normal[3:] @ wn + impulse.tangential[3:] @ wt) / dt
    support_force = impulse.normal[2] * sn / dt
    return ContactStep(q_next, qd_next, wheel_force, support_force, wheel.gap[0])
