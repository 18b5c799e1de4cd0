"""One level of the contact-implicit jump by multiple shooting: the state
knots are unknowns (:func:`vlwip_jax.ocp.shooting.solve_shooting`), started
from :func:`straight_line_guess` (knots over the pit at standing height).

Kept so the measurement can be repeated: on the pit the Gauss-Newton step
does not close the defects (the contact model's linearisation holds over
about 1e-5 m), so :mod:`vlwip_jax.tasks.contact_jump`'s single-shooting walk
stays the method (``docs/planning.md``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.model.params import VLWIPParams, default_params
from vlwip_jax.model.state import S
from vlwip_jax.ocp.problem import ILQROptions, Solution, SolverOptions
from vlwip_jax.ocp.shooting import ShootingOptions, solve_shooting
from vlwip_jax.tasks.common import hold_control
from vlwip_jax.tasks.contact_jump import (ContactJumpData, ContactJumpTask, contact_jump_data,
                                          task_problem)

__all__ = ["straight_line_guess", "solve_level_shooting", "CONTACT_JUMP_SHOOTING_OPTIONS"]


def straight_line_guess(params: VLWIPParams, task: ContactJumpTask) -> np.ndarray:
    """State knots (N+1, 10) from the start to the goal along a straight line
    at standing height: ``x(t) = x_goal s(t / T)`` with the cubic ``s(r) = 3r^2
    - 2r^3`` (at rest at both ends), ``xd = dx/dt``, the wheel rolling
    (``phi = x / R_w``), leg at ``l_nominal``, upright, ``z = R_w`` -- also
    over the pit, where there is no floor.

    The standard naive start of a direct (multiple-shooting) method: it
    knows the start and the goal, nothing of the terrain between them, and
    nothing of when or whether to leave the ground (no take-off, touchdown or
    flight is encoded: every knot stands at wheel height). It is not a
    trajectory: over the pit the knots float, and the solver has to close
    those defects itself."""
    N, T = task.intervals, task.horizon
    r = np.linspace(0.0, 1.0, N + 1)
    X = np.tile(np.asarray(task.start_state(params), float), (N + 1, 1))
    X[:, S.x] = task.x_goal * (3 * r**2 - 2 * r**3)
    X[:, S.xd] = task.x_goal * (6 * r - 6 * r**2) / T
    X[:, S.phi] = X[:, S.x] / float(params.R_w)
    X[:, S.phid] = X[:, S.xd] / float(params.R_w)
    return X


# The multiple-shooting solve of a level (float64, as the single-shooting one)
CONTACT_JUMP_SHOOTING_OPTIONS = ShootingOptions(solver=SolverOptions(
    ilqr=ILQROptions(max_iterations=100), constraint_tol=1e-3, max_outer_iterations=20,
    max_total_iterations=300))


def solve_level_shooting(params: VLWIPParams | None, task: ContactJumpTask,
                         terrain_scale: float = 1.0, smoothing: float | None = None,
                         X_init=None, U_init=None,
                         options: ShootingOptions = CONTACT_JUMP_SHOOTING_OPTIONS
                         ) -> tuple[Solution, ContactJumpData]:
    """One level by multiple shooting (:func:`vlwip_jax.ocp.shooting.solve_shooting`,
    the state knots as unknowns): ``(solution, data)`` from the knots
    ``X_init`` (N+1, 10) (default :func:`straight_line_guess`) and controls
    ``U_init`` (N, 2) (default the naive ``u = [0, m_b g]``). The solution's
    states are a rollout of its controls (see there); ``status`` says whether
    the defects were closed. Measured on the pit: it was not
    (``docs/planning.md``)."""
    task = task.validate()
    params = default_params() if params is None else params
    data = contact_jump_data(params, task, terrain_scale, smoothing)
    dtype = jnp.result_type(float)
    X0 = jnp.asarray(straight_line_guess(params, task) if X_init is None else X_init, dtype)
    U0 = (jnp.broadcast_to(hold_control(data.params), (task.intervals, 2)) if U_init is None
          else jnp.asarray(U_init, dtype))
    x0 = jnp.asarray(task.start_state(params), dtype)
    problem = task_problem(task)
    sol = jax.block_until_ready(solve_shooting(problem, x0, U0, data, X0, options=options))
    return sol, data
