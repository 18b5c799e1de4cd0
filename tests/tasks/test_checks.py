"""Plan checks (vlwip_jax.tasks.checks) and the touchdown impact (dynamics.touchdown_impact)
on small hand-built cases: cheap, no solve."""

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from vlwip_jax import dynamics  # noqa: E402
from vlwip_jax.tasks import checks  # noqa: E402
from vlwip_jax.model.params import default_params  # noqa: E402


def _flight_state():
    # airborne, spinning, leg moving: [x z phi l theta, xd zd phid ld thetad]
    return jnp.array([1.0, 0.4, 0.3, 0.45, 0.2, 1.3, -1.5, 4.0, 0.3, -0.8])


def test_plastic_impact_removes_normal_speed_and_slip():
    p = default_params()
    s = _flight_state()
    s_plus, P = dynamics.touchdown_impact(p, s)
    q, qd = s_plus[:5], s_plus[5:]
    np.testing.assert_array_equal(q, s[:5])
    np.testing.assert_allclose(dynamics.contact_jacobian(p, q) @ qd, 0.0, atol=1e-12)
    assert float(P[1]) > 0.0  # the ground pushes up on a falling wheel
    e0 = dynamics.kinetic_energy(p, s[:5], s[5:])
    e1 = dynamics.kinetic_energy(p, q, qd)
    assert float(e1) < float(e0)  # plastic: energy is lost
    # the impulse is the momentum change: M (qd+ - qd-) = J^T P
    M = dynamics.mass_matrix(p, q)
    np.testing.assert_allclose(M @ (qd - s[5:]), dynamics.contact_jacobian(p, q).T @ P,
                               atol=1e-12)
    # a ground state is a fixed point
    g = s_plus.at[1].set(p.R_w)
    np.testing.assert_allclose(dynamics.touchdown_impact(p, g)[0], g, atol=1e-14)


def test_checks_on_an_exact_ballistic_plan():
    """A plan made of fine rollouts (flight then touchdown + ground): zero
    defects, parabolic CoM, no flight force, ground constraints exact."""
    p = default_params()
    dt, n_fl, n_gr = 0.02, 10, 5
    s = _flight_state()
    U = np.tile([0.5, 20.0], (n_fl + n_gr, 1))
    flight = np.array([True] * n_fl + [False] * n_gr)
    td = checks.touchdown_intervals(flight)
    assert td.tolist() == [False] * n_fl + [True] + [False] * (n_gr - 1)
    S = [s]
    for k in range(n_fl + n_gr):
        S.append(checks.integrate_interval(p, S[-1], U[k], dt, flight[k], td[k], substeps=200))
    S = np.asarray(jnp.stack(S))
    res = checks.check_plan(p, S, U, flight, np.full(n_fl + n_gr, dt))
    assert res.defect_max < 1e-9
    assert res.com_flight_error < 1e-9
    assert res.flight_force_max < 1e-6
    # after the impact: no normal speed, no slip (this plan's knot 0 is airborne,
    # so the ground_constraint_error entry, which includes it, is not used here)
    np.testing.assert_allclose(S[n_fl + 1:, 6], 0.0, atol=1e-12)
    np.testing.assert_allclose(S[n_fl + 1:, 5], p.R_w * S[n_fl + 1:, 7], atol=1e-12)
    assert np.all(res.lam[:n_fl] == 0.0)
    # a kick in one flight knot shows up in the defects and the CoM checks
    S2 = S.copy()
    S2[4, 1] += 0.05  # position: moves the CoM off its parabola
    S2[4, 6] += 0.1  # velocity: an external force
    bad = checks.check_plan(p, S2, U, flight, np.full(n_fl + n_gr, dt))
    assert bad.defect_max > 0.05 and bad.com_flight_error > 1e-3 and bad.flight_force_max > 1.0


def test_checks_ground_plan_and_goal():
    p = default_params()
    s0 = jnp.array([0.0, p.R_w, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    U = np.tile([0.0, float(p.m_b * p.g)], (4, 1))  # hold still: stays at rest
    flight = np.zeros(4, bool)
    S = [s0]
    for k in range(4):
        S.append(checks.integrate_interval(p, S[-1], U[k], 0.05, False, False))
    res = checks.check_plan(p, np.asarray(jnp.stack(S)), U, flight, np.full(4, 0.05),
                            x_goal=0.0, gap=(1.0, 1.5))
    assert res.defect_max < 1e-12 and res.goal_error < 1e-12
    assert res.ground_constraint_error < 1e-12 and res.gap_violation == 0.0
    np.testing.assert_allclose(res.lam[:, 1], float(p.m_t * p.g), rtol=1e-9)
    assert res.friction_violation == 0.0 and res.limit_violation == 0.0
    res = checks.check_plan(p, np.asarray(jnp.stack(S)), U, flight, np.full(4, 0.05),
                            x_goal=1.0, gap=(-0.5, 0.5))
    assert abs(res.goal_error - 1.0) < 1e-12 and abs(res.gap_violation - 0.5) < 1e-12
