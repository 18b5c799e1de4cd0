"""The closed-form physics (vlwip_jax.model.reduced) against the generic KKT model."""

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax import tasks as ocp_tasks
from vlwip_jax.model import reduced as rt
from vlwip_jax.model.dynamics import flight_dynamics, ground_dynamics, touchdown_impact
from vlwip_jax.model.params import default_params
from vlwip_jax.model.reduced import reduced_ground_dynamics
from vlwip_jax.tasks.drive import fast_drive_problem

P = default_params()


def test_closed_form_ground_dynamics_equals_kkt_solve():
    d = ocp_tasks.drive_data(P)
    rng = np.random.default_rng(1)
    fast_fn = jax.jit(reduced_ground_dynamics)
    ode, force = jax.jit(ocp_tasks.ground_ode), jax.jit(ocp_tasks.ground_force)
    for _ in range(20):
        y = jnp.asarray(rng.normal(size=6) * [1, 0.1, 0.7, 2, 1, 3] + [0, 0.5, 0, 0, 0, 0])
        u = jnp.asarray(rng.normal(size=2) * [10, 100])
        acc, lam = fast_fn(d.params, y, u)
        np.testing.assert_allclose(acc, ode(d.params, y, u)[3:], atol=1e-10)
        np.testing.assert_allclose(lam, force(d.params, y, u), atol=1e-10)
    # the fast problem's step is T1's step
    fast, ref = fast_drive_problem(50), ocp_tasks.drive_problem(50)
    k = jnp.asarray(3, jnp.int32)
    np.testing.assert_allclose(fast.dynamics(y, u, k, d), ref.dynamics(y, u, k, d), atol=1e-10)
    np.testing.assert_allclose(fast.stage_ineq(y, u, k, d), ref.stage_ineq(y, u, k, d), atol=1e-10)


def test_closed_form_flight_and_ground_accelerations_match_the_kkt_model():
    rng = np.random.default_rng(0)
    R = float(P.R_w)
    for _ in range(20):
        s = rng.normal(size=10)
        s[3], s[4] = rng.uniform(0.25, 0.75), rng.uniform(-1.5, 1.5)
        u = rng.normal(size=2) * [5.0, 100.0]
        s, u = jnp.asarray(s), jnp.asarray(u)
        np.testing.assert_allclose(rt.flight_accelerations(P, s, u),
                                   flight_dynamics(P, s[:5], s[5:], u), atol=1e-10)
        sg = s.at[1].set(R).at[6].set(0.0).at[7].set(s[5] / R)
        qdd, lam = rt.ground_accelerations_full(P, sg, u)
        ref = ground_dynamics(P, sg[:5], sg[5:], u)
        np.testing.assert_allclose(qdd, ref.qdd, atol=1e-10)
        np.testing.assert_allclose(lam, ref.lam, atol=1e-10)


def test_closed_form_touchdown_impact_matches_the_kkt_impulse():
    rng = np.random.default_rng(2)
    for _ in range(20):
        s = rng.normal(size=10)
        s[3], s[4] = rng.uniform(0.25, 0.75), rng.uniform(-1.5, 1.5)
        s = jnp.asarray(s)
        ref, P_ref = touchdown_impact(P, s)
        out, P_out = rt.touchdown_impact(P, s)
        np.testing.assert_allclose(out, ref, atol=1e-12)
        np.testing.assert_allclose(P_out, P_ref, atol=1e-12)
        assert abs(float(out[6])) < 1e-12  # the wheel stops falling
        assert abs(float(out[5] - P.R_w * out[7])) < 1e-12  # and stops slipping
