"""``vlwip plan jump --contact-implicit``: the jump planned through the contact
simulator (:mod:`vlwip_jax.tasks.contact_jump`) as a :class:`Planner`
(:data:`CONTACT_JUMP`), its independent check, and the plan in the form the
jump tracker reads.

The check re-simulates the plan's controls open loop in the JAX simulator
(:func:`vlwip_jax.sim.rollout.rollout` at its own settings, 1 ms steps, the
contact model's defaults), not through the planner's transcription, and reads
take-off and touchdown off that rollout's wheel force at every 1 ms step.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from vlwip_jax import tasks as task_lib
from vlwip_jax.experiments.common import Progress, RequestError, quiet
from vlwip_jax.experiments.plan_spec import PlanOptions, Planner, PlanSpec, check_reach
from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.model.state import S
from vlwip_jax.ocp.problem import Status
from vlwip_jax.tasks import contact_jump as cj
from vlwip_jax.tasks import contact_walk as cw
from vlwip_jax.tasks.clearance import on_step_top, pit_clearance

__all__ = ["ResimCheck", "contact_task", "resimulate", "resim_entries", "tracker_plan",
           "load_tracker_plan", "plan_task_of", "optimize_contact_timing", "SolvedPlan",
           "CONTACT_JUMP",
           "GOAL_TOLERANCE", "UPRIGHT_TOLERANCE"]

GOAL_TOLERANCE = 0.05  # m: the open-loop re-simulation must end this close to x_goal
UPRIGHT_TOLERANCE = 0.1  # rad: ... and this close to upright


class ResimCheck(NamedTuple):
    """The plan rolled out open loop in the JAX simulator.

    Attributes:
      t: (M+1,) [s] at every physics step; states (M+1, 10); wheel_force,
        support_force (M, 2) [N] per step.
      knot_error: max |state difference| at the plan's knots [state units].
      final_x_error: |x(T) - x_goal| [m]; final_theta [rad]; final_speed
        |xd(T)| [m/s].
      min_z_over_gap: lowest wheel-centre height while the wheel is over the
        pit [m] (``nan``: never over it; the step terrain has no pit); the
        older judge's number (a wheel on the far rim's corner dips below
        ``R_w`` with its x still inside the gap).
      contact_depth: the deepest terrain point the wheel's disc touched over
        the pit and its edges, in m below the rim
        (:func:`~vlwip_jax.tasks.clearance.pit_clearance`; ``nan``: step
        terrain, or never near the pit).
      cleared: the wheel never touched the pit's walls or floor deeper than
        :data:`~vlwip_jax.tasks.clearance.RIM_MARGIN` below the rim and it
        ended beyond the far edge (pit terrain), or it ended on the step's
        top (step terrain).
      success: cleared, within :data:`GOAL_TOLERANCE` of the goal and within
        :data:`UPRIGHT_TOLERANCE` of upright.
      flights: :class:`~vlwip_jax.tasks.contact_jump.Flight` list.
    """

    t: np.ndarray
    states: np.ndarray
    wheel_force: np.ndarray
    support_force: np.ndarray
    knot_error: float
    final_x_error: float
    final_theta: float
    final_speed: float
    min_z_over_gap: float
    cleared: bool
    success: bool
    flights: list
    contact_depth: float = math.nan


def contact_task(gap_start=None, gap_end=None, x_goal=None, horizon=None, intervals=None,
                 step_height=None, landing_margin=None,
                 landing_rise=None, gentle_first=None,
                 contact_sweeps=None) -> cj.ContactJumpTask:
    """The :class:`~vlwip_jax.tasks.contact_jump.ContactJumpTask` with the
    command's overrides; :class:`RequestError` names a bad one."""
    task = cj.ContactJumpTask()
    changes = {k: v for k, v in dict(gap_start=gap_start, gap_end=gap_end, x_goal=x_goal,
                                     horizon=horizon, intervals=intervals,
                                     step_height=step_height,
                                     landing_margin=landing_margin,
                                     landing_rise=landing_rise,
                                     contact_sweeps=contact_sweeps).items() if v is not None}
    if step_height is not None and (gap_start is not None or gap_end is not None):
        raise RequestError(f"--step-height {step_height:g} replaces the pit: give it without "
                           "--gap-start/--gap-end")
    if step_height is not None and step_height <= 0:
        raise RequestError(f"--step-height {step_height:g} must be positive")
    task = dataclasses.replace(task, **changes)
    if gentle_first is not None:
        task = dataclasses.replace(task, annealing=dataclasses.replace(
            task.annealing, gentle_first=bool(gentle_first)))
    try:
        return task.validate()
    except ValueError as err:
        flags = {"gap_end": "--gap-end", "gap_start": "--gap-start", "x_goal": "--x-goal",
                 "horizon": "--horizon", "intervals": "--intervals",
                 "step_position": "--step-height", "step_height": "--step-height",
                 "landing_margin": "--landing-margin", "landing_rise": "--landing-rise",
                 "contact_sweeps": "--contact-sweeps"}
        text = str(err)
        for field, flag in flags.items():
            text = text.replace(field, flag)
        raise RequestError(text) from None


