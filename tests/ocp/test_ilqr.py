"""Box-constrained iLQR: LQ optimality (vs a numpy Riccati recursion), exact
box limits (vs a projected-gradient reference), status reports."""

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from vlwip_jax import ocp  # noqa: E402
from vlwip_jax.ocp.ilqr import ilqr  # noqa: E402

N, NX, NU = 40, 4, 2


# One set of (data-driven) linear-quadratic functions for every test here, so
# that ilqr compiles once (bounded) / twice (unbounded) for the module.
def lin_dynamics(x, u, k, d):
    return d["A"] @ x + d["B"] @ u


def quad_cost(x, u, k, d):
    dx = x - d["x_ref"]
    return 0.5 * dx @ d["Q"] @ dx + 0.5 * u @ d["R"] @ u


def quad_terminal(x, d):
    dx = x - d["x_ref"]
    return 0.5 * dx @ d["Qf"] @ dx


def random_lq(seed=0):
    rng = np.random.default_rng(seed)
    A = np.eye(NX) + 0.1 * rng.normal(size=(NX, NX))
    B = 0.1 * rng.normal(size=(NX, NU))
    Q = np.diag(rng.uniform(0.5, 2.0, NX))
    R = np.diag(rng.uniform(0.1, 1.0, NU))
    Qf = 10.0 * np.eye(NX)
    return dict(A=A, B=B, Q=Q, R=R, Qf=Qf, x_ref=np.zeros(NX)), rng.normal(size=NX)


def riccati(d, x0):
    """Finite-horizon discrete LQR by the textbook recursion (numpy)."""
    A, B, Q, R, P = d["A"], d["B"], d["Q"], d["R"], d["Qf"]
    gains = []
    for _ in range(N):
        K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ A + A.T @ P @ B @ K
        gains.append(K)
    gains = gains[::-1]
    x, us, xs = np.asarray(x0), [], [np.asarray(x0)]
    for K in gains:
        us.append(K @ x)
        x = A @ x + B @ us[-1]
        xs.append(x)
    return np.array(xs), np.array(us), np.array(gains)


def to_jnp(d):
    return jax.tree_util.tree_map(jnp.asarray, d)


def test_lq_matches_riccati_in_two_iterations():
    d, x0 = random_lq()
    xs, us, gains = riccati(d, x0)
    sol = ilqr(lin_dynamics, quad_cost, quad_terminal, jnp.asarray(x0),
               jnp.zeros((N, NU)), to_jnp(d))
    assert bool(sol.converged) and int(sol.status) == ocp.Status.CONVERGED
    # one Newton step solves an LQ problem exactly; the 2nd iteration confirms.
    assert int(sol.iterations) <= 2
    np.testing.assert_allclose(sol.controls, us, atol=1e-10)
    np.testing.assert_allclose(sol.states, xs, atol=1e-10)
    np.testing.assert_allclose(sol.gains, gains, atol=1e-10)


def test_lq_with_inactive_box_is_unchanged():
    """Infinite (and very wide) bounds go through the box QP: same answer."""
    d, x0 = random_lq(1)
    xs, us, gains = riccati(d, x0)
    big = jnp.full((N, NU), 1e6)
    sol = ilqr(lin_dynamics, quad_cost, quad_terminal, jnp.asarray(x0),
               jnp.zeros((N, NU)), to_jnp(d), -big, big)
    assert bool(sol.converged) and int(sol.iterations) <= 2
    np.testing.assert_allclose(sol.controls, us, atol=1e-10)
    np.testing.assert_allclose(sol.gains, gains, atol=1e-10)


def double_integrator(dt=0.1, umax=1.0, goal=(5.0, -4.5)):
    """Two decoupled double integrators (planar point mass), state
    [px, py, vx, vy], control [ax, ay], |a| <= umax; reaching the goal at
    rest in N dt = 4 s needs |a| >= 1.25 resp. 1.125 m/s^2 (bang-bang), so
    both axes saturate."""
    A = np.eye(4)
    A[0, 2] = A[1, 3] = dt
    B = np.array([[0.5 * dt**2, 0], [0, 0.5 * dt**2], [dt, 0], [0, dt]])
    d = dict(A=A, B=B, Q=np.zeros((4, 4)), R=1e-3 * np.eye(2),
             Qf=np.diag([100.0, 100.0, 100.0, 100.0]),
             x_ref=np.array([goal[0], goal[1], 0.0, 0.0]))
    return d, umax


def dense_qp(d, x0):
    """The box-LQ problem as a dense QP in U: 0.5 U^T H U + g^T U."""
    A, B = d["A"], d["B"]
    # x_k = Phi_k x0 + sum_j G_kj u_j
    Phi = [np.eye(NX)]
    for _ in range(N):
        Phi.append(A @ Phi[-1])
    G = np.zeros((N + 1, NX, N * NU))
    for k in range(1, N + 1):
        for j in range(k):
            G[k, :, j * NU:(j + 1) * NU] = np.linalg.matrix_power(A, k - 1 - j) @ B
    H = np.kron(np.eye(N), d["R"])
    g = np.zeros(N * NU)
    for k in range(N + 1):
        W = d["Qf"] if k == N else d["Q"]
        r = Phi[k] @ x0 - d["x_ref"]
        H += G[k].T @ W @ G[k]
        g += G[k].T @ W @ r
    return H, g


def projected_gradient(H, g, lo, hi, iters=200000):
    """Accelerated projected gradient (FISTA) for the box QP (reference)."""
    L = np.linalg.eigvalsh(H).max()
    x = y = np.zeros_like(g)
    t = 1.0
    for _ in range(iters):
        x_new = np.clip(y - (H @ y + g) / L, lo, hi)
        t_new = 0.5 * (1 + np.sqrt(1 + 4 * t * t))
        y = x_new + (t - 1) / t_new * (x_new - x)
        if np.max(np.abs(x_new - x)) < 1e-13:
            x = x_new
            break
        x, t = x_new, t_new
    return x


