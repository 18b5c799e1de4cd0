"""The real-time iteration (vlwip_jax.ocp.realtime): with enough iterations it
reaches the plan of the full solver, on a generic problem."""

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax import ocp


def test_many_iterations_reach_the_full_solution(double_integrator):
    """Box active, speed limit active, terminal equality: RTI from zero controls
    with fixed penalties and one multiplier update per call converges to the
    augmented-Lagrangian solve's plan."""
    problem, data, N, umax = double_integrator
    x0, U0 = jnp.zeros(2), jnp.zeros((N, 1))
    sol = ocp.solve(problem, x0, U0, data)
    assert bool(sol.converged)
    U_ref = np.asarray(sol.controls)
    assert np.any(np.isclose(np.abs(U_ref), umax, atol=1e-9))  # the box binds
    assert np.asarray(sol.states)[:, 1].max() > data["vmax"] - 1e-5  # the speed limit binds

    mu = jax.tree_util.tree_map(lambda a: jnp.full_like(a, 100.0), sol.penalties)
    lam = jax.tree_util.tree_map(jnp.zeros_like, sol.multipliers)

    @jax.jit
    def call(U, lam):
        return ocp.rti_solve(problem, x0, U, lam, mu, data, iterations=10)

    U = U0
    for _ in range(40):
        res = call(U, lam)
        assert bool(res.finite)
        U, lam = res.controls, res.multipliers
    assert float(res.max_violation) < 1e-6
    np.testing.assert_allclose(res.controls, U_ref, atol=1e-4)
    np.testing.assert_allclose(res.states, sol.states, atol=1e-4)
    np.testing.assert_allclose(res.cost, sol.cost, rtol=1e-4)
    np.testing.assert_allclose(res.multipliers.terminal_eq, sol.multipliers.terminal_eq,
                               rtol=1e-3, atol=1e-4)
    assert np.all(np.abs(np.asarray(res.controls)) <= umax + 1e-12)