def resimulate(params: VLWIPParams, task: cj.ContactJumpTask, states: np.ndarray,
               controls: np.ndarray, terrain_scale: float = 1.0) -> ResimCheck:
    """Roll ``controls`` (N, 2) out open loop from ``task``'s start in the JAX
    simulator at its own settings (``SimConfig()``: 1 ms steps; the contact
    model's defaults, ``task.contact_sweeps`` sweeps) on ``task``'s terrain
    (its features scaled by ``terrain_scale``: an annealing level's), and
    judge the outcome."""
    from vlwip_jax.sim.rollout import SimConfig, rollout

    config = SimConfig(contact_sweeps=task.contact_sweeps)
    U = np.repeat(np.asarray(controls, float), task.substeps, axis=0)
    if not math.isclose(config.dt, task.physics_step):
        raise ValueError(f"the task's physics step {task.physics_step} s is not the "
                         f"simulator's {config.dt} s")
    traj = rollout(params, task.terrain(terrain_scale), jnp.asarray(task.start_state(params)),
                   jnp.asarray(U), config)
    X = np.asarray(traj.states)
    knots = X[::task.substeps]
    final = X[-1]
    R = float(params.R_w)
    if task.has_pit:
        judge = pit_clearance(X, R, task.terrain(terrain_scale), task.gap_start, task.gap_end)
        min_z, cleared, depth = judge.min_z_over_gap, judge.cleared, judge.contact_depth
    else:
        min_z, depth = math.nan, math.nan
        cleared = on_step_top(final, R, task.step_position, task.step_height)
    x_err = float(abs(final[S.x] - task.x_goal))
    ok = bool(np.all(np.isfinite(final)) and cleared and x_err <= GOAL_TOLERANCE
              and abs(final[S.theta]) <= UPRIGHT_TOLERANCE)
    wheel = np.asarray(traj.wheel_force)
    return ResimCheck(
        t=np.asarray(traj.t), states=X, wheel_force=wheel,
        support_force=np.asarray(traj.support_force),
        knot_error=float(np.max(np.abs(knots - np.asarray(states)))),
        final_x_error=x_err, final_theta=float(final[S.theta]),
        final_speed=float(abs(final[S.xd])), min_z_over_gap=min_z, cleared=cleared,
        success=ok, flights=cj.flights(np.asarray(traj.t), X, wheel, params),
        contact_depth=depth)


def resim_entries(check: ResimCheck) -> dict:
    """The check as ``summary.json`` entries."""
    return {"resim_success": check.success, "resim_cleared": check.cleared,
            "resim_knot_error": check.knot_error,
            "resim_final_x_error_m": check.final_x_error,
            "resim_final_theta_rad": check.final_theta,
            "resim_final_speed_mps": check.final_speed,
            "resim_min_z_over_gap_m": check.min_z_over_gap,
            "resim_pit_contact_depth_m": check.contact_depth,
            "flights": [f._asdict() for f in check.flights]}