def test_box_limits_are_exact_and_optimal():
    d, umax = double_integrator()
    x0 = np.zeros(4)
    lo = jnp.full((N, NU), -umax)
    sol = ilqr(lin_dynamics, quad_cost, quad_terminal, jnp.asarray(x0),
               jnp.zeros((N, NU)), to_jnp(d), lo, -lo)
    U = np.asarray(sol.controls)
    assert bool(sol.converged), int(sol.status)
    assert int(sol.iterations) <= 6  # saturated after 1, optimal after 3, confirmed at 4
    assert np.all(np.abs(U) <= umax + 1e-9)
    # bang-bang-like structure: saturated at the start (accelerate towards
    # the goal at the limit) and at the end (braking at the limit).
    np.testing.assert_allclose(U[:5, 0], umax, atol=1e-12)
    np.testing.assert_allclose(U[-5:, 0], -umax, atol=1e-12)
    np.testing.assert_allclose(U[:5, 1], -umax, atol=1e-12)
    assert np.sum(np.isclose(np.abs(U), umax, atol=1e-12)) > N  # many saturated
    # optimal: equals the solution of the same QP by projected gradient.
    H, g = dense_qp(d, x0)
    ref = projected_gradient(H, g, -umax, umax).reshape(N, NU)
    np.testing.assert_allclose(U, ref, atol=1e-6)
    # the feedback gains vanish on saturated controls
    sat = np.isclose(np.abs(U), umax, atol=1e-12)
    assert np.all(np.asarray(sol.gains)[sat] == 0.0)


def test_solve_without_constraints_is_one_outer_iteration():
    """The augmented-Lagrangian front end on a problem without constraints."""
    d, x0 = random_lq(2)
    xs, us, _ = riccati(d, x0)
    problem = ocp.Problem(lin_dynamics, quad_cost, quad_terminal, N, NX, NU)
    sol = ocp.solve(problem, jnp.asarray(x0), jnp.zeros((N, NU)), to_jnp(d))
    assert bool(sol.converged) and int(sol.outer_iterations) == 1
    assert int(sol.inner_iterations) <= 2 and float(sol.max_violation) == 0.0
    np.testing.assert_allclose(sol.controls, us, atol=1e-10)
    assert sol.multipliers.stage_ineq.shape == (N, 0)


def test_iteration_limit_reports_max_iterations():
    """One iteration solves the LQ problem but cannot confirm convergence
    (also exercises the vmapped line search)."""
    d, x0 = random_lq(3)
    _, us, _ = riccati(d, x0)
    opts = ocp.ILQROptions(max_iterations=1, parallel_line_search=True)
    sol = ilqr(lin_dynamics, quad_cost, quad_terminal, jnp.asarray(x0),
               jnp.zeros((N, NU)), to_jnp(d), options=opts)
    assert int(sol.status) == ocp.Status.MAX_ITERATIONS and not bool(sol.converged)
    assert int(sol.iterations) == 1
    np.testing.assert_allclose(sol.controls, us, atol=1e-10)


@jax.custom_jvp
def _lying_norm(u):
    return 0.5 * u @ u


@_lying_norm.defjvp
def _lying_norm_jvp(primals, tangents):
    (u,), (du,) = primals, tangents
    return _lying_norm(u), -(u + 1.0) @ du  # wrong gradient: "descent" goes uphill


def lying_cost(x, u, k, d):
    return _lying_norm(u)


def test_wrong_gradient_reports_line_search_failure():
    d, x0 = random_lq(4)
    sol = ilqr(lin_dynamics, lying_cost, quad_terminal, jnp.asarray(x0),
               jnp.zeros((N, NU)), to_jnp(d))
    assert int(sol.status) == ocp.Status.LINE_SEARCH_FAILED and not bool(sol.converged)
    assert np.all(np.isfinite(np.asarray(sol.controls)))


def test_gains_given_are_kept_when_no_backward_pass_succeeds():
    """A solve that starts with its regularisation above the cap makes no
    backward pass: it returns the gains it was given (an outer loop's last
    policy), zeros when none were given, and says it failed."""
    from vlwip_jax.ocp.ilqr import ilqr_core

    d, x0 = random_lq(3)
    d = to_jnp(d)
    U = jnp.zeros((N, NU))
    K_prev = jnp.asarray(np.random.default_rng(0).normal(size=(N, NU, NX)))
    opts = ocp.ILQROptions()
    common = dict(options=opts, reg=jnp.asarray(10.0 * opts.reg_max))
    kept = ilqr_core(lin_dynamics, quad_cost, quad_terminal, jnp.asarray(x0), U, d, None, None,
                     gains=K_prev, **common)
    np.testing.assert_array_equal(kept.gains, K_prev)
    assert int(kept.status) != int(ocp.Status.CONVERGED)
    fresh = ilqr_core(lin_dynamics, quad_cost, quad_terminal, jnp.asarray(x0), U, d, None, None,
                      **common)
    np.testing.assert_array_equal(fresh.gains, 0.0)
    # with a usable regularisation the solve computes its own gains, whatever it was given
    solved = ilqr_core(lin_dynamics, quad_cost, quad_terminal, jnp.asarray(x0), U, d, None, None,
                       gains=K_prev, options=opts)
    _, _, K_ref = riccati(jax.tree_util.tree_map(np.asarray, d), x0)
    np.testing.assert_allclose(solved.gains, K_ref, rtol=1e-6, atol=1e-8)
