"""Session-wide test setup.

* float64: the physics checks compare against tolerances of 1e-6, the
  solvers' own (:mod:`vlwip_jax.ocp.problem`).
* T3, the jump over the pit, is solved once per run: :func:`jump_t3_plan`
  for the closed loops, and every other ``vlwip_jax.tasks.solve_jump`` on
  the task's own numbers from the naive guess (``vlwip plan jump``,
  :func:`vlwip_jax.control.jump.jump_plan`) returns that same solution.
"""

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)


def _same_data(a, b) -> bool:
    """Equal pytrees of concrete arrays (``False`` for traced ones)."""
    leaves_a, tree_a = jax.tree_util.tree_flatten(a)
    leaves_b, tree_b = jax.tree_util.tree_flatten(b)
    if tree_a != tree_b or any(isinstance(x, jax.core.Tracer) for x in leaves_a + leaves_b):
        return False
    return all(np.shape(x) == np.shape(y) and np.array_equal(x, y)
               for x, y in zip(leaves_a, leaves_b))


@pytest.fixture(scope="session", autouse=True)
def _t3_solved_once():
    """``vlwip_jax.tasks.solve_jump`` memoised for the session on calls with
    the default options (no warm start): a pure function of its data, so a
    repeated call returns the solution of the first. Traced calls (``jit``,
    ``vmap``) and any other arguments go straight through."""
    from vlwip_jax import tasks

    solve = tasks.solve_jump
    solved = []  # ((data, task), solution)

    def solve_once(data, task=tasks.JumpTask(), *args, **kwargs):
        if args or kwargs:
            return solve(data, task, *args, **kwargs)
        for (d, t), solution in solved:
            if t == task and _same_data(d, data):
                return solution
        solution = solve(data, task)
        if _same_data(data, data):  # concrete: remember it
            solved.append(((data, task), solution))
        return solution

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(tasks, "solve_jump", solve_once)
        yield


@pytest.fixture(scope="session")
def jump_t3_plan():
    """The converged T3 plan (task numbers, naive guess, one shooting solve): for
    the jump tracker's and the jump MPC's closed loops."""
    from vlwip_jax.control.jump import jump_plan
    from vlwip_jax.model.params import default_params
    from vlwip_jax.tasks import JumpTask

    return jump_plan(default_params(), JumpTask())


@pytest.fixture(scope="session")
def swingup_t2_plan():
    """The converged T2 plan, lift-off fixed at the window's end (where the
    lift-off optimisation ends, docs/planning.md): one continuation solve,
    shared by the swing-up closed loops."""
    import dataclasses

    from vlwip_jax.control.swingup import swingup_plan
    from vlwip_jax.model.params import default_params
    from vlwip_jax.tasks import SwingUpTask

    return swingup_plan(default_params(), dataclasses.replace(SwingUpTask(), liftoff_time=0.5))
