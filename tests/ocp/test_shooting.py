"""Multiple-shooting AL-iLQR (vlwip_jax.ocp.shooting): on an LQ problem from
knots far off the dynamics it must close the gaps and land on the closed-form
optimum (the KKT system solved directly); on the constrained double
integrator it must agree with the single-shooting solver; the pieces (defect
shift of the Riccati step, linear direction) are checked against their
definitions."""

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from vlwip_jax import ocp  # noqa: E402
from vlwip_jax.ocp import shooting  # noqa: E402

DT, N = 0.1, 20
A = np.array([[1.0, DT], [0.0, 1.0]])
B = np.array([[0.5 * DT**2], [DT]])
Q, R, QF = np.diag([1.0, 0.1]), np.array([[0.01]]), np.diag([100.0, 10.0])
GOAL = np.array([1.0, 0.0])


def _lq_problem(terminal_eq=False):
    def dynamics(x, u, k, d):
        return jnp.asarray(A) @ x + jnp.asarray(B) @ u

    def stage_cost(x, u, k, d):
        e = x - d
        return 0.5 * (e @ jnp.asarray(Q) @ e + u @ jnp.asarray(R) @ u)

    def terminal_cost(x, d):
        e = x - d
        return 0.5 * e @ jnp.asarray(QF) @ e

    return ocp.Problem(dynamics, stage_cost, terminal_cost, horizon=N, state_dim=2,
                       control_dim=1, terminal_eq=(lambda x, d: x - d) if terminal_eq else None)


def _lq_closed_form(x0, terminal_eq=False):
    """Minimiser of the LQ problem from its KKT system (all knots and
    controls, dynamics as equality rows; the terminal equality too)."""
    n, m = 2, 1
    nz = (N + 1) * n + N * m
    H = np.zeros((nz, nz))
    g = np.zeros(nz)
    xi = lambda k: slice(k * n, (k + 1) * n)  # noqa: E731
    ui = lambda k: slice((N + 1) * n + k * m, (N + 1) * n + (k + 1) * m)  # noqa: E731
    for k in range(N):
        H[xi(k), xi(k)] += Q
        g[xi(k)] -= Q @ GOAL
        H[ui(k), ui(k)] += R
    H[xi(N), xi(N)] += QF
    g[xi(N)] -= QF @ GOAL
    rows, rhs = [], []
    E = np.zeros((n, nz)); E[:, xi(0)] = np.eye(n); rows.append(E); rhs.append(x0)
    for k in range(N):
        E = np.zeros((n, nz))
        E[:, xi(k + 1)] = np.eye(n); E[:, xi(k)] = -A; E[:, ui(k)] = -B
        rows.append(E); rhs.append(np.zeros(n))
    if terminal_eq:
        E = np.zeros((n, nz)); E[:, xi(N)] = np.eye(n); rows.append(E); rhs.append(GOAL)
    C, c = np.vstack(rows), np.concatenate(rhs)
    K = np.block([[H, C.T], [C, np.zeros((C.shape[0], C.shape[0]))]])
    z = np.linalg.solve(K, np.concatenate([-g, c]))[:nz]
    return z[:(N + 1) * n].reshape(N + 1, n), z[(N + 1) * n:].reshape(N, m)


def _far_knots(seed=0):
    rng = np.random.default_rng(seed)
    return jnp.asarray(rng.normal(scale=2.0, size=(N + 1, 2)))


def test_lq_from_knots_off_the_dynamics_reaches_the_closed_form():
    x0 = jnp.array([0.0, 0.3])
    X_star, U_star = _lq_closed_form(np.asarray(x0))
    X_init = _far_knots()
    d0 = shooting.defects(_lq_problem().dynamics, X_init.at[0].set(x0), jnp.zeros((N, 1)),
                          jnp.asarray(GOAL))
    assert float(jnp.max(jnp.abs(d0))) > 1.0  # the guess is far off the dynamics
    sol = shooting.solve_shooting(_lq_problem(), x0, jnp.zeros((N, 1)), jnp.asarray(GOAL),
                                  X_init)
    assert bool(sol.converged), sol.status
    np.testing.assert_allclose(sol.controls, U_star, atol=1e-6)
    np.testing.assert_allclose(sol.states, X_star, atol=1e-6)
    # the returned states are a rollout of the returned controls
    X_roll = ocp.rollout(_lq_problem().dynamics, x0, sol.controls, jnp.asarray(GOAL))
    np.testing.assert_allclose(sol.states, X_roll, atol=1e-12)
    # a linear problem: the first Gauss-Newton step closes every gap
    assert int(sol.inner_iterations) <= 3


