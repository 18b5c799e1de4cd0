"""``vlwip plan``: build a planning task's problem from its dataclass and a
few overrides, solve it, check the plan independently, and write it.

Each planning task (``drive`` T1, ``swingup`` T2, ``jump`` T3) is a
:class:`Planner` in :data:`PLANNERS`: how to build its :class:`PlanSpec`,
how to solve it (``jump``: continuation from the naive guess) and how to
read the ground force off the solution. The solve runs twice: the first call
compiles and solves, the second (warm) one times the solve alone.

Outputs (:func:`write_plan`): ``plan.npz`` (``t`` (N+1,), ``states`` (N+1,
10) full ``[q, qd]``, ``controls`` (N, 2) ``[tau, f]``, ``forces`` (N, 2)
ground force ``[lambda_x, lambda_z]`` per interval (zero in flight),
``phase`` (N,) 0 ground (free; pre-takeoff), 1 flight, 2 post-touchdown, 3
lying on the support, and for ``swingup`` ``support_forces`` (N,) [N]),
``summary.json``, ``plan.png`` and ``plan.gif``; ``--optimize-time`` (jump)
and the lift-off optimisation (swingup) add ``timing.png``.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax import ocp
from vlwip_jax import tasks as task_lib
from vlwip_jax.experiments.common import Progress, RequestError, check_writable, quiet
from vlwip_jax.model import terrain as terrain_lib
from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.model.state import STATE_NAMES, S, lift_ground_state
from vlwip_jax.tasks import DriveTask, JumpTask, SwingUpTask
from vlwip_jax.tasks.checks import PlanCheck, check_plan, check_swingup_plan

__all__ = ["PlanOptions", "PlanSpec", "Planner", "PlanResult", "PLANNERS", "TIMING_MODES",
           "JUMP_SOLVERS",
           "build_plan", "solve_plan", "write_plan", "plan_task"]

TIMING_MODES = ("total", "phases")
JUMP_SOLVERS = ("continuation", "shooting")
FLIGHT = 1  # phase label of the flight intervals


class PlanOptions(NamedTuple):
    """Overrides of a task's numbers (``None``: the task's own).

    Attributes:
      horizon: ``T`` [s].
      intervals: ``N`` (jump: split in the task's pre:flight:post proportions).
      x_goal: goal wheel position [m] (drive, jump).
      gap_start, gap_end: wheel-centre x of the gap's edges [m] (jump).
      optimize_time: jump: ``"total"`` or ``"phases"`` timing optimisation first.
      timing_steps: optimiser steps of ``optimize_time`` and of the lift-off time.
      theta0: swingup: the pitch lying on the support [rad].
      liftoff_window: swingup: the end of the lift-off window [s] (it starts at 0).
      liftoff_time: swingup: a fixed lift-off time [s] (``None``: optimised).
      contact_implicit: jump: plan through the contact simulator, no mode
        schedule (:mod:`vlwip_jax.tasks.contact_jump`).
      step_height: jump --contact-implicit: a step up of this rise [m] at
        x = 1 m instead of the pit.
      solver: jump: ``"continuation"`` (the walk of :func:`vlwip_jax.tasks.
        solve_jump`) or ``"shooting"`` (one multiple-shooting solve from the
        naive knots, :func:`vlwip_jax.tasks.solve_jump_shooting`; the walk if
        that one does not converge).
    """

    horizon: float | None = None
    intervals: int | None = None
    x_goal: float | None = None
    gap_start: float | None = None
    gap_end: float | None = None
    optimize_time: str | None = None
    timing_steps: int = 25
    theta0: float | None = None
    liftoff_window: float | None = None
    liftoff_time: float | None = None
    contact_implicit: bool = False
    step_height: float | None = None
    solver: str = "continuation"


class PlanSpec(NamedTuple):
    """One planning task ready to solve, plus what its outputs need."""

    name: str
    problem: ocp.Problem
    x0: jax.Array
    U0: jax.Array
    data: object
    dts: np.ndarray  # (N,) [s]
    phase: np.ndarray  # (N,) int
    x_goal: float | None
    gap: tuple[float, float] | None
    z_max: float
    terrain: object
    reduced: bool  # states are the reduced ground state (lift them)
    task: object  # the task dataclass
    warm: object = None  # a converged solution at these numbers (to start the final solve from)
    solver: str = "continuation"  # jump: one of JUMP_SOLVERS
    closed_form: bool = False  # jump, with warm: the warm plan's model (jump_problem(closed_form=))


class Planner(NamedTuple):
    """A planning task: one line of help, and its three steps.

    Attributes:
      help: one line for ``--help``.
      build: ``(params, options) -> PlanSpec``; raises :class:`RequestError`.
      solve: ``(spec) -> (solution, continuation summary or {})``.
      forces: ``(spec, states, controls, check) -> (N, 2)`` ground force.
      check: ``(spec, params, states (N+1, 10), controls (N, 2)) -> (check,
        summary entries, extra arrays)``: the independent check of the plan.
      optimize: ``None`` or ``(spec, params, options, out, progress) -> (spec,
        timing summary or None)``: what to optimise before the final solve.
      solve_twice: solve once to compile and once more to time the solve
        (``False``: one solve, its time includes the compilation).
    """

    help: str
    build: Callable[[VLWIPParams, PlanOptions], PlanSpec]
    solve: Callable[[PlanSpec], tuple]
    forces: Callable[[PlanSpec, jax.Array, jax.Array, PlanCheck], np.ndarray]
    check: Callable | None = None
    optimize: Callable | None = None
    solve_twice: bool = True


class PlanResult(NamedTuple):
    """A solved, checked plan: the arrays of ``plan.npz`` and the summary."""

    spec: PlanSpec
    arrays: dict
    summary: dict

    @property
    def converged(self) -> bool:
        return self.summary["converged"]


# -- building ----------------------------------------------------------------------

def _or(value, default):
    return default if value is None else value


def _check_reach(x_goal: float, horizon: float, params: VLWIPParams) -> None:
    """Rest to rest at the friction-limited acceleration ``mu g`` reaches
    ``mu g T^2 / 4`` at most; a goal beyond that cannot be feasible."""
    reach = float(params.mu) * float(params.g) * horizon**2 / 4.0
    if abs(x_goal) > reach:
        raise RequestError(f"--x-goal {x_goal:g} m is out of reach in --horizon {horizon:g} s: "
                           f"rest to rest at mu g covers at most {reach:.3g} m")


def _uniform(task) -> tuple[np.ndarray, np.ndarray]:
    """Interval lengths and phase labels of a one-phase task."""
    return (np.full(task.intervals, task.horizon / task.intervals),
            np.zeros(task.intervals, np.int64))


def _drive_spec(params: VLWIPParams, o: PlanOptions) -> PlanSpec:
    task = DriveTask()
    task = dataclasses.replace(task, x_goal=_or(o.x_goal, task.x_goal),
                               horizon=_or(o.horizon, task.horizon),
                               intervals=_or(o.intervals, task.intervals))
    _check_reach(task.x_goal, task.horizon, params)
    y0, U0 = task_lib.drive_initial_guess(params, task)
    dts, phase = _uniform(task)
    return PlanSpec("drive", task_lib.drive_problem(task.intervals), y0, U0,
                    task_lib.drive_data(params, task), dts, phase, task.x_goal, None, np.inf,
                    terrain_lib.flat(), True, task)


def _swingup_spec(params: VLWIPParams, o: PlanOptions) -> PlanSpec:
    if o.x_goal is not None:
        raise RequestError(f"--x-goal {o.x_goal:g}: the swingup task leaves x free")
    task = SwingUpTask()
    horizon, N = _or(o.horizon, task.horizon), _or(o.intervals, task.intervals)
    n_lying = max(1, round(N * task.intervals_lying / task.intervals))
    if N - n_lying < 1:
        raise RequestError(f"--intervals {N} is too few for the lying and the free phase")
    window = (0.0, _or(o.liftoff_window, task.liftoff_window[1]))
    if window[1] >= horizon:  # the whole horizon: the body may coast on the support
        window = (0.0, horizon * (1.0 - 1.0 / N))
    task = dataclasses.replace(task, horizon=horizon, intervals=N, intervals_lying=n_lying,
                               theta0=_or(o.theta0, task.theta0), liftoff_window=window,
                               liftoff_time=o.liftoff_time)
    cap = task_lib.liftoff_capability(params, task.theta0)
    if cap["thetadd_max"] <= 0.0:
        raise RequestError(
            f"swingup from theta0 = {task.theta0:.4g} rad is infeasible: lying there the "
            f"controls give the body at best thetadd = {cap['thetadd_max']:.3g} rad/s^2 (< 0); "
            f"lifting it needs |tau| >= {cap['tau_needed']:.3g} N m, above tau_max = "
            f"{float(params.tau_max):g} N m (gravity's m_b g l_min = "
            f"{float(params.m_b * params.g * params.l_min):.3g} N m at theta = -pi/2), and a "
            f"larger motor would not help: inside the friction cone (mu = "
            f"{float(params.mu):g}) lifting it leaves at best ldd = {cap['ldd_best']:.3g} "
            f"m/s^2, the leg collapses onto its stop")
    try:
        task = task.validate(params)
    except ValueError as e:
        raise RequestError(str(e)) from None
    data = task_lib.swingup_data(params, task)
    y0, U0 = task_lib.swingup_initial_guess(params, task, data)
    return PlanSpec("swingup", task_lib.swingup_problem(task), y0, U0, data,
                    np.asarray(task_lib.swingup_interval_dts(data, task)),
                    task_lib.swingup_phase_labels(task).astype(np.int64), None, None, np.inf,
                    terrain_lib.flat(), True, task)


def _split_intervals(total: int, task: JumpTask) -> tuple[int, int, int]:
    """``total`` jump intervals in the proportions of ``task``'s counts."""
    counts = np.array([task.intervals_pre, task.intervals_flight, task.intervals_post], float)
    n_pre, n_flight = (max(1, int(round(total * c / counts.sum()))) for c in counts[:2])
    n_post = total - n_pre - n_flight
    if n_post < 1:
        raise RequestError(f"--intervals {total} is too few for the three jump phases "
                           "(at least 3)")
    return n_pre, n_flight, n_post


def _jump_spec(params: VLWIPParams, o: PlanOptions) -> PlanSpec:
    task = JumpTask()
    gap_start, gap_end = _or(o.gap_start, task.gap_start), _or(o.gap_end, task.gap_end)
    x_goal, horizon = _or(o.x_goal, task.x_goal), _or(o.horizon, task.horizon)
    if gap_end <= gap_start:
        raise RequestError(f"--gap-end {gap_end:g} must exceed --gap-start {gap_start:g}")
    if gap_start <= 0:
        raise RequestError(f"--gap-start {gap_start:g} must lie ahead of the start x = 0")
    if x_goal < gap_end:
        raise RequestError(f"--x-goal {x_goal:g} lies before the gap's far edge "
                           f"--gap-end {gap_end:g}")
    _check_reach(x_goal, horizon, params)
    if o.intervals is not None:
        n_pre, n_fl, n_post = _split_intervals(o.intervals, task)
        task = dataclasses.replace(task, intervals_pre=n_pre, intervals_flight=n_fl,
                                   intervals_post=n_post)
    task = dataclasses.replace(task, gap_start=gap_start, gap_end=gap_end, x_goal=x_goal,
                               horizon=horizon)
    data = task_lib.jump_data(params, task)
    s0, U0 = task_lib.jump_initial_guess(params, task, data)  # the naive guess
    counts = (task.intervals_pre, task.intervals_flight, task.intervals_post)
    return PlanSpec("jump", task_lib.jump_problem(counts), s0, U0, data,
                    np.asarray(task_lib.jump_interval_dts(data, task)),
                    task_lib.jump_phase_labels(task).astype(np.int64), x_goal,
                    (gap_start, gap_end), task.z_max, task.terrain(), False, task,
                    solver=o.solver)


# -- solving and forces --------------------------------------------------------------

def _solve_direct(spec: PlanSpec):
    sol = ocp.solve(spec.problem, spec.x0, spec.U0, spec.data, options=ocp.SolverOptions())
    return jax.block_until_ready(sol), {}


def _solve_by_continuation(spec: PlanSpec):
    """From the naive guess along the homotopy of :func:`vlwip_jax.tasks.solve_jump`;
    with ``spec.solver == "shooting"`` first one multiple-shooting solve
    (:func:`vlwip_jax.tasks.solve_jump_shooting`), the walk only if that one
    did not converge. With ``spec.warm`` (the timing optimisation's best
    plan) first one multiple-shooting solve warm from it, whatever the solver."""
    if spec.warm is not None:
        sol = jax.block_until_ready(task_lib.solve_jump_shooting(
            spec.data, spec.task, warm=spec.warm, closed_form=spec.closed_form))
        if bool(sol.converged):
            return sol, {"solver": "shooting, warm from the timing's best plan", "solves": 1,
                         "failures": 0}
    if spec.solver == "shooting" or spec.warm is not None:
        sol = jax.block_until_ready(task_lib.solve_jump_shooting(spec.data, spec.task))
        if bool(sol.converged):
            return sol, {"solver": "shooting", "solves": 1, "failures": 0}
    res = jax.block_until_ready(task_lib.solve_jump(spec.data, spec.task))
    walk = {"solves": int(res.solves), "failures": int(res.failures)}
    if spec.solver == "shooting" or spec.warm is not None:
        walk["solver"] = "shooting did not converge; continuation"
    return res.solution, walk


def _solve_swingup(spec: PlanSpec):
    """By continuation in the free phase's duration from the guess policy's
    rollout (:func:`vlwip_jax.tasks.solve_swingup`)."""
    res = None
    if spec.warm is not None:  # the lift-off optimisation's best plan
        res = jax.block_until_ready(task_lib.solve_swingup(spec.data, spec.task, spec.warm))
    if res is None or not bool(res.solution.converged):
        res = jax.block_until_ready(task_lib.solve_swingup(spec.data, spec.task))
    return res.solution, {"solves": int(res.solves), "failures": int(res.failures)}


def _check_jump_or_drive(spec: PlanSpec, params: VLWIPParams, states, controls):
    check = check_plan(params, states, controls, spec.phase == FLIGHT, spec.dts,
                       x_goal=spec.x_goal, gap=spec.gap, z_max=spec.z_max)
    return check, {"defect_max": check.defect_max,
                   "com_flight_error": check.com_flight_error}, {}


def _check_swingup(spec: PlanSpec, params: VLWIPParams, states, controls):
    task = spec.task
    lying = spec.phase == task_lib.SUPPORT_PHASE
    check = check_swingup_plan(params, states, controls, lying, spec.dts, task.theta0)
    t_lo = float(spec.data.durations[0])
    k_lo = int(task.intervals_lying)
    entries = {"defect_max": check.defect_max, "support_force_min_n": check.support_min,
               "theta_below_theta0_rad": check.theta_drop,
               "falls_back_on_support": bool(check.theta_drop > 1e-6),
               "liftoff_time_s": t_lo, "liftoff_leg_m": float(states[k_lo, S.l]),
               "peak_braking_torque_nm": float(-np.min(controls[:, 0])),
               "leg_length_m": {"min": float(np.min(states[:, S.l])),
                                "max": float(np.max(states[:, S.l])),
                                "final": float(states[-1, S.l])},
               "theta0_rad": float(task.theta0),
               "liftoff_window_s": list(task.liftoff_window)}
    return check, entries, {"support_forces": check.support}


def _optimize_liftoff(spec: PlanSpec, params: VLWIPParams, options: PlanOptions,
                      out: Path | None, progress: Progress):
    """Projected gradient descent on the lift-off time inside its window
    (:func:`vlwip_jax.tasks.optimize_liftoff`); skipped for a fixed lift-off."""
    task = spec.task
    if task.liftoff_time is not None:
        return spec, None
    progress(f"optimising the lift-off time in [{task.liftoff_window[0]:g}, "
             f"{task.liftoff_window[1]:g}] s from {task.first_liftoff_time():.3f} s, "
             f"{options.timing_steps} steps at most")
    history, best = task_lib.optimize_liftoff(params, task, steps=options.timing_steps,
                                              progress=progress)
    if best is None:
        raise RequestError("no lift-off time visited gave a converged plan")
    data, solution = best
    t_best = float(data.durations[0])
    progress(f"best lift-off time {t_best:.4f} s")
    task = dataclasses.replace(task, liftoff_time=t_best)
    spec = spec._replace(task=task, data=data, warm=solution,
                         dts=np.asarray(task_lib.swingup_interval_dts(data, task)))
    timing = {"mode": "liftoff", "history": [r._asdict() for r in history]}
    if out is not None:
        progress(f"wrote {_plot_liftoff(Path(out), history, t_best)}")
    return spec, timing


def _plot_liftoff(out: Path, history, t_best: float) -> Path:
    """``out/timing.png``: the cost at the visited lift-off times."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    ok = [r for r in history if r.converged]
    fig, ax = plt.subplots(figsize=(5, 3.4))
    ax.plot([r.liftoff_time for r in ok], [r.cost for r in ok], "o-", ms=3)
    ax.axvline(t_best, color="r", lw=0.8, label=f"best {t_best:.3f} s")
    ax.set(xlabel="lift-off time [s]", ylabel="optimal cost J*",
           title="swing-up: cost at the visited lift-off times")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "timing.png", dpi=120)
    plt.close(fig)
    return out / "timing.png"


def _kkt_forces(force_fn):
    """The ground force of the reduced model's KKT system at each interval's start."""
    def forces(spec: PlanSpec, Y, V, check: PlanCheck) -> np.ndarray:
        p = spec.data.params
        return np.asarray(jax.vmap(lambda y, v: force_fn(p, y, v))(Y[:-1], V))
    return forces


def _checked_forces(spec: PlanSpec, Y, V, check: PlanCheck) -> np.ndarray:
    """The independent check's force: at the post-impact interval start, 0 in flight."""
    return np.asarray(check.lam)


# -- jump --contact-implicit (issue 13) ---------------------------------------------

def _contact_jump_spec(params: VLWIPParams, o: PlanOptions) -> PlanSpec:
    """The jump through the contact simulator from the naive guess
    (:mod:`vlwip_jax.tasks.contact_jump`); the phases come after the solve."""
    from vlwip_jax.experiments import contact_planning
    from vlwip_jax.tasks import contact_jump

    task = contact_planning.contact_task(o.gap_start, o.gap_end, o.x_goal, o.horizon,
                                         o.intervals, o.step_height)
    _check_reach(task.x_goal, task.horizon, params)
    dtype = jnp.result_type(float)
    s0 = jnp.asarray(task.start_state(params), dtype)
    U0 = jnp.broadcast_to(task_lib.hold_control(params), (task.intervals, 2)).astype(dtype)
    data = contact_jump.contact_jump_data(params, task)
    dts = np.full(task.intervals, task.horizon / task.intervals)
    gap = (task.gap_start, task.gap_end) if task.has_pit else None
    return PlanSpec("jump", contact_jump.contact_jump_problem(task.intervals, task.substeps,
                                                               float(task.physics_step)),
                    s0, U0, data, dts, np.zeros(task.intervals, np.int64), task.x_goal, gap,
                    np.inf, task.terrain(), False, task)


def _solve_contact_jump(spec: PlanSpec, progress: Progress = quiet):
    """The annealing walk (:func:`vlwip_jax.tasks.contact_jump.solve_contact_jump`)."""
    from vlwip_jax.tasks import contact_jump

    res = contact_jump.solve_contact_jump(spec.data.params, spec.task,
                                          progress=lambda line: progress("  " + line))
    sol = res.solution if res.solution is not None else res.last_solution
    walk = {"annealing": [r._asdict() for r in res.levels],
            "reached_final_level": res.reached_final,
            "final_level_feasible": bool(res.reached_final and res.levels[-1].accepted)}
    return sol, walk


def _check_contact_jump(spec: PlanSpec, params: VLWIPParams, states, controls):
    """Open-loop re-simulation in the JAX simulator at its own settings; the
    phases from its wheel force."""
    from vlwip_jax.experiments import contact_planning
    from vlwip_jax.tasks import contact_jump

    task = spec.task
    check = contact_planning.resimulate(params, task, states, controls)
    wheel = check.wheel_force.reshape(task.intervals, task.substeps, 2)
    phase = contact_jump.contact_phases(wheel, params)
    entries = contact_planning.resim_entries(check)
    entries.update(terrain={"pit": list(spec.gap) if spec.gap else None,
                            "pit_depth_m": task.pit_depth if task.has_pit else 0.0,
                            "step_height_m": task.step_height,
                            "step_position_m": task.step_position},
                   contact_implicit=True)
    return check, entries, {"phase": phase}


def _contact_forces(spec: PlanSpec, Y, V, check) -> np.ndarray:
    """The re-simulation's wheel force averaged over each interval."""
    task = spec.task
    return check.wheel_force.reshape(task.intervals, task.substeps, 2).mean(axis=1)


CONTACT_JUMP = Planner("T3 through the contact simulator: no mode schedule, no gap rows "
                       "(--contact-implicit)", _contact_jump_spec, _solve_contact_jump,
                       _contact_forces, _check_contact_jump, solve_twice=False)


PLANNERS: dict[str, Planner] = {
    "drive": Planner("T1: drive to --x-goal upright and stop (reduced ground state)",
                     _drive_spec, _solve_direct, _kkt_forces(task_lib.ground_force)),
    "swingup": Planner("T2: from driving on four wheels (lying on the support) to balancing "
                       "on two", _swingup_spec, _solve_swingup,
                       lambda spec, Y, V, check: np.asarray(check.lam), _check_swingup,
                       _optimize_liftoff),
    "jump": Planner("T3: jump over the gap [--gap-start, --gap-end] to --x-goal (three phases)",
                    _jump_spec, _solve_by_continuation, _checked_forces),
}
TIMED_TASKS = ("jump",)  # the tasks --optimize-time applies to


def build_plan(name: str, params: VLWIPParams, options: PlanOptions = PlanOptions()) -> PlanSpec:
    """The :class:`PlanSpec` of task ``name`` with ``options``; raises
    :class:`RequestError` for an unknown task, an option that does not apply
    to it, or numbers that cannot be feasible."""
    if name not in PLANNERS:
        raise RequestError(f"unknown task {name!r}; choose from {', '.join(PLANNERS)}")
    if options.step_height is not None and not options.contact_implicit:
        raise RequestError("--step-height needs --contact-implicit (the scheduled jump "
                           "knows the pit only)")
    if options.solver not in JUMP_SOLVERS:
        raise RequestError(f"--solver {options.solver!r}: choose from {', '.join(JUMP_SOLVERS)}")
    if options.solver != "continuation" and (name != "jump" or options.contact_implicit):
        raise RequestError(f"--solver {options.solver} applies to the scheduled jump only")
    if options.contact_implicit:
        if name != "jump":
            raise RequestError(f"--contact-implicit applies to the jump task only, not {name}")
        if options.optimize_time is not None:
            raise RequestError("--optimize-time is not available with --contact-implicit")
        return CONTACT_JUMP.build(params, options)
    if name != "jump" and (options.gap_start is not None or options.gap_end is not None):
        raise RequestError(f"--gap-start/--gap-end apply to the jump task only, not {name}")
    swing = {"--theta0": options.theta0, "--liftoff-window": options.liftoff_window,
             "--liftoff-time": options.liftoff_time}
    for flag, value in swing.items():
        if name != "swingup" and value is not None:
            raise RequestError(f"{flag} applies to the swingup task only, not {name}")
    if options.optimize_time is not None:
        if name not in TIMED_TASKS:
            raise RequestError(f"--optimize-time applies to the jump task only, not {name}")
        if options.optimize_time not in TIMING_MODES:
            raise RequestError(f"--optimize-time {options.optimize_time!r}: choose from "
                               f"{', '.join(TIMING_MODES)}")
    return PLANNERS[name].build(params, options)


def solve_plan(spec: PlanSpec, params: VLWIPParams, options: PlanOptions = PlanOptions(), *,
               out: Path | None = None, progress: Progress = quiet) -> PlanResult:
    """Solve ``spec`` (after optimising its timing if ``options.optimize_time``;
    ``timing.png`` goes to ``out``), check the plan with
    :func:`~vlwip_jax.tasks.checks.check_plan` and return it with its summary.
    Raises :class:`RequestError` if no timing visited gave a converged plan."""
    planner = _planner_of(spec)
    N = spec.problem.horizon
    goal = "x free" if spec.x_goal is None else f"goal x = {spec.x_goal:g} m"
    gap = "" if spec.gap is None else f", gap [{spec.gap[0]:g}, {spec.gap[1]:g}] m"
    progress(f"plan {spec.name}: {N} intervals over {float(np.sum(spec.dts)):g} s, {goal}{gap}")
    timing = None
    if options.optimize_time is not None:
        spec, timing = _optimize_timing(spec, params, options, out, progress)
    elif planner.optimize is not None:
        spec, timing = planner.optimize(spec, params, options, out, progress)

    first = 0.0
    if planner.solve_twice:
        start = time.perf_counter()
        planner.solve(spec)
        first = time.perf_counter() - start
        progress(f"first solve (compilation included) in {first:.2f} s")
        start = time.perf_counter()
        sol, walk = planner.solve(spec)
    else:
        start = time.perf_counter()
        sol, walk = planner.solve(spec, progress)
    warm = time.perf_counter() - start
    status = ocp.Status(int(sol.status)).name
    progress(f"warm solve in {warm:.2f} s: {status}, cost {float(sol.cost):.6g}, "
             f"max violation {float(sol.max_violation):.3g}, "
             f"{int(sol.outer_iterations)} outer / {int(sol.inner_iterations)} inner iterations")

    Y, V = sol.states, sol.controls
    states = np.asarray(lift_ground_state(spec.data.params, Y) if spec.reduced else Y)
    controls = np.asarray(V)[:, :2]
    check, entries, extra = (planner.check or _check_jump_or_drive)(spec, params, states,
                                                                     controls)
    forces = planner.forces(spec, Y, V, check)
    progress("independent check: " + ", ".join(
        f"{k} {v:.3g}" for k, v in entries.items() if isinstance(v, float)))
    summary = {
        "task": spec.name,
        # a walk that judges its own end (--contact-implicit: the last level
        # feasible) says so; otherwise the solver's status
        "converged": bool((walk or {}).get("final_level_feasible", bool(sol.converged))),
        "status": status,
        "cost": float(sol.cost),
        "max_violation": float(sol.max_violation),
        "iterations": {"outer": int(sol.outer_iterations), "inner": int(sol.inner_iterations)},
        "solve_time_s": warm,
        "compile_time_s": max(first - warm, 0.0) if planner.solve_twice else None,
        "horizon_s": float(np.sum(spec.dts)),
        "intervals": int(N),
        "time_optimized": timing is not None,
        "timing": timing,
        "continuation": walk or None,
        "x_goal_m": spec.x_goal,
        "gap_m": None if spec.gap is None else list(spec.gap),
        "final_state": dict(zip(STATE_NAMES, states[-1].tolist())),
        **entries,
        "params": params.as_dict(),
    }
    t = np.concatenate([[0.0], np.cumsum(spec.dts)])
    arrays = dict(t=t, states=states, controls=controls, forces=forces, phase=spec.phase)
    arrays.update(extra)
    if not planner.solve_twice:  # --contact-implicit: the tracker needs the gains
        arrays["gains"] = np.asarray(sol.gains)
    return PlanResult(spec, arrays, summary)


def _planner_of(spec: PlanSpec) -> Planner:
    from vlwip_jax.tasks.contact_jump import ContactJumpTask

    return CONTACT_JUMP if isinstance(spec.task, ContactJumpTask) else PLANNERS[spec.name]


def _optimize_timing(spec: PlanSpec, params: VLWIPParams, options: PlanOptions,
                     out: Path | None, progress: Progress):
    """Gradient descent on the jump's timing
    (:func:`~vlwip_jax.tasks.jump_timing.optimize_jump_timing`); returns the
    spec at the best converged timing and the history for the summary."""
    from vlwip_jax.tasks import jump_timing

    mode = options.optimize_time
    progress(f"optimising the timing ({mode}) from T = {float(np.sum(spec.dts)):.3f} s, "
             f"{options.timing_steps} steps at most")

    def report(step, r):
        progress(f"  step {step:3d}: T = {r.horizon:.4f} s, durations "
                 f"[{', '.join(f'{v:.4f}' for v in r.durations)}] s, cost {r.cost:.6g}, "
                 f"dJ/dD [{', '.join(f'{v:+.4f}' for v in r.gradient)}], "
                 f"defect {r.defect_max:.2g}, CoM error {r.com_flight_error:.2g} m, "
                 f"{'converged' if r.converged else 'NOT converged'} ({r.solve_time_s:.1f} s)")

    result = jump_timing.optimize_jump_timing(
        params, spec.task, mode=mode, steps=options.timing_steps,
        horizon=float(np.sum(spec.dts)), progress=report)
    history, best = result.history, result.best
    if best is None:
        raise RequestError("--optimize-time: no timing visited gave a converged plan")
    durations = np.asarray(history[best].durations)
    progress(f"best timing: T = {durations.sum():.4f} s, durations "
             f"[{', '.join(f'{v:.4f}' for v in durations)}] s, cost {history[best].cost:.6g} "
             f"({result.stop}: projected gradient {result.projected_gradient:.2g} 1/s, "
             f"{len(history)} solves)")
    data = spec.data._replace(durations=jnp.asarray(durations))
    # the final solve starts from the best timing's plan (the same compiled
    # multiple-shooting solve as the descent's)
    spec = spec._replace(data=data, dts=np.asarray(task_lib.jump_interval_dts(data, spec.task)),
                         warm=result.solution, closed_form=result.closed_form)
    timing = {"mode": mode, "best_index": best, "stop": result.stop,
              "converged": result.stop in ("gradient", "step"),
              "projected_gradient": result.projected_gradient,
              "history": [r._asdict() for r in history]}
    if out is not None:
        progress(f"wrote {_plot_timing(Path(out), history, best)}")
    return spec, timing


def _plot_timing(out: Path, history, best) -> Path:
    """``out/timing.png``: the cost at the visited timings and its descent."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    T = [r.horizon for r in history]
    J = [r.cost for r in history]
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.4))
    ax[0].plot(T, J, "o-", ms=3)
    ax[0].plot(T[best], J[best], "r*", ms=10, label=f"best T = {T[best]:.3f} s")
    ax[0].set(xlabel="T [s]", ylabel="optimal cost J*", title="cost at the visited timings")
    ax[0].legend()
    ax[1].plot(range(len(J)), J, "o-", ms=3)
    ax[1].set(xlabel="optimiser step", ylabel="J*", title="descent")
    fig.tight_layout()
    fig.savefig(out / "timing.png", dpi=120)
    plt.close(fig)
    return out / "timing.png"


# -- outputs -------------------------------------------------------------------------

def write_plan(out: Path, result: PlanResult, params: VLWIPParams, *, gif: bool = True,
               fps: float = 30.0, progress: Progress = quiet) -> list[Path]:
    """``plan.npz``, ``summary.json``, ``plan.png`` and (``gif``) ``plan.gif``
    in ``out``; returns the paths."""
    from vlwip_jax import viz  # matplotlib: only when drawing
    from vlwip_jax.sim import Trajectory

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    arrays, summary = result.arrays, result.summary
    np.savez(out / "plan.npz", **arrays)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    progress(f"wrote {out / 'plan.npz'} and {out / 'summary.json'}")
    states, phase = arrays["states"], arrays["phase"]
    support = None  # no support wheels in the plan: the panel is left out
    if "support_forces" in arrays:  # vertical, on the support wheels
        support = np.zeros((phase.shape[0], 2))
        support[:, 1] = arrays["support_forces"]
    # the wheel's height above the ground at each flight interval's end (so
    # that the animation labels the phases), 0 on the ground
    gap = np.where(phase == FLIGHT, np.maximum(states[1:, 1] - float(params.R_w), 0.0), 0.0)
    traj = Trajectory(arrays["t"], states, arrays["controls"], arrays["forces"], support, gap)
    title = f"vlwip plan {result.spec.name} ({summary['status']})"
    viz.plot_trajectory(traj, params, out / "plan.png", title=title, phases=phase)
    progress(f"wrote {out / 'plan.png'}")
    paths = [out / "plan.npz", out / "summary.json", out / "plan.png"]
    if gif:
        start = time.perf_counter()
        viz.animate_trajectory(traj, params, result.spec.terrain, out / "plan.gif", fps=fps,
                               title=title)
        progress(f"wrote {out / 'plan.gif'} ({time.perf_counter() - start:.1f} s)")
        paths.append(out / "plan.gif")
    return paths


def plan_task(name: str, params: VLWIPParams, options: PlanOptions, out: Path, *,
              gif: bool = True, fps: float = 30.0, progress: Progress = quiet) -> PlanResult:
    """``vlwip plan``: build (refusing bad requests and an unwritable ``out``
    before any work), solve, check and write; the outputs are written whether
    or not the solve converged (``result.converged`` says)."""
    spec = build_plan(name, params, options)
    check_writable(out)
    result = solve_plan(spec, params, options, out=out, progress=progress)
    write_plan(out, result, params, gif=gif, fps=fps, progress=progress)
    return result
