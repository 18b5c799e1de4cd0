"""The paper's matrices against an independent Lagrangian derivation by autodiff."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax import default_params, dynamics
from vlwip_jax.sim import SimConfig, rollout

P = default_params()


def lagrangian(q, qd):
    """L = T - U written from the Appendix's point positions, not from M."""
    x, z, phi, l, th = q
    pos_b = lambda q_: jnp.array([q_[0] + q_[3] * jnp.sin(q_[4]), q_[1] + q_[3] * jnp.cos(q_[4])])
    v_b = jax.jvp(pos_b, (q,), (qd,))[1]
    T = 0.5 * (P.I_w * qd[2] ** 2 + P.m_w * (qd[0] ** 2 + qd[1] ** 2) + P.m_b * v_b @ v_b)
    U = P.m_w * P.g * z + P.m_b * P.g * pos_b(q)[1]
    return T - U


def random_states(n, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.uniform([-1, 0, -3, 0.25, -1.5], [1, 1, 3, 0.75, 1.5], size=(n, 5))
    qd = rng.normal(size=(n, 5)) * 2.0
    qdd = rng.normal(size=(n, 5)) * 5.0
    return jnp.asarray(q), jnp.asarray(qd), jnp.asarray(qdd)


def test_mass_matrix_is_the_hessian_of_kinetic_energy():
    for q, qd, _ in zip(*random_states(10)):
        H = jax.hessian(lambda v: lagrangian(q, v))(qd)
        np.testing.assert_allclose(dynamics.mass_matrix(P, q), H, atol=1e-12)


def test_equations_of_motion_match_euler_lagrange():
    dL_dqd = jax.grad(lagrangian, argnums=1)
    dL_dq = jax.grad(lagrangian, argnums=0)
    for q, qd, qdd in zip(*random_states(10, seed=1)):
        # d/dt dL/dqd along (qd, qdd), minus dL/dq.
        ddt = jax.jvp(lambda a, b: dL_dqd(a, b), (q, qd), (qd, qdd))[1]
        euler_lagrange = ddt - dL_dq(q, qd)
        paper = (dynamics.mass_matrix(P, q) @ qdd + dynamics.coriolis_matrix(P, q, qd) @ qd
                 + dynamics.gravity_vector(P, q))
        np.testing.assert_allclose(paper, euler_lagrange, atol=1e-10)


def test_actuation_does_the_motor_work():
    # The torque acts between wheel and body (power tau (phid - thetad)); the
    # prismatic force along the leg (power f ld): S^T u = d(power)/d(qd).
    qd = jnp.array([0.3, -0.2, 4.0, 0.7, -1.1])
    u = jnp.array([3.0, 50.0])
    power = lambda v: u[0] * (v[2] - v[4]) + u[1] * v[3]
    np.testing.assert_allclose(dynamics.selection_matrix(P).T @ u, jax.grad(power)(qd))


def test_contact_jacobian_is_the_velocity_of_the_wheel_point_touching_the_ground():
    q = jnp.array([0.4, P.R_w, 0.0, 0.5, 0.2])
    # Material point of the wheel that is at the bottom when phi = 0; the wheel
    # turns clockwise (towards +x) for positive phi.
    point = lambda q_: jnp.array([q_[0] - P.R_w * jnp.sin(q_[2]), q_[1] - P.R_w * jnp.cos(q_[2])])
    np.testing.assert_allclose(dynamics.contact_jacobian(P, q), jax.jacfwd(point)(q), atol=1e-14)


def test_flight_conserves_energy():
    s0 = jnp.array([0.0, 1.0, 0.0, 0.5, 0.4, 1.0, 2.0, 5.0, -0.5, 1.5])
    traj = rollout(P, None, s0, jnp.zeros((2000, 2)), SimConfig(dt=1e-3, model="flight"))
    E = jax.vmap(lambda s: dynamics.total_energy(P, s[:5], s[5:]))(traj.states)
    assert float(jnp.max(jnp.abs(E - E[0])) / jnp.abs(E[0])) < 1e-6


def angular_momentum_about_com(q, qd):
    """Clockwise angular momentum of wheel (spin + translation) and body about the CoM."""
    com = dynamics.center_of_mass(P, q)
    vcom = dynamics.center_of_mass_velocity(P, q, qd)
    parts = [(P.m_w, q[:2], qd[:2]),
             (P.m_b, dynamics.body_position(P, q), dynamics.body_velocity(P, q, qd))]
    L = P.I_w * qd[2]
    for m, r, v in parts:
        d, w = r - com, v - vcom
        L = L + m * (d[1] * w[0] - d[0] * w[1])
    return L


def test_flight_internal_actuation_moves_neither_com_nor_angular_momentum():
    """In flight tau and f are internal: the CoM falls freely and the angular
    momentum about it is constant, whatever the controls."""
    rng = np.random.default_rng(3)
    for q, qd, _ in zip(*random_states(5, seed=2)):
        u = jnp.asarray(rng.uniform([-10, -200], [10, 200]))
        qdd = dynamics.flight_dynamics(P, q, qd, u)
        com_acc = jax.jvp(lambda a, b: dynamics.center_of_mass_velocity(P, a, b), (q, qd), (qd, qdd))[1]
        np.testing.assert_allclose(com_acc, [0.0, -P.g], atol=1e-10)
        dL = jax.jvp(angular_momentum_about_com, (q, qd), (qd, qdd))[1]
        assert abs(float(dL)) < 1e-10


def test_ground_contact_at_rest_carries_the_weight():
    q = jnp.array([0.0, P.R_w, 0.0, 0.5, 0.0])
    sol = dynamics.ground_dynamics(P, q, jnp.zeros(5), jnp.array([0.0, P.m_b * P.g]))
    np.testing.assert_allclose(sol.lam, [0.0, P.m_t * P.g], atol=1e-12)
    np.testing.assert_allclose(sol.qdd, jnp.zeros(5), atol=1e-12)


def test_ground_kkt_solves_the_paper_equations_with_the_constraints():
    rng = np.random.default_rng(4)
    for q, qd, _ in zip(*random_states(10, seed=5)):
        q = q.at[1].set(P.R_w)
        qd = qd.at[1].set(0.0).at[0].set(P.R_w * qd[2])  # consistent with the constraints
        u = jnp.asarray(rng.uniform([-10, -200], [10, 200]))
        sol = dynamics.ground_dynamics(P, q, qd, u)
        J = dynamics.contact_jacobian(P, q)
        lhs = (dynamics.mass_matrix(P, q) @ sol.qdd + dynamics.coriolis_matrix(P, q, qd) @ qd
               + dynamics.gravity_vector(P, q))
        np.testing.assert_allclose(lhs, dynamics.selection_matrix(P).T @ u + J.T @ sol.lam, atol=1e-9)
        np.testing.assert_allclose(J @ sol.qdd, jnp.zeros(2), atol=1e-10)


def test_ground_rollout_keeps_the_constraints():
    s0 = jnp.array([0.0, P.R_w, 0.0, 0.5, 0.05, 0.5, 0.0, 0.5 / P.R_w, 0.0, 0.0])
    u = jnp.tile(jnp.array([0.5, P.m_b * P.g]), (500, 1))
    traj = rollout(P, None, s0, u, SimConfig(dt=1e-3, model="ground"))
    s = traj.states
    np.testing.assert_allclose(s[:, 1], P.R_w, atol=1e-12)
    np.testing.assert_allclose(s[:, 5], P.R_w * s[:, 7], atol=1e-10)
    assert float(jnp.min(traj.wheel_force[:, 1])) > 0.0


def test_kinematics_helpers():
    q = jnp.array([0.2, 0.3, 1.0, 0.5, 0.6])
    np.testing.assert_allclose(dynamics.body_position(P, q), [0.2 + 0.5 * np.sin(0.6), 0.3 + 0.5 * np.cos(0.6)])
    qd = jnp.array([0.1, -0.3, 2.0, 0.4, 1.2])
    assert float(dynamics.kinetic_energy(P, q, qd)) == pytest.approx(float(lagrangian(q, qd) + P.m_w * P.g * q[1] + P.m_b * P.g * dynamics.body_position(P, q)[1]))
