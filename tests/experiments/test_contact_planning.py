"""experiments.contact_planning: the independent open-loop re-simulation of a
contact-implicit plan, and (slow) the whole walk over the real pit judged by it."""

import dataclasses
import json
import jax
import jax.numpy as jnp
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from vlwip_jax import default_params  # noqa: E402
from vlwip_jax.experiments import contact_episodes, contact_planning  # noqa: E402
from vlwip_jax.model.state import S  # noqa: E402
from vlwip_jax.ocp.augmented_lagrangian import max_violation  # noqa: E402
from vlwip_jax.ocp.continuation import warm_start  # noqa: E402
from vlwip_jax.ocp.ilqr import rollout as ocp_rollout  # noqa: E402
from vlwip_jax.tasks import contact_jump as cj  # noqa: E402
from vlwip_jax.tasks import contact_walk as cw  # noqa: E402
from vlwip_jax.tasks.clearance import RIM_MARGIN  # noqa: E402

P = default_params()


def test_resimulation_agrees_with_the_planner_and_judges_a_robot_that_stays_home():
    """Standing still under ``u = [0, m_b g]``: the planner's knots (its own
    rollout through the Problem) and the simulator's agree, and the check
    says the pit was not cleared and the goal not reached."""
    task = contact_planning.contact_task()
    prob = cj.contact_jump_problem(task.intervals, task.substeps, task.physics_step)
    U = np.tile([0.0, float(P.m_b * P.g)], (task.intervals, 1))
    X = jax.jit(lambda U: ocp_rollout(prob.dynamics, jnp.asarray(task.start_state(P)), U,
                                      cj.contact_jump_data(P, task)))(jnp.asarray(U))
    check = contact_planning.resimulate(P, task, np.asarray(X), U)
    assert check.knot_error < 1e-9
    assert check.states.shape == (task.intervals * task.substeps + 1, 10)
    assert not check.cleared and not check.success
    assert check.final_x_error == pytest.approx(task.x_goal, abs=1e-6)
    assert check.flights == []  # it never left the ground
    np.testing.assert_allclose(check.wheel_force[-1, 1], float(P.m_t * P.g), rtol=1e-6)


@pytest.mark.slow
def test_first_annealing_level_plan_is_physical_when_re_simulated():
    """The walk's first level (the pit at 3 % of its depth, the simulator's
    contact settings) from the naive guess: feasible, and its controls
    replayed open loop in the JAX simulator on that terrain reproduce the
    plan's knots and end within 5 cm of the goal, upright."""
    task = contact_planning.contact_task()
    scale, smoothing = cj.DEPTH_ANNEALING.levels[0]
    sol, data = cw.solve_level(P, task, scale, smoothing)
    assert float(sol.max_violation) <= task.annealing.accept_violation
    check = contact_planning.resimulate(P, task, np.asarray(sol.states),
                                        np.asarray(sol.controls), terrain_scale=scale)
    assert check.knot_error < 1e-6
    assert check.final_x_error <= contact_planning.GOAL_TOLERANCE
    assert abs(check.final_theta) <= contact_planning.UPRIGHT_TOLERANCE
    assert check.final_speed <= 0.05
    # it crossed the (shallow) pit on its own: no knot of the plan told it how
    assert check.states[-1, S.x] > task.gap_end
    # the walk's warm start: the plan's own policy (gains from a backward pass
    # at the plan, not the solver's last inner solve, which may end with none)
    assert float(np.max(np.abs(np.asarray(sol.gains)))) > 1.0
    prob = cj.contact_jump_problem(task.intervals, task.substeps, task.physics_step)
    U = jax.jit(lambda d: warm_start(prob, sol.states[0], sol, d))(data)
    np.testing.assert_allclose(U, sol.controls, atol=1e-9)
    # the walk's last resort (ContactAnnealing.final_rollout): that policy
    # rolled out with no solve, judged on the level it is rolled out on. On
    # its own level it is the plan again; on the real pit (the last level)
    # it runs into the pit, and its violation says so
    x0 = sol.states[0]
    same = cw._rolled_out(prob, x0, sol, data)
    np.testing.assert_allclose(same.states, sol.states, atol=1e-9)
    assert float(same.max_violation) == pytest.approx(float(sol.max_violation), abs=1e-9)
    assert int(same.inner_iterations) == 0 and not bool(same.converged)
    real = cj.contact_jump_data(P, task, *task.annealing.steps()[-1][:2])
    deep = cw._rolled_out(prob, x0, sol, real)
    np.testing.assert_allclose(deep.states, ocp_rollout(prob.dynamics, x0, deep.controls, real),
                               atol=1e-12)
    assert float(deep.max_violation) == pytest.approx(
        float(max_violation(prob, deep.states, deep.controls, real)), rel=1e-12)
    assert float(deep.max_violation) > cw.final_level_tolerance(task, cw.CONTACT_JUMP_SOLVER_OPTIONS)
    assert float(np.min(np.asarray(deep.states)[:, S.z])) < float(P.R_w) - 0.1  # in the pit


