"""experiments.planning: the task table, and requests refused before any solve."""

import pytest

from vlwip_jax import default_params
from vlwip_jax.experiments import planning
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
])
def test_bad_requests_are_refused(name, options, named):
    with pytest.raises(RequestError, match=named):
        planning.build_plan(name, P, options)


def test_jump_intervals_are_split_in_the_task_proportions():
    spec = planning.build_plan("jump", P, planning.PlanOptions(intervals=50))
    assert spec.phase.tolist() == [0] * 20 + [1] * 10 + [2] * 20
    assert spec.dts.sum() == pytest.approx(2.3)
