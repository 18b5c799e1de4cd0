"""Problem container, solver options and result types of the trajectory optimiser.

A discrete-time, finite-horizon optimal-control problem with ``N`` intervals,
state ``x`` of size ``n`` and control ``u`` of size ``m``::

    minimise    sum_{k=0}^{N-1} l(x_k, u_k, k, data) + l_f(x_N, data)
    subject to  x_0 = x0,
                x_{k+1} = f(x_k, u_k, k, data)              k = 0 .. N-1
                lower(k, data) <= u_k <= upper(k, data)     (box, handled exactly)
                c(x_k, u_k, k, data) <= 0                   (stage inequalities)
                h(x_k, u_k, k, data)  = 0                   (stage equalities)
                c_f(x_N, data) <= 0,  h_f(x_N, data) = 0    (terminal constraints)

Everything except the box is handled by the augmented Lagrangian
(:mod:`vlwip_jax.ocp.augmented_lagrangian`). ``data`` is any pytree of arrays
(start state, goal, phase limits, model parameters, ...) passed to every
function at solve time; the solver can be ``vmap``-ed over it with a single
compilation.

Conventions every user function must follow:

* ``k`` is a traced ``int32`` scalar (``0 <= k < N``); use ``jnp.where`` on it
  to switch constraints on and off per knot ("masks"): an inactive inequality
  row should return a negative number (e.g. ``-1.0``), an inactive equality
  row ``0.0``. The number of rows must not depend on ``k``.
* Stage constraints at ``k = 0`` act on the given start state, which the
  solver cannot change: mask pure state constraints there. State constraints
  on ``x_N`` belong in ``terminal_ineq`` / ``terminal_eq``.
* Every function must be a pure ``jax.numpy`` function (it is traced, vmapped
  over time and differentiated twice for costs, once for dynamics and
  constraints).

Floating point: the solver runs in the dtype of ``x0``/``U``. Use float64
(``jax.config.update("jax_enable_x64", True)``): the Riccati recursion with
augmented-Lagrangian penalties up to ``1e8`` and the tolerances of
:class:`SolverOptions` (``1e-6`` violation) are not meaningful in float32
(it runs, but e.g. the feasible pendulum test problem then ends with
``Status.INFEASIBLE``).
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any, Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp

__all__ = [
    "Problem", "Status", "ILQROptions", "SolverOptions", "ILQRSolution",
    "Multipliers", "Solution", "control_limits",
]


@dataclasses.dataclass(frozen=True, eq=False)
class Problem:
    """The functions and sizes of an optimal-control problem (static).

    A ``Problem`` is a static argument of the jitted solvers: it is hashed by
    identity, so build it once and reuse the same object (each new object
    compiles anew). All problem *numbers* that change between solves belong
    in the ``data`` pytree, not in closures.

    Attributes:
      dynamics: ``f(x (n,), u (m,), k, data) -> x_next (n,)``, the discrete
        dynamics over interval ``k`` (e.g. an RK4 step of length ``dt`` [s]).
      stage_cost: ``l(x, u, k, data) -> ()``.
      terminal_cost: ``l_f(x_N (n,), data) -> ()``.
      horizon: number of intervals ``N`` (controls ``u_0 .. u_{N-1}``, states
        ``x_0 .. x_N``).
      state_dim: ``n``.
      control_dim: ``m``.
      stage_ineq: optional ``c(x, u, k, data) -> (n_c,)``, feasible where ``<= 0``.
      stage_eq: optional ``h(x, u, k, data) -> (n_h,)``, feasible where ``== 0``.
      terminal_ineq: optional ``c_f(x_N, data) -> (n_cf,)``, feasible where ``<= 0``.
      terminal_eq: optional ``h_f(x_N, data) -> (n_hf,)``, feasible where ``== 0``.
      control_bounds: optional ``(k, data) -> (lower (m,), upper (m,))`` box
        limits on ``u_k``, enforced exactly by a box QP in the backward pass and
        by clipping in the forward pass (use ``+-jnp.inf`` for unbounded
        components). ``None``: no box.
    """

    dynamics: Callable[..., jax.Array]
    stage_cost: Callable[..., jax.Array]
    terminal_cost: Callable[..., jax.Array]
    horizon: int
    state_dim: int
    control_dim: int
    stage_ineq: Optional[Callable[..., jax.Array]] = None
    stage_eq: Optional[Callable[..., jax.Array]] = None
    terminal_ineq: Optional[Callable[..., jax.Array]] = None
    terminal_eq: Optional[Callable[..., jax.Array]] = None
    control_bounds: Optional[Callable[..., tuple[jax.Array, jax.Array]]] = None

    def __post_init__(self):
        for name in ("horizon", "state_dim", "control_dim"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"Problem.{name} must be an int >= 1, got {value!r}")
        for name in ("dynamics", "stage_cost", "terminal_cost"):
            if not callable(getattr(self, name)):
                raise TypeError(f"Problem.{name} must be callable")
        for name in ("stage_ineq", "stage_eq", "terminal_ineq", "terminal_eq",
                     "control_bounds"):
            value = getattr(self, name)
            if value is not None and not callable(value):
                raise TypeError(f"Problem.{name} must be callable or None")


def control_limits(problem: Problem, data, dtype):
    """The box of ``problem`` on ``data``: ``(lower, upper)``, each (N, m) in
    ``dtype``; ``(None, None)`` if it has none."""
    if problem.control_bounds is None:
        return None, None
    N, m = problem.horizon, problem.control_dim
    lo, hi = jax.vmap(problem.control_bounds, in_axes=(0, None))(
        jnp.arange(N, dtype=jnp.int32), data)
    return (jnp.broadcast_to(jnp.asarray(lo, dtype), (N, m)),
            jnp.broadcast_to(jnp.asarray(hi, dtype), (N, m)))


class Status(enum.IntEnum):
    """Integer ``status`` of a solve (the ``status`` field of the results).

    * ``CONVERGED`` (0): the iLQR tolerance was met and (for the augmented
      Lagrangian) every constraint violation is ``<= constraint_tol``.
    * ``MAX_ITERATIONS`` (1): an iteration limit (inner, outer or total) ran
      out before convergence.
    * ``LINE_SEARCH_FAILED`` (2): no step size gave sufficient decrease (or
      ``Q_uu`` could not be made positive definite) even with the
      regularisation at ``reg_max``, away from a stationary point.
    * ``NON_FINITE`` (3): the initial rollout, its cost or derivatives are
      NaN/inf (trial steps that go non-finite are merely rejected).
    * ``INFEASIBLE`` (4): augmented Lagrangian only: the violation stalled
      with the penalties of all violated constraints at ``penalty_max``; the
      constraints are most likely infeasible.
    """

    CONVERGED = 0
    MAX_ITERATIONS = 1
    LINE_SEARCH_FAILED = 2
    NON_FINITE = 3
    INFEASIBLE = 4


class ILQROptions(NamedTuple):
    """Settings of the box-constrained iLQR (static: changing them recompiles).

    Attributes:
      max_iterations: iLQR iterations (backward + forward pass) per call.
      cost_tol, step_tol: converged when the expected decrease of the
        quadratic model (or an accepted actual decrease) is below
        ``cost_tol * (1 + |J|)`` *and* the step is small,
        ``max |kff| <= step_tol * (1 + max |U|)`` (Tassa's gradient test; the
        cost test alone stops too early under large penalties); or when the
        expected decrease is below the cost tolerance and no step size
        achieves it (noise floor).
      reg_init: initial regularisation ``rho`` (``Q_uu + rho I``).
      reg_min: below this the regularisation snaps to 0.
      reg_max: a failure with ``rho > reg_max`` ends the solve.
      reg_factor: base ``Delta_0`` of the Levenberg-Marquardt schedule of
        Tassa et al. 2012 (``rho`` grows/shrinks geometrically, accelerating).
      line_search_steps: step sizes ``alpha`` tried, largest first.
      armijo: accept ``alpha`` if actual decrease ``>= armijo *`` expected decrease.
      parallel_line_search: evaluate all step sizes at once with ``vmap``
        (faster on accelerators) instead of a sequential ``while_loop`` that
        stops at the first acceptable step (cheaper on CPU).
      qp_max_iterations, qp_min_grad, qp_min_rel_improve: projected-Newton box
        QP (Tassa et al. 2014) settings.
    """

    max_iterations: int = 100
    cost_tol: float = 1e-9
    step_tol: float = 1e-6
    reg_init: float = 0.0
    reg_min: float = 1e-8
    reg_max: float = 1e10
    reg_factor: float = 2.0
    line_search_steps: tuple[float, ...] = tuple(0.5**i for i in range(12))
    armijo: float = 1e-4
    parallel_line_search: bool = False
    qp_max_iterations: int = 30
    qp_min_grad: float = 1e-12
    qp_min_rel_improve: float = 1e-14


class SolverOptions(NamedTuple):
    """Settings of the augmented-Lagrangian outer loop (static).

    Attributes:
      ilqr: settings of the inner iLQR (its ``max_iterations`` is per outer
        iteration).
      intermediate_cost_tol, intermediate_step_tol: inner ``cost_tol`` and
        ``step_tol`` while the constraints are violated (the previous outer
        iteration's violation ``> constraint_tol``, and not all violated rows
        at ``penalty_max``); ``ilqr``'s tolerances otherwise (convergence is
        only declared after a solve at the tight tolerances).
      max_outer_iterations: multiplier/penalty updates.
      max_total_iterations: cap on the inner iterations over the whole solve.
      constraint_tol: convergence requires every violation ``<= constraint_tol``
        (``max(0, c)`` for inequalities, ``|h|`` for equalities, same units as
        the constraint functions).
      penalty_init: initial penalty ``mu`` of every constraint row.
      penalty_scale: factor applied to a row's penalty when its violation did
        not fall below ``stall_ratio`` times its previous value.
      penalty_max, multiplier_max: caps on ``mu`` and ``|lambda|``.
      stall_ratio: see ``penalty_scale``.
      slack_weight: weight of ``0.5 * slack_weight * |s|^2`` on the defect
        slacks of an infeasible start (``X_init`` given).
      verbose: print one line per outer iteration (``jax.debug.print``:
        iteration, cost, max violation, inner iterations and status, largest
        penalty, regularisation).
    """

    ilqr: ILQROptions = ILQROptions()
    intermediate_cost_tol: float = 1e-7
    intermediate_step_tol: float = 1e-5
    max_outer_iterations: int = 30
    max_total_iterations: int = 1000
    constraint_tol: float = 1e-6
    penalty_init: float = 1.0
    penalty_scale: float = 10.0
    penalty_max: float = 1e8
    multiplier_max: float = 1e8
    stall_ratio: float = 0.25
    slack_weight: float = 1.0
    verbose: bool = False


class ILQRSolution(NamedTuple):
    """Result of :func:`vlwip_jax.ocp.ilqr.ilqr` (leading batch axes under ``vmap``).

    Attributes:
      states: ``(N + 1, n)``; ``states[0] = x0``.
      controls: ``(N, m)``, inside the box.
      gains: ``(N, m, n)`` feedback ``K_k`` of the last successful backward pass
        (``u = u_k + K_k (x - x_k)``; zero rows on clamped controls).
      cost: total cost ``()`` of the returned trajectory.
      iterations: iLQR iterations performed ``()`` int.
      converged: ``()`` bool, ``status == CONVERGED``.
      status: ``()`` int32, a :class:`Status`.
      reg: final regularisation ``()``.
    """

    states: jax.Array
    controls: jax.Array
    gains: jax.Array
    cost: jax.Array
    iterations: jax.Array
    converged: jax.Array
    status: jax.Array
    reg: jax.Array


class Multipliers(NamedTuple):
    """Lagrange multipliers (or penalties) per constraint row.

    Attributes:
      stage_ineq: ``(N, n_c)``, ``>= 0``.
      stage_eq: ``(N, n_h)``.
      terminal_ineq: ``(n_cf,)``, ``>= 0``.
      terminal_eq: ``(n_hf,)``.
    """

    stage_ineq: jax.Array
    stage_eq: jax.Array
    terminal_ineq: jax.Array
    terminal_eq: jax.Array


class Solution(NamedTuple):
    """Result of :func:`vlwip_jax.ocp.augmented_lagrangian.solve`.

    Attributes:
      states: ``(N + 1, n)``, a rollout of ``controls`` from ``x0`` through the
        dynamics -- also after an infeasible start, unless that solve stopped
        (not converged) still in its slack phase: then the states carry the
        remaining dynamics defects (``<= max_violation`` per component).
      controls: ``(N, m)``, inside the box.
      gains: ``(N, m, n)`` feedback gains of the last backward pass.
      multipliers: :class:`Multipliers`, PHR estimates of the KKT multipliers
        (sign convention: the Lagrangian is ``J + lambda^T c + nu^T h``).
      penalties: :class:`Multipliers`-shaped penalties ``mu``.
      cost: objective ``sum l + l_f`` ``()`` (without augmented-Lagrangian terms).
      max_violation: ``()`` max over all constraint rows of ``max(0, c)`` /
        ``|h|`` (and of the dynamics defects while an infeasible start is in
        its first phase).
      outer_iterations: ``()`` int, augmented-Lagrangian iterations.
      inner_iterations: ``()`` int, total iLQR iterations.
      converged: ``()`` bool, ``status == CONVERGED``.
      status: ``()`` int32, a :class:`Status`.
    """

    states: jax.Array
    controls: jax.Array
    gains: jax.Array
    multipliers: Multipliers
    penalties: Multipliers
    cost: jax.Array
    max_violation: jax.Array
    outer_iterations: jax.Array
    inner_iterations: jax.Array
    converged: jax.Array
    status: jax.Array


Data = Any  # a pytree of arrays
