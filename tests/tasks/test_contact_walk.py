"""The annealing walk's solver settings per level, its acceptance test and its
refusals, without a solve (the whole walk, re-simulated, is in
``tests/experiments/test_contact_planning.py``)."""

import dataclasses

import pytest

from vlwip_jax.tasks import contact_jump as cj
from vlwip_jax.tasks import contact_walk as cw
from vlwip_jax.tasks.contact_annealing import ContactAnnealing

OPTIONS = cw.CONTACT_JUMP_SOLVER_OPTIONS
TASK = cj.ContactJumpTask()


def test_the_first_cold_level_keeps_the_given_options_unless_gentle_first():
    assert cw.level_options(TASK, OPTIONS, warm=False, final=False) == OPTIONS
    gentle = dataclasses.replace(TASK, annealing=ContactAnnealing(gentle_first=True))
    opts = cw.level_options(gentle, OPTIONS, warm=False, final=False)
    assert opts.penalty_scale < OPTIONS.penalty_scale
    assert opts.max_outer_iterations > OPTIONS.max_outer_iterations
    # still the cold level's first penalty and full budget
    assert opts.penalty_init == OPTIONS.penalty_init
    assert opts.max_total_iterations == OPTIONS.max_total_iterations


def test_warm_levels_start_at_the_warm_penalty_and_intermediate_ones_get_the_smaller_budget():
    a = TASK.annealing
    middle = cw.level_options(TASK, OPTIONS, warm=True, final=False)
    last = cw.level_options(TASK, OPTIONS, warm=True, final=True)
    for opts in (middle, last):
        assert opts.penalty_init == a.warm_penalty
        assert opts.penalty_scale < OPTIONS.penalty_scale
    assert middle.max_total_iterations == min(OPTIONS.max_total_iterations,
                                              a.intermediate_iterations)
    assert last.max_total_iterations == OPTIONS.max_total_iterations
    # the inner solver and the feasibility test are the caller's
    assert middle.ilqr == OPTIONS.ilqr and middle.constraint_tol == OPTIONS.constraint_tol


@pytest.mark.parametrize("final_violation", [None, 0.02, 5e-3])
def test_the_last_level_is_accepted_at_its_own_violation_or_the_solvers(final_violation):
    task = dataclasses.replace(TASK, annealing=ContactAnnealing(final_violation=final_violation))
    expected = OPTIONS.constraint_tol if final_violation is None else final_violation
    assert cw.final_level_tolerance(task, OPTIONS) == expected


def test_an_unknown_warm_start_is_refused_by_name_before_any_solve():
    with pytest.raises(ValueError, match="'knots'"):
        cw.solve_contact_jump(task=TASK, warm="knots")
