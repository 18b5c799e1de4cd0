"""The T3 MPC (vlwip_jax.control.jump_mpc): the knot schedule, its problem
against the planner's, and the closed loop over C MuJoCo's real pit."""


import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax import tasks as ot
from vlwip_jax.control.jump import jump_metrics
from vlwip_jax.control.jump_mpc import JumpMPCSettings, jump_mpc_controller, schedule
from vlwip_jax.ocp.realtime import with_rti
from vlwip_jax.model.params import default_params
from vlwip_jax.ocp.augmented_lagrangian import constraint_values
from vlwip_jax.ocp.ilqr import rollout, trajectory_cost
from vlwip_jax.sim import closed_loop, mujoco_model
from vlwip_jax.tasks import JumpTask
from vlwip_jax.tasks import jump as jump_task

P = default_params()
TASK = JumpTask()
T, T_TO, T_TD = 2.3, 0.92, 1.38  # the default plan's schedule (40/20/40 of 2.3 s)


def test_schedule_at_the_start_is_the_planners_split():
    phase, dt = schedule(jnp.asarray(0.0), T_TO, T_TD, T, 100, 0.5)
    np.testing.assert_array_equal(phase, ot.jump_phase_labels(TASK))
    np.testing.assert_allclose(dt, ot.jump_interval_dts(ot.jump_data(P, TASK), TASK), rtol=1e-12)


@pytest.mark.parametrize("t", [0.3, 0.9, 0.919, 1.0, 1.37, 1.5, 2.29, 3.0])
def test_schedule_keeps_the_knots_and_shifts_the_phase_limits(t):
    N, post_min = 60, 0.5
    phase, dt = (np.asarray(a) for a in schedule(jnp.asarray(t), T_TO, T_TD, T, N, post_min))
    assert phase.shape == dt.shape == (N,)
    assert np.all(np.diff(phase) >= 0) and np.all(dt > 0)
    # every phase with time left has a knot, the others none
    left = [max(T_TO - t, 0), max(T_TD - max(t, T_TO), 0), max(T - max(t, T_TD), post_min)]
    for i, r in enumerate(left):
        n = int(np.sum(phase == i))
        assert (n >= 1) == (r > 0), (i, n, r)
        if n:  # the knots of a phase cover exactly its time left
            assert np.sum(dt[phase == i]) == pytest.approx(r, rel=1e-12)


def test_schedule_problem_equals_the_planners_problem_on_its_split():
    """Same rollout, cost and constraint rows as ``jump_problem`` (KKT model)
    when the schedule is the planner's: one builder, two dynamics."""
    data = ot.jump_data(P, TASK)
    phase, dt = schedule(jnp.asarray(0.0), T_TO, T_TD, T, 100, 0.5)
    sdata = ot.jump_schedule_data(data, phase, dt)
    rng = np.random.default_rng(1)
    U = jnp.asarray(np.array([0.0, float(P.m_b * P.g)]) + rng.normal(size=(100, 2)) * [1.0, 20.0])
    x0 = jump_task._start_state10(data.params)
    for problem, d in ((ot.jump_problem(), data), (ot.fast_jump_schedule_problem(100), sdata)):
        X = rollout(problem.dynamics, x0, U, d)
        vals = constraint_values(problem, X, U, d)
        cost = trajectory_cost(problem.stage_cost, problem.terminal_cost, X, U, d)
        if problem is ot.jump_problem():
            ref = (X, vals, cost)
        else:
            np.testing.assert_allclose(X, ref[0], atol=1e-8)
            for a, b in zip(jax.tree_util.tree_leaves(vals), jax.tree_util.tree_leaves(ref[1])):
                np.testing.assert_allclose(a, b, atol=1e-8)
            np.testing.assert_allclose(cost, ref[2], rtol=1e-12)
    # the flight really flies (the split is not all ground)
    assert np.ptp(np.asarray(ref[0])[40:61, 6]) > 0


def test_settings_are_validated():
    with pytest.raises(ValueError, match="intervals"):
        JumpMPCSettings(intervals=2).validate()
    with pytest.raises(ValueError, match="contact_height"):
        JumpMPCSettings(contact_height=0.05, airborne_height=0.02).validate()
    with pytest.raises(ValueError, match="post_min"):
        JumpMPCSettings(post_min=-1.0).validate()
    with pytest.raises(ValueError, match="tolerance"):
        with_rti(JumpMPCSettings(), tolerance=0.0).validate()
    with pytest.raises(ValueError, match="stationarity"):
        with_rti(JumpMPCSettings(), stationarity=np.nan).validate()


@pytest.mark.slow
def test_jump_mpc_clears_the_real_pit_and_rests_at_the_goal(jump_t3_plan):
    """C MuJoCo, pit scene, box inertia, 100 Hz, 3.5 s, the default settings
    (iterations to a plan feasible to 1e-3 within a budget, 50 knots): the
    MPC jumps the pit, lands past g+ and stops upright within 1 cm of x =
    2.5 (issue 16's target); every step either applied a plan within the
    tolerance or is counted as a fallback, no step spent more than the
    budget, and few ran out of it (measured: 2 of 350, 1.6 iterations per
    step); then a NaN observation gives a finite control, flagged as a
    fallback."""
    settings = JumpMPCSettings()
    assert settings.rti.tolerance == 1e-3
    # StepInfo.converged at the tolerance itself: "applied a plan within 1e-3"
    c = jump_mpc_controller(P, jump_t3_plan, period=0.01, task=TASK,
                            settings=with_rti(settings, converged_violation=1e-3))
    scene = mujoco_model.make_scene(
        P, "pit", terrain=TASK.terrain(),
        geometry=mujoco_model.RobotGeometry(body_inertia="box"))
    ep = closed_loop.run_mujoco(c, scene, TASK.start_state(P), 3.5)
    m = jump_metrics(ep.states, P, TASK)
    print(f"\n{m}, fallbacks {int(ep.fallback.sum())}, iterations mean "
          f"{ep.iterations.mean():.2f} max {ep.iterations.max()}, "
          f"step ms median {1e3 * np.median(ep.step_time):.2f}")
    R = float(P.R_w)
    assert m["min_z_over_gap"] >= R - 0.02 and m["airborne_steps"] > 20
    assert m["success"], m
    assert m["x_error"] <= 0.01
    assert np.all(np.isfinite(ep.controls))
    assert np.all(np.abs(ep.controls) <= np.array([float(P.tau_max), float(P.f_max)]) + 1e-9)
    # every step: a plan within the tolerance applied, or a counted fallback
    assert np.all(ep.converged != ep.fallback)
    assert np.all((ep.iterations >= 1) & (ep.iterations <= settings.rti.iterations))
    assert np.all(ep.iterations[ep.fallback] == settings.rti.iterations)
    assert int(ep.fallback.sum()) <= 10 and ep.iterations.mean() < 3.0
    step = jax.jit(c.step)
    s = c.init(jnp.asarray(TASK.start_state(P)))
    s, u, info = step(s, jnp.full(10, jnp.nan), 0.0)
    assert np.all(np.isfinite(np.asarray(u))) and bool(info.fallback)
    assert int(s.fallbacks) == 1