def tracker_plan(task: cj.ContactJumpTask, result: cw.ContactJumpResult, params: VLWIPParams):
    """The accepted plan as a :class:`~vlwip_jax.control.jump.JumpPlan` for
    the jump tracker: knots, controls, the solver's gains and the phases from
    the plan's wheel force (:func:`~vlwip_jax.tasks.contact_jump.contact_phases`)."""
    from vlwip_jax.control.jump import JumpPlan

    sol, data = result.solution, result.data
    wheel, _ = cj.plan_forces(data, sol.states, sol.controls, task.substeps,
                              float(task.physics_step), sweeps=task.contact_sweeps)
    x = np.asarray(sol.states)[:, S.x]
    phase = cj.main_flight_phases(cj.contact_phases(np.asarray(wheel), params, x), x)
    t = np.arange(task.intervals + 1) * (task.horizon / task.intervals)
    return JumpPlan(t=t, X=np.asarray(sol.states), U=np.asarray(sol.controls),
                    K=np.asarray(sol.gains), phase=phase)


def plan_task_of(task: cj.ContactJumpTask, t: np.ndarray) -> cj.ContactJumpTask:
    """``task`` on the grid of a plan's knot times ``t`` (N+1,) [s] (a plan of
    ``--optimize-time`` has its own ``T`` and ``N``); ``ValueError`` if its
    intervals are not whole physics steps."""
    N = len(t) - 1
    return dataclasses.replace(task, horizon=round(float(t[-1]), 12), intervals=N).validate()


def terrain_entries(task: cj.ContactJumpTask) -> dict:
    """The summary's ``terrain`` entry of a plan for ``task`` (what
    :func:`plan_file_task` reads back)."""
    return {"pit": [task.gap_start, task.gap_end] if task.has_pit else None,
            "pit_depth_m": task.pit_depth if task.has_pit else 0.0,
            "step_height_m": task.step_height, "step_position_m": task.step_position,
            "landing_margin_m": task.landing_margin, "landing_rise_m": task.landing_rise}


def plan_file_task(path) -> cj.ContactJumpTask:
    """The task a ``plan.npz`` of ``vlwip plan jump --contact-implicit`` was
    planned for (terrain, goal, grid), read from the ``summary.json`` written
    beside it; ``ValueError`` naming what is missing or wrong."""
    summary_path = Path(path).with_name("summary.json")
    try:
        summary = json.loads(summary_path.read_text())
    except FileNotFoundError:
        raise ValueError(f"no summary.json beside {path}: the plan's terrain and goal are "
                         "unknown") from None
    except json.JSONDecodeError as err:
        raise ValueError(f"{summary_path} is not JSON: {err}") from None
    if not summary.get("contact_implicit"):
        raise ValueError(f"{summary_path} is not that of a --contact-implicit plan")

    def number(entries, key, kind=float):
        try:
            return kind(entries[key])
        except (KeyError, TypeError, ValueError):
            raise ValueError(f"{summary_path}: no usable task in it ({key!r} is "
                             f"{entries.get(key, 'missing')!r})") from None

    terrain = summary.get("terrain")
    if not isinstance(terrain, dict):
        raise ValueError(f"{summary_path}: no usable task in it ('terrain' is {terrain!r})")
    if terrain.get("pit") is not None:
        pit = terrain["pit"]
        try:
            start, end = (float(v) for v in pit)
        except (TypeError, ValueError):
            raise ValueError(f"{summary_path}: no usable task in it ('pit' is {pit!r})") from None
        shape = dict(gap_start=start, gap_end=end, pit_depth=number(terrain, "pit_depth_m"),
                     step_height=0.0)
    else:
        shape = dict(step_height=number(terrain, "step_height_m"),
                     step_position=number(terrain, "step_position_m"))
    task = dataclasses.replace(
        cj.ContactJumpTask(), **shape, x_goal=number(summary, "x_goal_m"),
        horizon=number(summary, "horizon_s"), intervals=number(summary, "intervals", int),
        landing_margin=number(terrain, "landing_margin_m"),
        landing_rise=number(terrain, "landing_rise_m"),
        contact_sweeps=(number(summary, "contact_sweeps", int) if "contact_sweeps" in summary
                        else 1))
    return task.validate()