def test_lq_with_terminal_equality_matches_the_kkt_solution():
    x0 = jnp.array([0.2, -0.5])
    X_star, U_star = _lq_closed_form(np.asarray(x0), terminal_eq=True)
    sol = shooting.solve_shooting(_lq_problem(True), x0, jnp.zeros((N, 1)), jnp.asarray(GOAL),
                                  _far_knots(1))
    assert bool(sol.converged), sol.status
    assert float(sol.max_violation) <= 1e-6
    np.testing.assert_allclose(sol.controls, U_star, atol=1e-4)
    np.testing.assert_allclose(sol.states[-1], GOAL, atol=1e-6)


def test_constrained_problem_agrees_with_single_shooting(double_integrator):
    """Box, state inequality and terminal equality: the same optimum as
    :func:`vlwip_jax.ocp.solve`, from a rollout and from straight-line knots."""
    di = double_integrator
    x0, U0 = jnp.zeros(2), jnp.zeros((di.horizon, 1))
    ref = ocp.solve(di.problem, x0, U0, di.data)
    assert bool(ref.converged)
    t = jnp.linspace(0.0, 1.0, di.horizon + 1)
    line = jnp.stack([1.5 * t, jnp.zeros_like(t)], axis=1)  # at the goal, but at rest
    for X_init in (None, line):
        sol = shooting.solve_shooting(di.problem, x0, U0, di.data, X_init)
        assert bool(sol.converged), sol.status
        assert float(sol.max_violation) <= 1e-6
        assert abs(float(sol.cost) - float(ref.cost)) <= 1e-6 * abs(float(ref.cost))
        np.testing.assert_allclose(sol.controls, ref.controls, atol=1e-3)
        assert float(jnp.max(jnp.abs(sol.controls))) <= di.umax + 1e-12


def test_linear_direction_closes_the_linearised_gaps():
    """``dx_{k+1} = A dx_k + B du_k + d_k``: after the full step the linear
    model's gaps are zero, and the step obeys the box."""
    rng = np.random.default_rng(3)
    n, m = 3, 2
    lin = ocp.LinearModel(jnp.asarray(rng.normal(size=(N, n, n))),
                          jnp.asarray(rng.normal(size=(N, n, m))))
    D = jnp.asarray(rng.normal(size=(N, n)))
    K = jnp.asarray(rng.normal(size=(N, m, n)))
    kff = jnp.asarray(rng.normal(size=(N, m)))
    U = jnp.zeros((N, m))
    lo, hi = -0.5 * jnp.ones((N, m)), 0.5 * jnp.ones((N, m))
    dX, dU = shooting.linear_direction(lin, K, kff, D, U, lo, hi)
    assert float(jnp.max(jnp.abs(dX[0]))) == 0.0
    resid = dX[1:] - (jnp.einsum("kij,kj->ki", lin.A, dX[:-1])
                      + jnp.einsum("kij,kj->ki", lin.B, dU) + D)
    assert float(jnp.max(jnp.abs(resid))) < 1e-12
    assert float(jnp.max(jnp.abs(dU))) <= 0.5


def test_bad_options_and_shapes_are_refused():
    import pytest

    x0 = jnp.zeros(2)
    with pytest.raises(ValueError, match="forward"):
        shooting.solve_shooting(_lq_problem(), x0, jnp.zeros((N, 1)), jnp.asarray(GOAL),
                                options=shooting.ShootingOptions(forward="sideways"))
    with pytest.raises(ValueError, match="X_init"):
        shooting.solve_shooting(_lq_problem(), x0, jnp.zeros((N, 1)), jnp.asarray(GOAL),
                                jnp.zeros((N, 2)))