def test_a_plan_file_without_gains_or_flight_is_refused(tmp_path):
    task = contact_planning.contact_task()
    N = task.intervals
    t = np.linspace(0.0, task.horizon, N + 1)
    arrays = dict(t=t, states=np.zeros((N + 1, 10)), controls=np.zeros((N, 2)),
                  phase=np.zeros(N, np.int64))
    np.savez(tmp_path / "t3.npz", **arrays)
    with pytest.raises(ValueError, match="no gains"):
        contact_planning.load_tracker_plan(tmp_path / "t3.npz", task)
    np.savez(tmp_path / "ground.npz", gains=np.zeros((N, 2, 10)), **arrays)
    with pytest.raises(ValueError, match="no flight"):
        contact_planning.load_tracker_plan(tmp_path / "ground.npz", task)
    arrays["phase"] = np.repeat([0, 1, 2], [40, 20, 40])
    np.savez(tmp_path / "ok.npz", gains=np.zeros((N, 2, 10)), **arrays)
    plan = contact_planning.load_tracker_plan(tmp_path / "ok.npz", task)
    assert plan.K.shape == (N, 2, 10) and plan.phase[50] == 1


@pytest.mark.slow
def test_the_default_walk_jumps_the_real_pit_when_re_simulated():
    """The whole default walk (the virtual floor priced up, softened, removed;
    7-18 min on one core): its last level is the simulator's own settings
    with no assist, and the plan's controls replayed open loop in the JAX
    simulator cross the real pit (1 m deep) in one flight that no knot was
    told about, end within 5 cm of the goal, upright, and clear the pit: the
    wheel's disc touches nothing deeper than the rim's first millimetres
    (``cleared``, :func:`vlwip_jax.tasks.clearance.pit_clearance`; measured
    1.2 mm, docs/planning.md); tracked in C MuJoCo it clears the pit and comes
    to rest near the goal."""
    task = contact_planning.contact_task()
    res = cw.solve_contact_jump(P, task)
    if not res.reached_final:
        # the walk's path is rounding-sensitive: on some CPUs (measured: an AMD
        # Zen 3, no AVX-512) it stops short of the last level (docs/planning.md,
        # "This machine and the default walk"). Its records must agree.
        last = res.levels[-1]
        assert not (last.accepted and not np.isfinite(last.assist_price)
                    and last.terrain_scale == 1.0)
        pytest.xfail(f"the default walk stopped short of the simulator's settings on this CPU "
                     f"after {len(res.levels)} solves (last: {res.levels[-1].status}, "
                     f"violation {res.levels[-1].max_violation:.3g})")
    assert res.levels[-1].accepted
    assert not np.isfinite(res.levels[-1].assist_price)  # no assist at the end
    check = contact_planning.resimulate(P, task, np.asarray(res.solution.states),
                                        np.asarray(res.solution.controls))
    assert check.knot_error < 1e-6
    assert check.final_x_error <= contact_planning.GOAL_TOLERANCE
    assert abs(check.final_theta) <= contact_planning.UPRIGHT_TOLERANCE
    assert check.cleared and check.contact_depth <= RIM_MARGIN
    over = [f for f in check.flights
            if f.takeoff_x < task.gap_start + 0.1 and f.touchdown_x > task.gap_end - 0.2]
    assert over, check.flights
    # the same plan tracked by its LQR in C MuJoCo's pit scene (the box's
    # inertia, the tracker's own clock): it clears the real pit and comes to
    # rest within 10 cm of the goal (`vlwip mpc jump --contact-implicit`)
    plan = contact_planning.tracker_plan(task, res, P)
    episode = contact_episodes.track_contact_plan(P, task, plan)
    summary = episode.summary
    assert summary["success"], episode.failure
    assert summary["cleared"] and summary["x_error"] <= 0.10
    assert summary["final_speed"] <= 0.05 and abs(summary["final_theta"]) <= 0.05