def load_tracker_plan(path, task: cj.ContactJumpTask):
    """The :class:`~vlwip_jax.control.jump.JumpPlan` of a ``plan.npz`` written
    by ``vlwip plan jump --contact-implicit`` (knots, controls, gains, the
    phases from the re-simulation's contact forces); ``ValueError`` if it is
    not one for ``task``'s terrain (its grid, ``T`` and ``N``, is the plan's
    own: :func:`plan_task_of`)."""
    from vlwip_jax.control.jump import JumpPlan

    with np.load(path) as z:
        if "gains" not in z:
            raise ValueError("not a --contact-implicit plan (no gains)")
        t, X, U, K, phase = (np.asarray(z[k]) for k in ("t", "states", "controls", "gains",
                                                         "phase"))
    N = len(U)
    if X.shape != (N + 1, 10) or U.shape != (N, 2) or K.shape != (N, 2, 10):
        raise ValueError(f"expected {N} intervals of [q, qd] (10), got states {X.shape}, "
                         f"controls {U.shape}, gains {K.shape}")
    plan_task_of(task, t)  # its intervals whole physics steps
    if not ((phase == 1).any() and (phase == 2).any()):
        raise ValueError("the plan has no flight to track")
    if not np.all(np.isfinite(X)) or not np.all(np.isfinite(K)):
        raise ValueError("the plan holds non-finite numbers")
    return JumpPlan(t=t, X=X, U=U, K=K, phase=cj.main_flight_phases(phase, X[:, S.x]))


# -- the planner of `vlwip plan jump --contact-implicit` ----------------------------

def contact_jump_spec(params: VLWIPParams, o: PlanOptions) -> PlanSpec:
    """The jump through the contact simulator from the naive guess
    (:mod:`vlwip_jax.tasks.contact_jump`); the phases come after the solve."""
    task = contact_task(o.gap_start, o.gap_end, o.x_goal, o.horizon, o.intervals,
                        o.step_height, o.landing_margin, o.landing_rise,
                        o.gentle_first or None, o.contact_sweeps)
    check_reach(task.x_goal, task.horizon, params)
    return _spec_of(params, task)


def _spec_of(params: VLWIPParams, task: cj.ContactJumpTask, warm=None) -> PlanSpec:
    dtype = jnp.result_type(float)
    s0 = jnp.asarray(task.start_state(params), dtype)
    U0 = jnp.broadcast_to(task_lib.hold_control(params), (task.intervals, 2)).astype(dtype)
    data = cj.contact_jump_data(params, task)
    dts = np.full(task.intervals, task.horizon / task.intervals)
    gap = (task.gap_start, task.gap_end) if task.has_pit else None
    problem = cj.task_problem(task)
    return PlanSpec("jump", problem,
                    s0, U0, data, dts, np.zeros(task.intervals, np.int64), task.x_goal, gap,
                    np.inf, task.terrain(), False, task, warm)


class SolvedPlan(NamedTuple):
    """``PlanSpec.warm`` of a contact plan solved already (by
    ``--optimize-time``): the solution on the spec's grid and the walk's
    summary entry."""

    solution: object
    walk: dict


def _walk(spec: PlanSpec, progress: Progress):
    res = cw.solve_contact_jump(spec.data.params, spec.task,
                                progress=lambda line: progress("  " + line))
    walk = {"annealing": [r._asdict() for r in res.levels],
            "reached_final_level": res.reached_final,
            "final_level_feasible": bool(res.reached_final and res.levels[-1].accepted),
            # the goal violation the last level was accepted at (None: the
            # solver's own tolerance); the re-simulation judges the plan
            "final_level_tolerance": spec.task.annealing.final_violation}
    return res, walk


def solve_contact_plan(spec: PlanSpec, progress: Progress = quiet):
    """The annealing walk (:func:`vlwip_jax.tasks.contact_walk.solve_contact_jump`);
    with ``spec.warm`` a :class:`SolvedPlan`, that plan."""
    if isinstance(spec.warm, SolvedPlan):
        return spec.warm.solution, spec.warm.walk
    res, walk = _walk(spec, progress)
    sol = res.solution if res.solution is not None else res.last_solution
    return sol, walk


