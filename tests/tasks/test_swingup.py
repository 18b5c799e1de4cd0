"""T2, the swing-up from the support wheels (vlwip_jax.tasks.swingup): the
lying phase's physics against the generic KKT model and the plan (slow: a
multiple-shooting solve and the continuation of solves it replaces)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax import tasks
from vlwip_jax.model import dynamics, reduced
from vlwip_jax.model.params import default_params
from vlwip_jax.model.state import Y, lift_ground_state
from vlwip_jax.tasks.checks import check_swingup_plan

P = default_params()
TASK = tasks.SwingUpTask()
KNOT_ATOL = 1e-3  # m, rad: two solves' plans at tolerance 1e-5 (measured 4e-5, docs/planning.md)


def test_lying_dynamics_hold_the_pitch_with_the_kkt_support_force():
    """With the support force lambda_s through the Jacobian of z + d cos(theta),
    the KKT ground model gives thetadd = 0 and the closed form's xdd, ldd and
    ground force; the support does not act on l."""
    rng = np.random.default_rng(0)
    for _ in range(20):
        y = jnp.asarray([rng.normal(), rng.uniform(0.25, 0.75), rng.uniform(-1.4, -0.3),
                         rng.normal() * 3, rng.normal(), 0.0])
        u = jnp.asarray([rng.normal() * 5, rng.normal() * 80])
        acc, lam, lam_s = reduced.lying_dynamics(P, y, u)
        q, qd = dynamics.split_state(lift_ground_state(P, y))
        force = lam_s * jnp.asarray([0, 1, 0, 0, -P.support_distance * jnp.sin(y[Y.theta])])
        ref = dynamics.ground_dynamics(P, q, qd, u, force)
        assert abs(float(ref.qdd[4])) < 1e-9  # the pitch is held
        np.testing.assert_allclose(acc[:2], ref.qdd[jnp.array([0, 3])], atol=1e-9)
        np.testing.assert_allclose(lam, ref.lam, atol=1e-9)
        assert float(acc[2]) == 0.0
    # lying at rest in pitch the body presses on the support: lambda_s > 0
    y0, U0 = tasks.swingup_initial_guess(P, TASK)
    np.testing.assert_allclose(y0, [0, 0.5, TASK.theta0, 3.0, 0, 0])
    assert float(reduced.lying_dynamics(P, y0, tasks.hold_control(P))[2]) > 0.0
    assert U0.shape == (TASK.intervals, 2)


def test_task_numbers_are_validated():
    for bad in (dict(liftoff_window=(0.0, 6.0)), dict(liftoff_time=0.7),
                dict(intervals_lying=0), dict(theta0=0.2)):
        with pytest.raises(ValueError):
            dataclasses.replace(TASK, **bad).validate(P)


@pytest.fixture(scope="module")
def plan():
    with jax.enable_x64(True):
        data = tasks.swingup_data(P, TASK, 0.25)
        res = tasks.solve_swingup(data, TASK)
    return data, res.solution


@pytest.mark.slow
def test_plan_converges_and_passes_the_independent_check(plan):
    """The default solve (one multiple-shooting solve from the naive knots,
    the continuation only if it fails): the plan converges, and re-integrated exactly with the generic KKT model it
    lands on its knots, the support pushes (>= 0) inside every lying interval
    and the body never falls back on it."""
    data, sol = plan
    assert bool(sol.converged) and float(sol.max_violation) <= 1e-4
    states = np.asarray(lift_ground_state(data.params, sol.states))
    controls = np.asarray(sol.controls)
    lying = tasks.swingup_phase_labels(TASK) == tasks.SUPPORT_PHASE
    dts = np.asarray(tasks.swingup_interval_dts(data, TASK))
    check = check_swingup_plan(P, states, controls, lying, dts, TASK.theta0)
    assert check.defect_max < 0.05  # one RK4 step per interval against the fine one
    assert check.support_min >= 0.0
    assert check.theta_drop <= 1e-6  # theta >= theta0 inside every free interval
    assert check.goal_error <= 1e-4 and check.limit_violation <= 1e-4
    assert check.friction_violation <= 1e-3 and check.lambda_z_min > 0.0
    # lying: theta held, the support force positive; free: no support force
    k = TASK.intervals_lying
    np.testing.assert_allclose(states[:k + 1, 4], TASK.theta0, atol=1e-12)
    np.testing.assert_allclose(states[:k + 1, 9], 0.0, atol=1e-12)
    support = tasks.support_forces(data.params, sol.states, sol.controls, TASK)
    assert np.all(support[:k] > 0.0) and np.all(support[k:] == 0.0)
    np.testing.assert_allclose(support, check.support, rtol=1e-8, atol=1e-8)
    # upright at the end
    assert abs(states[-1, 4]) < 1e-4 and abs(states[-1, 5]) < 1e-4


@pytest.mark.slow
def test_one_shooting_solve_reaches_the_continuations_optimum(plan):
    """From the naive knots (the start state at every knot, the guess
    policy's controls) one multiple-shooting solve, no continuation, lands on
    the optimum of the walk in the free phase's duration: the same cost and
    the same swing (pitch and leg at every knot)."""
    data, _ = plan
    with jax.enable_x64(True):
        one = tasks.solve_swingup(data, TASK, method="shooting")
        walk = tasks.solve_swingup(data, TASK, method="continuation")
    assert int(one.solves) == 1 and bool(one.solution.converged)
    assert bool(walk.solution.converged) and int(walk.solves) > 1
    assert float(one.solution.max_violation) <= 1e-5
    a, b = float(one.solution.cost), float(walk.solution.cost)
    assert abs(a - b) <= 1e-4 * b, (a, b)
    Xa, Xb = np.asarray(one.solution.states), np.asarray(walk.solution.states)
    np.testing.assert_allclose(Xa[:, [Y.l, Y.theta]], Xb[:, [Y.l, Y.theta]], atol=KNOT_ATOL)


@pytest.mark.slow
@pytest.mark.parametrize("changes, liftoff", [({}, 0.0), ({}, 0.5),
                                              (dict(theta0=-1.3), 0.25),
                                              (dict(speed=4.0, horizon=4.0), 0.4)])
def test_one_solve_converges_across_the_window_and_variants(changes, liftoff):
    """The one solve from the naive knots, at the lift-off window's ends and on
    variants of the task (lower start pitch; faster and shorter), converges
    without the walk, and its plan passes the independent check. (With trial
    gaps allowed at 10x the naive knots' it failed at 0.5 s where a
    rounding-level change of the model's code flipped it: docs/planning.md.)"""
    task = dataclasses.replace(TASK, **changes)
    with jax.enable_x64(True):
        data = tasks.swingup_data(P, task, liftoff)
        sol = tasks.solve_swingup_shooting(data, task)
    assert bool(sol.converged) and float(sol.max_violation) <= 1e-5, (
        int(sol.status), float(sol.max_violation))
    states = np.asarray(lift_ground_state(data.params, sol.states))
    lying = tasks.swingup_phase_labels(task) == tasks.SUPPORT_PHASE
    dts = np.asarray(tasks.swingup_interval_dts(data, task))
    check = check_swingup_plan(P, states, np.asarray(sol.controls), lying, dts, task.theta0)
    # one RK4 step per interval against the fine integration: the free phase's
    # 50-63 ms steps fit the faster swings less well (0.03 at lift-off 0.5 s,
    # 0.23 at 0.0 s)
    assert check.defect_max < 0.3, check.defect_max
    assert check.support_min >= 0.0 and check.theta_drop <= 1e-6, check
    assert check.goal_error <= 1e-4 and check.limit_violation <= 1e-4, check


@pytest.mark.slow
def test_liftoff_gradient_matches_central_differences_of_resolves(plan):
    """dJ*/dt_liftoff by the envelope theorem against central differences of
    full re-solves at t_liftoff +- 0.01 s."""
    data, sol = plan
    grad = float(tasks.liftoff_gradient(data, sol, TASK))
    eps = 0.01
    costs = []
    with jax.enable_x64(True):
        for t in (0.25 - eps, 0.25 + eps):
            res = tasks.solve_swingup(tasks.swingup_data(P, TASK, t), TASK)
            assert bool(res.solution.converged)
            costs.append(float(res.solution.cost))
    fd = (costs[1] - costs[0]) / (2 * eps)
    assert np.sign(grad) == np.sign(fd)
    assert abs(grad - fd) <= 0.3 * abs(fd) + 1e-3, (grad, fd)


# -- the MPC's problem: the schedule as data ------------------------------------------

def test_schedule_starts_on_the_plans_knots_and_shifts_with_time():
    """At t = 0 with the plan's step ratio (56.25 / 25 ms) the MPC's knots
    are the plan's (20 lying, 80 free); later the lying knots shrink with the
    time left, every step covers [t, max(T, t + horizon_min)], the lift-off
    knot sits at t_liftoff; after it no knot lies; after T the horizon
    recedes at horizon_min."""
    T, N = TASK.horizon, TASK.intervals
    data = tasks.swingup_data(P, TASK, 0.5)
    plan_dts = np.asarray(tasks.swingup_interval_dts(data, TASK))
    weight = (4.5 / 80) / (0.5 / 20)
    lying, dt = tasks.swingup_schedule(0.0, 0.5, T, N, 1.0, weight)
    np.testing.assert_array_equal(np.asarray(lying), tasks.swingup_phase_labels(TASK) == 3)
    np.testing.assert_allclose(np.asarray(dt), plan_dts, atol=1e-12)
    for t in (0.03, 0.2, 0.49):
        lying, dt = (np.asarray(a) for a in tasks.swingup_schedule(t, 0.5, T, N, 1.0, weight))
        n = int(lying.sum())
        assert 1 <= n < 20 and np.all(lying[:n]) and not np.any(lying[n:])
        assert abs(t + dt[:n].sum() - 0.5) < 1e-12 and abs(t + dt.sum() - T) < 1e-12
    for t, end in ((0.6, T), (4.5, 5.5), (6.0, 7.0)):
        lying, dt = (np.asarray(a) for a in tasks.swingup_schedule(t, 0.5, T, N, 1.0, weight))
        assert not lying.any() and abs(t + dt.sum() - end) < 1e-12


def test_schedule_problem_has_the_planners_rows_on_the_plans_knots():
    """On the plan's own schedule the MPC's problem (phases and steps as
    data) gives the planner's dynamics, costs and constraint rows, row for
    row: a plan's multipliers carry over."""
    from vlwip_jax.ocp import augmented_lagrangian as al
    from vlwip_jax.ocp.ilqr import rollout

    data = tasks.swingup_data(P, TASK, 0.5)
    y0, U = tasks.swingup_initial_guess(P, TASK, data)
    planner = tasks.swingup_problem(TASK)
    mpc = tasks.swingup_schedule_problem(TASK.intervals)
    sched = tasks.swingup_schedule_data(data, tasks.swingup_phase_labels(TASK) == 3,
                                        tasks.swingup_interval_dts(data, TASK))
    X = rollout(planner.dynamics, y0, U, data)
    np.testing.assert_allclose(rollout(mpc.dynamics, y0, U, sched), X, atol=1e-12)
    for a, b in zip(jax.tree_util.tree_leaves(al.constraint_values(planner, X, U, data)),
                    jax.tree_util.tree_leaves(al.constraint_values(mpc, X, U, sched))):
        np.testing.assert_allclose(a, b, atol=1e-12)