def test_a_plan_on_another_grid_is_tracked_on_its_own_grid(tmp_path):
    """A plan of ``--optimize-time`` has its own ``T`` and ``N`` (whole 1 ms
    steps per interval): the tracker loads it on that grid; a grid of partial
    physics steps is refused."""
    task = contact_planning.contact_task()
    N = 107  # 2.461 s of 23 ms intervals
    t = np.arange(N + 1) * 0.023
    arrays = dict(t=t, states=np.zeros((N + 1, 10)), controls=np.zeros((N, 2)),
                  gains=np.zeros((N, 2, 10)), phase=np.repeat([0, 1, 2], [40, 20, N - 60]))
    np.savez(tmp_path / "own.npz", **arrays)
    plan = contact_planning.load_tracker_plan(tmp_path / "own.npz", task)
    assert plan.U.shape == (N, 2)
    grid = contact_planning.plan_task_of(task, t)
    assert (grid.intervals, grid.substeps, grid.horizon) == (N, 23, round(N * 0.023, 12))
    arrays["t"] = np.linspace(0.0, 2.4605, N + 1)
    np.savez(tmp_path / "partial.npz", **arrays)
    with pytest.raises(ValueError, match="whole number"):
        contact_planning.load_tracker_plan(tmp_path / "partial.npz", task)


def _write_summary(folder, task, **extra):
    summary = dict(contact_implicit=True, terrain=contact_planning.terrain_entries(task),
                   x_goal_m=task.x_goal, horizon_s=task.horizon, intervals=task.intervals)
    if task.contact_sweeps != 1:  # older summaries do not have it: 1
        summary["contact_sweeps"] = task.contact_sweeps
    summary.update(extra)
    (folder / "summary.json").write_text(json.dumps(summary))
    return folder / "plan.npz"


@pytest.mark.parametrize("changes", [
    dict(gap_start=0.9, gap_end=1.6, pit_depth=0.8, x_goal=2.6),
    dict(gap_end=2.7, x_goal=3.7, horizon=2.53, intervals=110),
    dict(step_height=0.2, landing_margin=0.0),
    dict(gap_end=2.0, x_goal=3.0, contact_sweeps=4),
])
def test_a_plan_files_task_is_read_back_from_the_summary_beside_it(tmp_path, changes):
    """The tracker takes the pit, goal and grid a plan was made for from the
    summary the planner writes beside ``plan.npz`` (not the default pit)."""
    task = dataclasses.replace(contact_planning.contact_task(), **changes).validate()
    assert contact_planning.plan_file_task(_write_summary(tmp_path, task)) == task


def test_a_plan_file_with_no_usable_summary_is_refused(tmp_path):
    with pytest.raises(ValueError, match="no summary.json"):
        contact_planning.plan_file_task(tmp_path / "plan.npz")
    task = contact_planning.contact_task()
    with pytest.raises(ValueError, match="not that of a --contact-implicit"):
        contact_planning.plan_file_task(_write_summary(tmp_path, task, contact_implicit=False))
    with pytest.raises(ValueError, match="no usable task.*x_goal_m"):
        contact_planning.plan_file_task(_write_summary(tmp_path, task, x_goal_m=None))
    with pytest.raises(ValueError, match="'pit' is \\[1.0\\]"):
        bad = contact_planning.terrain_entries(task) | {"pit": [1.0]}
        contact_planning.plan_file_task(_write_summary(tmp_path, task, terrain=bad))
    with pytest.raises(ValueError, match="gap_end"):  # the task's own check
        bad = contact_planning.terrain_entries(task) | {"pit": [1.5, 1.0]}
        contact_planning.plan_file_task(_write_summary(tmp_path, task, terrain=bad))
    with pytest.raises(ValueError, match="contact_sweeps must be an int >= 1, got 0"):
        contact_planning.plan_file_task(_write_summary(tmp_path, task, contact_sweeps=0))
    with pytest.raises(ValueError, match="'contact_sweeps' is 'four'"):
        contact_planning.plan_file_task(_write_summary(tmp_path, task, contact_sweeps="four"))