def optimize_contact_timing(spec: PlanSpec, params: VLWIPParams, options: PlanOptions,
                            out, progress: Progress = quiet):
    """``--contact-implicit --optimize-time``: the walk at ``spec.task``'s
    horizon, the descent on ``T`` at its last level
    (:func:`vlwip_jax.tasks.contact_timing.optimize_contact_horizon`), ``T``
    snapped to whole 1 ms physics steps per interval and the last level
    re-solved there (:func:`~vlwip_jax.tasks.contact_timing.solve_snapped`).
    Returns the spec of the snapped task holding that plan
    (:class:`SolvedPlan`) and the timing summary. If the walk fails, its
    plan at the start horizon, no descent."""
    from vlwip_jax.experiments.plan_timing import plot_timing
    from vlwip_jax.tasks import contact_timing as ct

    task = spec.task
    progress(f"optimising the horizon: the walk at T = {task.horizon:g} s first")
    res, walk = _walk(spec, progress)
    if not walk["final_level_feasible"]:
        progress("the walk did not reach a feasible last level: no timing descent")
        sol = res.solution if res.solution is not None else res.last_solution
        return spec._replace(warm=SolvedPlan(sol, walk)), {
            "mode": "total", "stop": "walk failed", "converged": False, "history": []}

    def report(step, r):
        progress(f"  step {step:3d}: T = {r.horizon:.4f} s (physics step "
                 f"{1e3 * r.physics_step:.4f} ms), cost {r.cost:.6g}, violation "
                 f"{r.max_violation:.2e}, dJ/dT {r.gradient:+.4g} 1/s, {r.status}"
                 f"{'' if r.accepted else ' (NOT accepted)'} ({r.seconds:.0f} s)")

    hr = ct.optimize_contact_horizon(params, task, res.solution, steps=options.timing_steps,
                                     progress=report)
    best = hr.history[hr.best]
    snapped, sol, data, seconds = ct.solve_snapped(params, task, best.horizon, hr.solution)
    tol = cw.final_level_tolerance(task, cw.CONTACT_JUMP_SOLVER_OPTIONS)
    feasible = bool(np.isfinite(float(sol.max_violation)) and float(sol.max_violation) <= tol)
    progress(f"best T = {best.horizon:.4f} s ({hr.stop}); snapped to T = {snapped.horizon:g} s "
             f"= {snapped.intervals} intervals of {snapped.substeps} x "
             f"{1e3 * snapped.physics_step:g} ms: cost {float(sol.cost):.6g}, violation "
             f"{float(sol.max_violation):.2e}{'' if feasible else ' (NOT accepted)'} "
             f"({seconds:.0f} s)")
    walk = dict(walk, final_level_feasible=feasible)
    snap = {"horizon_s": snapped.horizon, "intervals": snapped.intervals,
            "substeps": snapped.substeps, "physics_step_s": snapped.physics_step,
            "cost": float(sol.cost), "max_violation": float(sol.max_violation),
            "status": Status(int(sol.status)).name, "accepted": feasible,
            "seconds": seconds}
    timing = {"mode": "total", "best_index": hr.best, "stop": hr.stop,
              "converged": hr.stop in ("gradient", "step", "bound"),
              "start_horizon_s": task.horizon, "best_horizon_s": best.horizon,
              "snap": "intervals", "snapped": snap,
              "history": [r._asdict() for r in hr.history]}
    if out is not None:
        progress(f"wrote {plot_timing(Path(out), hr.history, hr.best)}")
    return _spec_of(params, snapped, SolvedPlan(sol, walk)), timing


def check_contact_plan(spec: PlanSpec, params: VLWIPParams, states, controls):
    """Open-loop re-simulation in the JAX simulator at its own settings; the
    phases from its wheel force."""
    task = spec.task
    check = resimulate(params, task, states, controls)
    wheel = check.wheel_force.reshape(task.intervals, task.substeps, 2)
    phase = cj.contact_phases(wheel, params, check.states[::task.substeps, S.x])
    entries = resim_entries(check)
    entries.update(terrain=terrain_entries(task), contact_implicit=True,
                   contact_sweeps=task.contact_sweeps)
    return check, entries, {"phase": phase}


def contact_plan_forces(spec: PlanSpec, Y, V, check) -> np.ndarray:
    """The re-simulation's wheel force averaged over each interval."""
    task = spec.task
    return check.wheel_force.reshape(task.intervals, task.substeps, 2).mean(axis=1)


CONTACT_JUMP = Planner("T3 through the contact simulator: no mode schedule, no gap rows "
                       "(--contact-implicit)", contact_jump_spec, solve_contact_plan,
                       contact_plan_forces, check_contact_plan, solve_twice=False,
                       optimize_time=optimize_contact_timing)
