"""Issue 13: the jump with no mode schedule, planned through the contact simulator.

The scheduled T3 (:mod:`vlwip_jax.tasks.jump`) is told when the robot takes
off and lands (40/20/40 intervals), where the gap is (rows on ``x``) and how
it lands (a plastic impact). Here the dynamics of every interval are the
complementarity-free contact model itself
(:func:`vlwip_jax.model.dynamics.contact_step`: wheel, support wheels and
the leg's end stops on a terrain profile), integrated over the interval by
``substeps`` physics steps of the simulator's own length (``lax.scan``). There
are no phases, no gap rows and no impact model: the pit is terrain with no
floor between its edges, falling into it is the physics, and take-off and
touchdown are whatever the contact forces of the plan do.

* State ``[q, qd]`` (10,), controls ``[tau, f]`` (box), ``N`` intervals of
  ``T / N`` (23 ms by default: 23 physics steps of 1 ms).
* Cost: the paper's effort ``sum dt u^T W u``; goal at ``T`` (equalities):
  ``x = x_goal``, ``theta = 0``, ``xd = ld = thetad = 0``.
* Annealing (:class:`ContactAnnealing`, :mod:`vlwip_jax.tasks.contact_annealing`):
  the solve walks a list of levels to the simulator's own contact settings
  (:class:`~vlwip_jax.model.contact.ContactParams` defaults) on the real
  terrain with no assist; by default on the real pit throughout, with a
  planning-only virtual floor over it (:class:`AssistData`,
  :func:`contact_jump_assist_problem`) whose force is priced up and which is
  softened and then removed (the depth walk, a shallow pit deepened, is
  ``DEPTH_ANNEALING``). Each level is one augmented-Lagrangian solve
  (:func:`vlwip_jax.ocp.augmented_lagrangian.solve`), warm-started by the
  previous level's feedback policy (:func:`vlwip_jax.ocp.continuation.warm_start`).
  A level that fails is bisected toward the last one that succeeded.
* Take-off and touchdown are read off the plan's wheel force
  (:func:`contact_phases`, :func:`flights`, :mod:`vlwip_jax.tasks.contact_phases`).
* A level can also be solved by multiple shooting
  (:mod:`vlwip_jax.tasks.contact_jump_shooting`); on the pit it does not
  close its defects, so the walk stays single shooting.

Float64 throughout (the solver's tolerances and the contact model's 1 ms
steps need it). Measurements: ``docs/planning.md``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from typing import Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.model import dynamics as _dyn
from vlwip_jax.model import terrain as _terrain
from vlwip_jax.model.contact import ContactParams
from vlwip_jax.model.params import VLWIPParams, default_params
from vlwip_jax.model.state import S, upright_at_rest
from vlwip_jax.ocp.augmented_lagrangian import augmented_problem
from vlwip_jax.ocp.augmented_lagrangian import solve as _al_solve
from vlwip_jax.ocp.ilqr import backward_pass, linearize
from vlwip_jax.ocp.problem import control_limits
from vlwip_jax.ocp.continuation import warm_start
from vlwip_jax.ocp.problem import ILQROptions, Problem, Solution, SolverOptions, Status
from vlwip_jax.tasks.contact_assist import AssistData, assist_force, assist_window
from vlwip_jax.tasks.contact_annealing import (DEPTH_ANNEALING, AnnealingWalk,
                                               ContactAnnealing)
from vlwip_jax.tasks.contact_phases import (AIRBORNE_FORCE_FRACTION, Flight, contact_phases,
                                            flights, main_flight_phases)
from vlwip_jax.tasks.common import (PHYSICS_STEP, CostWeights, as_data_params, control_box,
                                    hold_control)
from vlwip_jax.tasks.drive import zero_terminal_cost
from vlwip_jax.tasks.jump import JumpTask

__all__ = ["ContactAnnealing", "AnnealingWalk", "DEPTH_ANNEALING", "ContactJumpTask",
           "ContactJumpData", "AssistData", "LevelRecord",
           "ContactJumpResult", "Flight", "contact_jump_problem", "contact_jump_data",
           "annealing_levels", "knot_step", "plan_forces", "contact_phases", "flights",
           "solve_contact_jump", "solve_level", "solve_warm", "level_options",
           "final_level_tolerance", "plan_gains", "contact_jump_assist_problem",
           "assist_window", "assist_force", "main_flight_phases",
           "CONTACT_JUMP_SOLVER_OPTIONS", "AIRBORNE_FORCE_FRACTION", "LANDING_MARGIN",
           "LANDING_RISE"]

# m: the planner's pit may reach this far past the real far edge (planning
# against a conservative terrain, the landing on flat ground past the real
# edge), 0 by default: measured (docs/planning.md), 0.1 m stops the walk at its
# first solve and 0.05 m gives a plan that rebounds off the phantom wall and
# falls over on the real pit, while the plain walk clears it (JAX and MuJoCo)
LANDING_MARGIN = 0.0
# m: ... and its ground beyond the far edge this much higher than the real
# one (the plan reaches the far corner with height in hand); 0 as above
LANDING_RISE = 0.0


@dataclasses.dataclass(frozen=True)
class ContactJumpTask:
    """Issue 13: from rest at ``x = 0`` to rest upright at ``x_goal`` over a
    terrain, no mode schedule.

    The terrain is the real pit of T3 (no floor between ``gap_start`` and
    ``gap_end`` for ``pit_depth``), or, with ``step_height > 0``, a step up
    of that rise at ``step_position`` (and no pit). ``horizon / intervals``
    must be a whole number of ``physics_step`` (the simulator's 1 ms).
    ``landing_margin`` [m]: the planner plans on the pit widened by it on the
    far side, and with ``landing_rise`` [m] its ground beyond the far edge
    raised by that (:meth:`terrain` with ``planning=True``; the judge and
    the trackers see the real pit).
    """

    gap_start: float = JumpTask.gap_start  # m
    gap_end: float = JumpTask.gap_end  # m
    pit_depth: float = JumpTask.pit_depth  # m
    step_height: float = 0.0  # m; > 0: a step up instead of the pit
    step_position: float = 1.0  # m
    edge_width: float = 0.02  # m, the terrain's smoothed edges
    x_goal: float = JumpTask.x_goal  # m
    horizon: float = JumpTask.horizon  # s
    intervals: int = 100
    physics_step: float = PHYSICS_STEP  # s
    landing_margin: float = LANDING_MARGIN  # m
    landing_rise: float = LANDING_RISE  # m
    annealing: ContactAnnealing = ContactAnnealing()

    def validate(self) -> "ContactJumpTask":
        if not (isinstance(self.intervals, int) and self.intervals >= 2):
            raise ValueError(f"intervals must be an int >= 2, got {self.intervals!r}")
        if not (self.horizon > 0 and math.isfinite(self.horizon)):
            raise ValueError(f"horizon must be positive, got {self.horizon!r}")
        substeps = self.horizon / self.intervals / self.physics_step
        if abs(substeps - round(substeps)) > 1e-6 or round(substeps) < 1:
            raise ValueError(f"horizon / intervals = {self.horizon / self.intervals:g} s must be "
                             f"a whole number of physics steps of {self.physics_step:g} s")
        if self.step_height < 0 or not math.isfinite(self.step_height):
            raise ValueError(f"step_height must be >= 0, got {self.step_height!r}")
        if self.step_height == 0.0:
            if self.gap_end <= self.gap_start:
                raise ValueError(f"gap_end {self.gap_end:g} must exceed gap_start "
                                 f"{self.gap_start:g}")
            if self.gap_start <= 0:
                raise ValueError(f"gap_start {self.gap_start:g} must lie ahead of x = 0")
            if not (self.landing_margin >= 0 and math.isfinite(self.landing_margin)):
                raise ValueError(f"landing_margin must be >= 0, got {self.landing_margin!r}")
            if not (self.landing_rise >= 0 and math.isfinite(self.landing_rise)):
                raise ValueError(f"landing_rise must be >= 0, got {self.landing_rise!r}")
            if self.x_goal < self.gap_end + self.landing_margin:
                raise ValueError(f"x_goal {self.x_goal:g} lies before the gap's far edge "
                                 f"{self.gap_end:g} plus landing_margin "
                                 f"{self.landing_margin:g}")
        elif not 0 < self.step_position < self.x_goal:
            raise ValueError(f"step_position {self.step_position:g} must lie between the "
                             f"start 0 and x_goal {self.x_goal:g}")
        self.annealing.validate()
        return self

    @property
    def substeps(self) -> int:
        """Physics steps per interval."""
        return int(round(self.horizon / self.intervals / self.physics_step))

    @property
    def has_pit(self) -> bool:
        return self.step_height == 0.0

    def start_state(self, params: VLWIPParams) -> np.ndarray:
        return upright_at_rest(params)

    @property
    def planning_gap_end(self) -> float:
        """The far edge of the planner's pit [m]: ``gap_end + landing_margin``."""
        return self.gap_end + (self.landing_margin if self.has_pit else 0.0)

    def terrain(self, scale: float = 1.0, planning: bool = False) -> _terrain.Sum:
        """The terrain, its features scaled by ``scale`` (a pit of zero depth
        or a step of zero rise is level ground): ``Sum(Pit, Step)`` always,
        so that every variant has one pytree structure (one compilation).
        ``planning``: the planner's pit, its far edge at
        :attr:`planning_gap_end` and the ground beyond it ``landing_rise``
        higher (a step rising along the pit's far wall)."""
        dtype = jnp.result_type(float)
        depth = self.pit_depth if self.has_pit else 0.0
        end = self.planning_gap_end if planning else self.gap_end
        pit = _terrain.Pit(*(jnp.asarray(v, dtype) for v in
                             (self.gap_start, end, scale * depth, self.edge_width)))
        if self.has_pit:
            rise = self.landing_rise if planning else 0.0
            where = end - self.edge_width
        else:
            rise, where = self.step_height, self.step_position
        step = _terrain.Step(*(jnp.asarray(v, dtype) for v in
                               (where, scale * rise, self.edge_width)))
        return _terrain.combine(pit, step)

    def jump_task(self) -> JumpTask:
        """The scheduled T3 with this pit and goal (for the plan tracker and its metrics)."""
        return JumpTask(gap_start=self.gap_start, gap_end=self.gap_end, x_goal=self.x_goal,
                        pit_depth=self.pit_depth, horizon=self.horizon)


class ContactJumpData(NamedTuple):
    """Problem data (a pytree).

    Attributes:
      params: robot parameters.
      terrain: a :class:`~vlwip_jax.model.terrain.Sum` (pit and step).
      contact: :class:`~vlwip_jax.model.contact.ContactParams`.
      x_goal: goal wheel position [m].
      W: (2, 2) effort weight.
      dt: interval length [s] (``substeps`` physics steps).
    """

    params: VLWIPParams
    terrain: _terrain.Sum
    contact: ContactParams
    x_goal: jax.Array
    W: jax.Array
    dt: jax.Array
    assist: AssistData


def contact_jump_data(params: VLWIPParams | None = None,
                      task: ContactJumpTask = ContactJumpTask(), terrain_scale: float = 1.0,
                      smoothing: float | None = None,
                      weights: CostWeights = CostWeights(),
                      assist_price: float = math.inf,
                      assist_stiffness: float | None = None) -> ContactJumpData:
    """The data of one annealing level (default: the simulator's own contact
    settings on the full terrain, the planner's pit: ``task.terrain(scale,
    planning=True)``). ``assist_price``, ``assist_stiffness``
    [N/m]: the virtual floor's (:class:`AssistData`; price ``inf``: no
    floor, gain and price 0; stiffness default ``task.annealing``'s)."""
    dtype = jnp.result_type(float)
    cp = ContactParams()
    smoothing = cp.smoothing if smoothing is None else smoothing
    p = default_params() if params is None else params
    a = task.annealing
    if task.has_pit:
        lo, hi, top = task.gap_start, task.planning_gap_end, 0.0
    else:  # the step's face: a ramp of floor before it, at its top's height
        lo, hi, top = task.step_position - 0.3, task.step_position, task.step_height
    on = math.isfinite(assist_price)
    k = a.assist_stiffness if assist_stiffness is None else assist_stiffness
    damping = a.assist_damping_ratio * 2.0 * math.sqrt(k * float(p.m_w))
    assist = AssistData(*(jnp.asarray(v, dtype) for v in (
        lo, hi, a.assist_edge, float(p.R_w) + top, k, damping,
        1.0, 0.005, assist_price if on else 0.0, weights.f_scale, 1.0 if on else 0.0)))
    return ContactJumpData(
        params=as_data_params(params), terrain=task.terrain(terrain_scale, planning=True),
        contact=ContactParams(smoothing=jnp.asarray(smoothing, dtype),
                              erp=jnp.asarray(cp.erp, dtype)),
        x_goal=jnp.asarray(task.x_goal, dtype), W=jnp.asarray(weights.matrix(), dtype),
        dt=jnp.asarray(task.horizon / task.intervals, dtype), assist=assist)


def annealing_levels(params: VLWIPParams | None, task: ContactJumpTask
                     ) -> list[ContactJumpData]:
    """The data of every level of ``task.annealing``, in order."""
    return [contact_jump_data(params, task, scale, smoothing, assist_price=price,
                              assist_stiffness=stiffness or None)
            for scale, smoothing, price, stiffness in task.annealing.validate().steps()]


def knot_step(data: ContactJumpData, state: jax.Array, u: jax.Array, substeps: int,
              physics_step: float, assist: bool = False):
    """One interval: ``substeps`` contact steps of ``physics_step`` [s] under
    the held control ``u`` (2,) (with ``assist``, also ``data.assist``'s
    virtual floor, :func:`assist_force`). Returns ``(state (10,), wheel force
    (substeps, 2), support force (substeps, 2))`` [N], world frame, per
    physics step."""

    def body(s, _):
        q, qd = _dyn.split_state(s)
        extra = (jnp.zeros_like(q).at[S.z].set(assist_force(data.assist, q, qd)) if assist
                 else None)
        out = _dyn.contact_step(data.params, data.terrain, q, qd, u, physics_step,
                                data.contact, generalized_force=extra)
        return jnp.concatenate([out.q, out.qd]), (out.wheel_force, out.support_force)

    state, (wheel, support) = jax.lax.scan(body, state, None, length=substeps)
    return state, wheel, support


@functools.cache  # one Problem object per shape: one compilation
def contact_jump_problem(intervals: int, substeps: int,
                         physics_step: float | None) -> Problem:
    """The contact-implicit :class:`~vlwip_jax.ocp.problem.Problem` on
    :class:`ContactJumpData`: dynamics :func:`knot_step`, effort cost, the
    goal as terminal equalities, the actuator box. No other rows.
    ``physics_step`` [s] a static float (the simulator's); ``None``: the
    physics step is data, ``d.dt / substeps``, so the horizon ``N d.dt`` can
    be differentiated (:mod:`vlwip_jax.tasks.contact_timing`)."""

    def dynamics(s, u, k, d):
        if physics_step is None:
            return knot_step(d, s, u, substeps, d.dt / substeps)[0]
        return knot_step(d, s, u, substeps, physics_step)[0]

    def stage_cost(s, u, k, d):
        return d.dt * u @ d.W @ u

    def terminal_eq(s, d):
        return jnp.stack([s[S.x] - d.x_goal, s[S.theta], s[S.xd], s[S.ld], s[S.thetad]])

    def control_bounds(k, d):
        return control_box(d.params, d.W.dtype)

    return Problem(dynamics=dynamics, stage_cost=stage_cost, terminal_cost=zero_terminal_cost,
                   horizon=intervals, state_dim=len(S), control_dim=2,
                   terminal_eq=terminal_eq, control_bounds=control_bounds)


@functools.cache
def contact_jump_assist_problem(intervals: int, substeps: int, physics_step: float) -> Problem:
    """:func:`contact_jump_problem` with the planning-only assist
    (:class:`AssistData`, a virtual floor over the terrain's feature, its force
    priced in the stage cost). With ``data.assist.gain = 0`` its dynamics and
    cost are :func:`contact_jump_problem`'s."""
    plain = contact_jump_problem(intervals, substeps, physics_step)

    def dynamics(s, u, k, d):
        return knot_step(d, s, u, substeps, physics_step, assist=True)[0]

    def stage_cost(s, u, k, d):
        q, qd = _dyn.split_state(s)
        return d.dt * (u @ d.W @ u + d.assist.price * (assist_force(d.assist, q, qd)
                                                        / d.assist.scale) ** 2)

    return dataclasses.replace(plain, dynamics=dynamics, stage_cost=stage_cost)


def _problem_of(task: ContactJumpTask) -> Problem:
    return contact_jump_problem(task.intervals, task.substeps, float(task.physics_step))


@functools.partial(jax.jit, static_argnames=("substeps", "physics_step", "assist"))
def plan_forces(data: ContactJumpData, states: jax.Array, controls: jax.Array, substeps: int,
                physics_step: float, assist: bool = False):
    """The wheel and support forces of a plan, re-simulated from every knot:
    ``(wheel (N, substeps, 2), support (N, substeps, 2))`` [N] (``assist``:
    with the virtual floor, :func:`contact_jump_assist_problem`)."""
    def interval(s, u):
        return knot_step(data, s, u, substeps, physics_step, assist=assist)

    _, wheel, support = jax.vmap(interval)(states[:-1], controls)
    return wheel, support


# The inner iLQR through the contact model rarely meets the tight stationarity
# test within its budget (the gradients are those of a stiff model); a level
# is accepted on feasibility (``max_violation <= constraint_tol``).
CONTACT_JUMP_SOLVER_OPTIONS = SolverOptions(ilqr=ILQROptions(max_iterations=100),
                                            constraint_tol=1e-3, max_outer_iterations=15,
                                            max_total_iterations=500)


class LevelRecord(NamedTuple):
    """One solve of the annealing walk (plain Python numbers).

    Attributes:
      terrain_scale, smoothing: the level [-, m/s].
      status: :class:`~vlwip_jax.ocp.problem.Status` name of the solve.
      accepted: feasible (``max_violation <= constraint_tol``): the walk
        goes on from it.
      cost, max_violation, outer_iterations, inner_iterations, seconds.
      final_x, final_theta: the plan's end [m, rad].
      min_z_over_gap: lowest wheel-centre height over the pit [m] (``nan``
        if no knot lies over it).
      flights: the plan's airborne stretches (:class:`Flight` as dicts).
      assist_price: the level's assist price (``inf``: no assist).
      assist_impulse: the virtual floor's force the plan used, ``sum dt F``
        at the knots [N s] (:func:`assist_force`).
      assist_peak: its largest force at a knot [N].
      assist_stiffness: the floor's stiffness [N/m] (0: none).
    """

    terrain_scale: float
    smoothing: float
    status: str
    accepted: bool
    cost: float
    max_violation: float
    outer_iterations: int
    inner_iterations: int
    seconds: float
    final_x: float
    final_theta: float
    min_z_over_gap: float
    flights: list
    assist_price: float = math.inf
    assist_impulse: float = 0.0
    assist_peak: float = 0.0
    assist_stiffness: float = 0.0


class ContactJumpResult(NamedTuple):
    """The annealing walk's outcome.

    Attributes:
      solution: the last accepted :class:`~vlwip_jax.ocp.problem.Solution`
        (``None`` if none was).
      data: its :class:`ContactJumpData`.
      reached_final: the accepted solution is at the last level (the
        simulator's settings, the real terrain).
      levels: every solve, in order (:class:`LevelRecord`).
      last_solution: the last solve's solution, accepted or not (what to
        report when none was accepted).
    """

    solution: Optional[Solution]
    data: Optional[ContactJumpData]
    reached_final: bool
    levels: list
    last_solution: Optional[Solution] = None


@functools.partial(jax.jit, static_argnames=("problem", "options"))
def _solve_level(problem, x0, U0, data, options):
    return _al_solve(problem, x0, U0, data, options=options)


@functools.partial(jax.jit, static_argnames=("problem", "options"))
def _solve_level_from_states(problem, x0, U0, X0, data, options):
    return _al_solve(problem, x0, U0, data, X_init=X0, options=options)


@functools.partial(jax.jit, static_argnames=("problem",))
def plan_gains(problem: Problem, solution: Solution, data, reg: float = 1e-6) -> jax.Array:
    """The time-varying LQR gains (N, m, n) of the augmented Lagrangian's
    quadratic model at ``solution`` (its multipliers and penalties), by one
    backward pass; the regularisation is raised tenfold until the pass
    succeeds (zeros if it never does). The solver returns the gains of its
    last successful backward pass *within* its last inner solve: through the
    contact model that solve often ends at once (no step accepted, the
    regularisation at its cap), and its gains are then zero."""
    X, U = solution.states, solution.controls
    aug = augmented_problem(problem)
    adata = (data, solution.multipliers, solution.penalties)
    lin = linearize(problem.dynamics, X, U, data)
    quad = aug.quadratize(X, U, adata)
    lo, hi = control_limits(problem, data, U.dtype)

    def cond(c):
        r, bp = c
        return (~bp.ok) & (r < 1e8)

    def body(c):
        r, _ = c
        r = r * 10.0
        return r, backward_pass(lin, quad, U, lo, hi, r, jnp.zeros_like(U))

    first = backward_pass(lin, quad, U, lo, hi, jnp.asarray(reg, U.dtype), jnp.zeros_like(U))
    _, bp = jax.lax.while_loop(cond, body, (jnp.asarray(reg, U.dtype), first))
    return jnp.where(bp.ok, bp.K, 0.0)


def solve_level(params: VLWIPParams | None, task: ContactJumpTask, terrain_scale: float,
                smoothing: float, U0: jax.Array | None = None,
                options: SolverOptions = CONTACT_JUMP_SOLVER_OPTIONS
                ) -> tuple[Solution, ContactJumpData]:
    """One level on its own: ``(solution, data)`` of the augmented-Lagrangian
    solve at ``(terrain_scale, smoothing)`` from ``U0`` (default: the naive
    guess)."""
    task = task.validate()
    params = default_params() if params is None else params
    data = contact_jump_data(params, task, terrain_scale, smoothing)
    dtype = jnp.result_type(float)
    U0 = (jnp.broadcast_to(hold_control(data.params), (task.intervals, 2)) if U0 is None
          else jnp.asarray(U0, dtype))
    x0 = jnp.asarray(task.start_state(params), dtype)
    sol = jax.block_until_ready(_solve_level(_problem_of(task), x0, U0, data, options))
    return sol._replace(gains=plan_gains(_problem_of(task), sol, data)), data


@functools.partial(jax.jit, static_argnames=("problem",))
def _warm(problem, x0, previous, data):
    return warm_start(problem, x0, previous, data)


def _record(task, params, scale, smoothing, data, sol, seconds, tol) -> LevelRecord:
    X = np.asarray(sol.states)
    wheel, _ = plan_forces(data, sol.states, sol.controls, task.substeps,
                           float(task.physics_step), assist=bool(float(data.assist.gain) > 0))
    wheel = np.asarray(wheel).reshape(-1, 2)
    t_fine = np.arange(wheel.shape[0] + 1) * task.physics_step
    # knot states at the fine grid's knots (x at take-off to the interval)
    X_fine = np.repeat(X[:-1], task.substeps, axis=0)
    X_fine = np.concatenate([X_fine, X[-1:]])
    over = (X[:, S.x] > task.gap_start) & (X[:, S.x] < task.gap_end)
    viol = float(sol.max_violation)
    price, impulse, peak, stiffness = math.inf, 0.0, 0.0, 0.0
    if float(data.assist.gain) > 0.0:
        force = np.asarray(jax.vmap(lambda s_: assist_force(data.assist, s_[:5], s_[5:]))(
            sol.states[:-1]))
        price, stiffness = float(data.assist.price), float(data.assist.stiffness)
        impulse, peak = float(np.sum(force) * float(data.dt)), float(np.max(force))
    return LevelRecord(
        terrain_scale=float(scale), smoothing=float(smoothing),
        status=Status(int(sol.status)).name, accepted=bool(np.isfinite(viol) and viol <= tol),
        cost=float(sol.cost), max_violation=viol, outer_iterations=int(sol.outer_iterations),
        inner_iterations=int(sol.inner_iterations), seconds=float(seconds),
        final_x=float(X[-1, S.x]), final_theta=float(X[-1, S.theta]),
        min_z_over_gap=float(X[over, S.z].min()) if over.any() else math.nan,
        flights=[f._asdict() for f in flights(t_fine, X_fine, wheel, params)],
        assist_price=price, assist_impulse=impulse, assist_peak=peak,
        assist_stiffness=stiffness)


def level_options(task: ContactJumpTask, options: SolverOptions, warm: bool,
                  final: bool) -> SolverOptions:
    """The solver options of one level of the walk: ``warm`` (started from
    an accepted level) with gentler penalty growth and ``task.annealing``'s
    first penalty, an intermediate warm level within its smaller budget; the
    first (cold) level with ``options`` (or the gentle growth, with
    ``gentle_first``)."""
    # warm-started levels: gentler penalty growth (x3 where a row's violation
    # did not halve; the default x10 where it did not fall to a quarter
    # declared INFEASIBLE within 50-100 iterations); the first level starts
    # from the naive guess: the full budget too
    gentle = dict(penalty_scale=3.0, stall_ratio=0.5, max_outer_iterations=30)
    if warm:
        opts = options._replace(**gentle, penalty_init=task.annealing.warm_penalty)
    else:
        opts = options._replace(**gentle) if task.annealing.gentle_first else options
    if not final and warm:
        opts = opts._replace(max_total_iterations=min(
            options.max_total_iterations, task.annealing.intermediate_iterations))
    return opts


def final_level_tolerance(task: ContactJumpTask, options: SolverOptions) -> float:
    """The goal violation the walk's last level is accepted at."""
    return (options.constraint_tol if task.annealing.final_violation is None
            else task.annealing.final_violation)


def solve_warm(problem: Problem, x0: jax.Array, previous: Solution, data: ContactJumpData,
               task: ContactJumpTask, options: SolverOptions = CONTACT_JUMP_SOLVER_OPTIONS
               ) -> Solution:
    """One last-level solve of ``problem`` on ``data``, warm-started as the
    walk's last level is (``previous``'s feedback policy rolled out on
    ``data``, :func:`level_options` ``(warm=True, final=True)``), with its
    gains recomputed (:func:`plan_gains`). ``previous`` has ``problem``'s
    number of intervals."""
    opts = level_options(task, options, warm=True, final=True)
    sol = _solve_level(problem, x0, _warm(problem, x0, previous, data), data, opts)
    sol = jax.block_until_ready(sol)
    return sol._replace(gains=plan_gains(problem, sol, data))


def solve_contact_jump(params: VLWIPParams | None = None,
                       task: ContactJumpTask = ContactJumpTask(),
                       options: SolverOptions = CONTACT_JUMP_SOLVER_OPTIONS,
                       U_init: jax.Array | None = None,
                       progress: Callable[[str], None] | None = None,
                       warm: str = "policy") -> ContactJumpResult:
    """Walk ``task.annealing`` from the naive guess (``u = [0, m_b g]`` held,
    standing still, no assist; or ``U_init`` (N, 2)).

    Each level is one augmented-Lagrangian solve on that level's data,
    warm-started by the previous accepted solution's feedback policy; a level
    with a finite assist price is solved on :func:`contact_jump_assist_problem`
    (the virtual floor), one without on :func:`contact_jump_problem`. A level
    that is not feasible (``max_violation`` above
    ``task.annealing.accept_violation``, the last level above its
    ``final_violation`` or, if that is None, ``options.constraint_tol``) is
    retried at the midpoint (in ``log`` of scale, smoothing, price and
    stiffness) between it and the last accepted one, up to
    ``task.annealing.max_bisections`` times in a row; the walk stops there,
    or after ``task.annealing.max_solves`` solves (:class:`AnnealingWalk`).
    ``progress`` gets one line per solve.

    ``warm``: how a level starts from the previous one: ``"policy"`` (its
    feedback policy rolled out on the new level) or ``"states"`` (its knots as
    an infeasible start, :func:`~vlwip_jax.ocp.augmented_lagrangian.solve`'s
    ``X_init``: the defects are closed by the solver, so a warm start that
    would fall over on the new terrain is not rolled out).
    """
    if warm not in ("policy", "states"):
        raise ValueError(f"warm must be 'policy' or 'states', got {warm!r}")
    task = task.validate()
    params = default_params() if params is None else params
    plain = _problem_of(task)
    assisted = contact_jump_assist_problem(task.intervals, task.substeps,
                                           float(task.physics_step))
    dtype = jnp.result_type(float)
    x0 = jnp.asarray(task.start_state(params), dtype)
    p = as_data_params(params)
    U = (jnp.broadcast_to(hold_control(p), (task.intervals, 2)) if U_init is None
         else jnp.asarray(U_init, dtype))
    tol = options.constraint_tol
    records: list[LevelRecord] = []
    best, best_data, last_sol = None, None, None  # the last accepted solve, the last solve
    walk = AnnealingWalk(task.annealing)
    while (level := walk.next()) is not None:
        scale, smoothing, price, stiffness = level
        has_assist = math.isfinite(price)
        problem = assisted if has_assist else plain
        data = contact_jump_data(params, task, scale, smoothing, assist_price=price,
                                 assist_stiffness=stiffness or None)
        start = time.perf_counter()
        final = walk.final
        opts = level_options(task, options, warm=best is not None, final=final)
        if best is None:
            sol = _solve_level(problem, x0, U, data, opts)
        elif warm == "policy":
            sol = _solve_level(problem, x0, _warm(problem, x0, best, data), data, opts)
        else:
            sol = _solve_level_from_states(problem, x0, best.controls, best.states, data, opts)
        sol = jax.block_until_ready(sol)
        sol = sol._replace(gains=plan_gains(problem, sol, data))
        final_tol = final_level_tolerance(task, options)
        rec = _record(task, params, scale, smoothing, data, sol, time.perf_counter() - start,
                      final_tol if final else max(tol, task.annealing.accept_violation))
        records.append(rec)
        last_sol = sol
        if progress:
            progress(_describe(rec))
        if rec.accepted:
            best, best_data = sol, data
        walk.report(rec.accepted)
    reached = walk.reached_final
    return ContactJumpResult(solution=best, data=best_data, reached_final=bool(reached),
                             levels=records, last_solution=last_sol)


def _describe(r: LevelRecord) -> str:
    fl = "; ".join(f"flight {f['takeoff_time']:.3f}-{f['touchdown_time']:.3f} s, "
                   f"x {f['takeoff_x']:.3f}->{f['touchdown_x']:.3f} m" for f in r.flights)
    return (f"level scale {r.terrain_scale:.3g} smoothing {r.smoothing:.3g} m/s: {r.status}"
            f"{' (accepted)' if r.accepted else ' (NOT accepted)'}, cost {r.cost:.4f}, "
            f"violation {r.max_violation:.2e}, {r.outer_iterations}/{r.inner_iterations} "
            f"iterations, {r.seconds:.0f} s, final x {r.final_x:.4f} m theta "
            f"{r.final_theta:.4f} rad; {fl or 'no flight'}"
            + (f"; floor {r.assist_stiffness:.3g} N/m at price {r.assist_price:.3g}: "
               f"{r.assist_impulse:.3f} N s, peak {r.assist_peak:.1f} N"
               if math.isfinite(r.assist_price) else ""))