def test_multiplier_warm_start_keeps_a_converged_neighbour(double_integrator):
    """Warm-started from a converged solution of a neighbouring problem (its
    knots, controls, multipliers and penalties) the solve reaches the new
    optimum in fewer iterations than from zero multipliers, at the same cost.
    (Every call passes knots and multipliers: one compilation.)"""
    from vlwip_jax.ocp.augmented_lagrangian import constraint_values

    di = double_integrator
    x0, U0 = jnp.zeros(2), jnp.zeros((di.horizon, 1))
    X0 = jnp.zeros((di.horizon + 1, 2))
    shapes = jax.eval_shape(lambda X, U: constraint_values(di.problem, X, U, di.data), X0, U0)
    zeros = jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), shapes)
    ones = jax.tree_util.tree_map(lambda a: jnp.ones(a.shape, a.dtype), shapes)

    def solve(U, data, X, lam, mu):
        return shooting.solve_shooting(di.problem, x0, U, data, X, multipliers=lam, penalties=mu)

    base = solve(U0, di.data, X0, zeros, ones)
    assert bool(base.converged)
    data = dict(di.data, vmax=jnp.asarray(0.66))  # the speed limit binds: multipliers matter
    cold = solve(base.controls, data, base.states, zeros, ones)
    warm = solve(base.controls, data, base.states, base.multipliers, base.penalties)
    assert bool(cold.converged) and bool(warm.converged)
    assert abs(float(warm.cost) - float(cold.cost)) <= 1e-6 * abs(float(cold.cost))
    assert int(warm.inner_iterations) < int(cold.inner_iterations)


def _pendulum_problem(horizon, dt):
    """A torque-limited inverted pendulum, ``x = [phi, phid]`` (``phi = 0``
    upright, unstable), ``phidd = w2 sin(phi) + u``, ``|u| <= umax`` (data),
    RK4 steps of ``dt``; cost ``sum dt u^2 / 2``, goal upright at rest."""
    def ode(x, u, d):
        return jnp.stack([x[1], d["w2"] * jnp.sin(x[0]) + u[0]])

    def dynamics(x, u, k, d):
        k1 = ode(x, u, d)
        k2 = ode(x + 0.5 * dt * k1, u, d)
        k3 = ode(x + 0.5 * dt * k2, u, d)
        k4 = ode(x + dt * k3, u, d)
        return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    return ocp.Problem(dynamics, lambda x, u, k, d: 0.5 * dt * u @ u,
                       lambda x, d: 0.0 * x[0], horizon=horizon, state_dim=2, control_dim=1,
                       terminal_eq=lambda x, d: x,
                       control_bounds=lambda k, d: (-d["umax"] * jnp.ones(1),
                                                    d["umax"] * jnp.ones(1)))


def test_unclipped_direction_on_an_unstable_system_from_naive_knots():
    """The start state (115 deg from upright) at every knot: each knot falls
    away from its successor. With the box clipping the linear direction the
    clipped rows run open loop there and the solve does not converge;
    unclipped (``clip_direction=False``), it reaches the plan that the same
    solver finds where the box is loose (``umax`` 12 instead of 6), whose
    torques stay inside the tight box (so it is that problem's solution too)."""
    N, dt = 80, 0.05
    problem = _pendulum_problem(N, dt)
    x0 = jnp.array([2.0, 0.0])
    X, U = jnp.broadcast_to(x0, (N + 1, 2)), jnp.zeros((N, 1))
    solver = ocp.SolverOptions(constraint_tol=1e-6, max_outer_iterations=30,
                               max_total_iterations=1000)

    def solve(umax, clip):
        data = {"w2": jnp.asarray(10.0), "umax": jnp.asarray(umax)}
        opts = shooting.ShootingOptions(solver=solver, clip_direction=clip)
        return shooting.solve_shooting(problem, x0, U, data, X, options=opts)

    loose = solve(12.0, True)
    assert bool(loose.converged)
    assert float(jnp.max(jnp.abs(loose.controls))) < 6.0  # the tight box does not bind
    assert not bool(solve(6.0, True).converged)
    sol = solve(6.0, False)
    assert bool(sol.converged), sol.status
    assert float(sol.max_violation) <= 1e-6
    assert float(jnp.max(jnp.abs(sol.controls))) <= 6.0
    assert abs(float(sol.cost) - float(loose.cost)) <= 1e-6 * float(loose.cost)
    np.testing.assert_allclose(sol.controls, loose.controls, atol=1e-4)
    # the loose box: clipping or not gives the same iterates
    same = solve(12.0, False)
    np.testing.assert_allclose(same.controls, loose.controls, atol=1e-10)
