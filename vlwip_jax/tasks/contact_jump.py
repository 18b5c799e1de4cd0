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
* Annealing (:class:`ContactAnnealing`, :mod:`vlwip_jax.tasks.contact_annealing`;
  the solves: :mod:`vlwip_jax.tasks.contact_walk`): the plan walks a list of levels to the simulator's own contact settings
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
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.model import dynamics as _dyn
from vlwip_jax.model import terrain as _terrain
from vlwip_jax.model.contact import ContactParams
from vlwip_jax.model.params import VLWIPParams, default_params
from vlwip_jax.model.state import S, upright_at_rest
from vlwip_jax.ocp.problem import Problem
from vlwip_jax.tasks.contact_assist import AssistData, assist_force, assist_window
from vlwip_jax.tasks.contact_annealing import DEPTH_ANNEALING, ContactAnnealing
from vlwip_jax.tasks.contact_phases import (AIRBORNE_FORCE_FRACTION, Flight, contact_phases,
                                            flights, main_flight_phases)
from vlwip_jax.tasks.common import PHYSICS_STEP, CostWeights, as_data_params, control_box
from vlwip_jax.tasks.drive import zero_terminal_cost
from vlwip_jax.tasks.jump import JumpTask

__all__ = ["ContactAnnealing", "DEPTH_ANNEALING", "ContactJumpTask", "ContactJumpData",
           "AssistData", "Flight", "contact_jump_problem", "contact_jump_assist_problem",
           "task_problem", "contact_jump_data", "annealing_levels", "knot_step",
           "plan_forces", "contact_phases", "flights", "assist_window", "assist_force",
           "main_flight_phases", "AIRBORNE_FORCE_FRACTION", "LANDING_MARGIN",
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
    # Gauss-Seidel sweeps of the contact impulses, in the planner and in the
    # judge alike (model.contact.impulses; 1: the simulator's default)
    contact_sweeps: int = 1

    def validate(self) -> "ContactJumpTask":
        c = self.contact_sweeps
        if not (isinstance(c, int) and not isinstance(c, bool) and c >= 1):
            raise ValueError(f"contact_sweeps must be an int >= 1, got {c!r}")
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
              physics_step: float, assist: bool = False, sweeps: int = 1):
    """One interval: ``substeps`` contact steps of ``physics_step`` [s] under
    the held control ``u`` (2,) (with ``assist``, also ``data.assist``'s
    virtual floor, :func:`assist_force`; ``sweeps``: the contact model's
    Gauss-Seidel sweeps). Returns ``(state (10,), wheel force
    (substeps, 2), support force (substeps, 2))`` [N], world frame, per
    physics step."""

    def body(s, _):
        q, qd = _dyn.split_state(s)
        extra = (jnp.zeros_like(q).at[S.z].set(assist_force(data.assist, q, qd)) if assist
                 else None)
        out = _dyn.contact_step(data.params, data.terrain, q, qd, u, physics_step,
                                data.contact, generalized_force=extra, sweeps=sweeps)
        return jnp.concatenate([out.q, out.qd]), (out.wheel_force, out.support_force)

    state, (wheel, support) = jax.lax.scan(body, state, None, length=substeps)
    return state, wheel, support


def contact_jump_problem(intervals: int, substeps: int,
                         physics_step: float | None, sweeps: int = 1) -> Problem:
    """The contact-implicit :class:`~vlwip_jax.ocp.problem.Problem` on
    :class:`ContactJumpData`: dynamics :func:`knot_step`, effort cost, the
    goal as terminal equalities, the actuator box. No other rows.
    ``physics_step`` [s] a static float (the simulator's); ``None``: the
    physics step is data, ``d.dt / substeps``, so the horizon ``N d.dt`` can
    be differentiated (:mod:`vlwip_jax.tasks.contact_timing`). ``sweeps``:
    the contact model's Gauss-Seidel sweeps (static)."""
    return _contact_jump_problem(intervals, substeps, physics_step, sweeps)


@functools.cache  # one Problem object per shape, however it is asked for: one compilation
def _contact_jump_problem(intervals, substeps, physics_step, sweeps) -> Problem:
    def dynamics(s, u, k, d):
        if physics_step is None:
            return knot_step(d, s, u, substeps, d.dt / substeps, sweeps=sweeps)[0]
        return knot_step(d, s, u, substeps, physics_step, sweeps=sweeps)[0]

    def stage_cost(s, u, k, d):
        return d.dt * u @ d.W @ u

    def terminal_eq(s, d):
        return jnp.stack([s[S.x] - d.x_goal, s[S.theta], s[S.xd], s[S.ld], s[S.thetad]])

    def control_bounds(k, d):
        return control_box(d.params, d.W.dtype)

    return Problem(dynamics=dynamics, stage_cost=stage_cost, terminal_cost=zero_terminal_cost,
                   horizon=intervals, state_dim=len(S), control_dim=2,
                   terminal_eq=terminal_eq, control_bounds=control_bounds)


def contact_jump_assist_problem(intervals: int, substeps: int, physics_step: float,
                                sweeps: int = 1) -> Problem:
    """:func:`contact_jump_problem` with the planning-only assist
    (:class:`AssistData`, a virtual floor over the terrain's feature, its force
    priced in the stage cost). With ``data.assist.gain = 0`` its dynamics and
    cost are :func:`contact_jump_problem`'s."""
    return _contact_jump_assist_problem(intervals, substeps, physics_step, sweeps)


@functools.cache
def _contact_jump_assist_problem(intervals, substeps, physics_step, sweeps) -> Problem:
    plain = contact_jump_problem(intervals, substeps, physics_step, sweeps)

    def dynamics(s, u, k, d):
        return knot_step(d, s, u, substeps, physics_step, assist=True, sweeps=sweeps)[0]

    def stage_cost(s, u, k, d):
        q, qd = _dyn.split_state(s)
        return d.dt * (u @ d.W @ u + d.assist.price * (assist_force(d.assist, q, qd)
                                                        / d.assist.scale) ** 2)

    return dataclasses.replace(plain, dynamics=dynamics, stage_cost=stage_cost)


def task_problem(task: ContactJumpTask) -> Problem:
    """``task``'s :func:`contact_jump_problem` at the simulator's step."""
    return contact_jump_problem(task.intervals, task.substeps, float(task.physics_step),
                                task.contact_sweeps)


@functools.partial(jax.jit, static_argnames=("substeps", "physics_step", "assist", "sweeps"))
def plan_forces(data: ContactJumpData, states: jax.Array, controls: jax.Array, substeps: int,
                physics_step: float, assist: bool = False, sweeps: int = 1):
    """The wheel and support forces of a plan, re-simulated from every knot:
    ``(wheel (N, substeps, 2), support (N, substeps, 2))`` [N] (``assist``:
    with the virtual floor, :func:`contact_jump_assist_problem`)."""
    def interval(s, u):
        return knot_step(data, s, u, substeps, physics_step, assist=assist, sweeps=sweeps)

    _, wheel, support = jax.vmap(interval)(states[:-1], controls)
    return wheel, support


