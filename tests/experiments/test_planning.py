"""experiments.planning: the task table, and requests refused before any solve."""

import pytest

from vlwip_jax import default_params
from vlwip_jax.experiments import contact_planning, planning
from vlwip_jax.experiments.common import RequestError
from vlwip_jax.tasks import TASKS

P = default_params()


def test_every_planner_is_a_task_of_the_task_table():
    assert set(planning.PLANNERS) == {"drive", "swingup", "jump"} <= set(TASKS)


@pytest.mark.parametrize("name, options, named", [
    ("fly", planning.PlanOptions(), "fly"),
    ("drive", planning.PlanOptions(gap_start=1.0), "gap"),
    ("drive", planning.PlanOptions(optimize_time="total"), "optimize-time"),
    ("jump", planning.PlanOptions(optimize_time="never"), "never"),
    ("jump", planning.PlanOptions(intervals=2), "2"),
    ("jump", planning.PlanOptions(solver="newton"), "newton"),
    ("drive", planning.PlanOptions(solver="shooting"), "scheduled jump"),
    ("jump", planning.PlanOptions(solver="shooting", contact_implicit=True), "scheduled jump"),
])
def test_bad_requests_are_refused(name, options, named):
    with pytest.raises(RequestError, match=named):
        planning.build_plan(name, P, options)


def test_jump_intervals_are_split_in_the_task_proportions():
    spec = planning.build_plan("jump", P, planning.PlanOptions(intervals=50))
    assert spec.phase.tolist() == [0] * 20 + [1] * 10 + [2] * 20
    assert spec.dts.sum() == pytest.approx(2.3)


@pytest.mark.parametrize("name, options, named", [
    ("drive", planning.PlanOptions(contact_implicit=True), "jump task only"),
    ("jump", planning.PlanOptions(step_height=0.2), "needs --contact-implicit"),
    ("jump", planning.PlanOptions(contact_implicit=True, optimize_time="phases"),
     "optimize-time phases is not available with --contact-implicit"),
    ("jump", planning.PlanOptions(contact_implicit=True, step_height=0.2, gap_end=2.0),
     "replaces the pit"),
    ("jump", planning.PlanOptions(contact_implicit=True, intervals=99), "whole number"),
    ("jump", planning.PlanOptions(contact_implicit=True, gap_start=1.5, gap_end=1.2),
     "--gap-end"),
])
def test_bad_contact_implicit_requests_are_refused(name, options, named):
    with pytest.raises(RequestError, match=named):
        planning.build_plan(name, P, options)


def test_contact_implicit_jump_takes_optimize_time_total():
    """``--contact-implicit --optimize-time`` chooses ``T``: the planner's
    timing is the contact one (the walk first, then the descent), not T3's."""
    options = planning.PlanOptions(contact_implicit=True, optimize_time="total")
    spec = planning.build_plan("jump", P, options)
    planner = planning._planner_of(spec)
    assert planner is planning.CONTACT_JUMP
    assert planner.optimize_time is contact_planning.optimize_contact_timing


def test_contact_implicit_jump_has_no_schedule_and_shapes_its_terrain():
    spec = planning.build_plan("jump", P, planning.PlanOptions(contact_implicit=True,
                                                               gap_start=0.9, gap_end=1.8))
    assert spec.problem.stage_ineq is None and spec.problem.stage_eq is None
    pit, step = spec.terrain.parts
    assert (float(pit.start), float(pit.end), float(step.rise)) == (0.9, 1.8, 0.0)
    spec = planning.build_plan("jump", P, planning.PlanOptions(contact_implicit=True,
                                                               step_height=0.2))
    pit, step = spec.terrain.parts
    assert (float(pit.depth), float(step.rise), float(step.position)) == (0.0, 0.2, 1.0)
    assert spec.gap is None
