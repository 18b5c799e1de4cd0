"""``vlwip plan``: build a planning task's problem from its dataclass and a
few overrides, solve it, check the plan independently, and write it.

Each planning task (``drive`` T1, ``swingup`` T2, ``jump`` T3) is a
:class:`Planner` in :data:`PLANNERS`: how to build its :class:`PlanSpec`,
how to solve it (``jump``: one multiple-shooting solve from the naive guess) and how to
read the ground force off the solution. The solve runs twice: the first call
compiles and solves, the second (warm) one times the solve alone. The request
and result types are in :mod:`~vlwip_jax.experiments.plan_spec`, the timing
and lift-off optimisation in :mod:`~vlwip_jax.experiments.plan_timing`, the
``--contact-implicit`` planner in :mod:`~vlwip_jax.experiments.contact_planning`.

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

import jax
import numpy as np

from vlwip_jax import ocp
from vlwip_jax import tasks as task_lib
from vlwip_jax.experiments import plan_timing
from vlwip_jax.experiments.common import Progress, RequestError, check_writable, quiet
from vlwip_jax.experiments.contact_planning import CONTACT_JUMP
from vlwip_jax.experiments.plan_spec import (FLIGHT, JUMP_SOLVERS, TIMING_MODES, PlanOptions,
                                             Planner, PlanResult, PlanSpec, check_reach,
                                             or_default)
from vlwip_jax.model import terrain as terrain_lib
from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.model.state import STATE_NAMES, S, lift_ground_state
from vlwip_jax.tasks import DriveTask, JumpTask, SwingUpTask
from vlwip_jax.tasks.checks import PlanCheck, check_plan, check_swingup_plan
from vlwip_jax.tasks.contact_jump import ContactJumpTask

__all__ = ["PlanOptions", "PlanSpec", "Planner", "PlanResult", "PLANNERS", "TIMING_MODES",
           "JUMP_SOLVERS",
           "build_plan", "solve_plan", "write_plan", "plan_task"]


# -- building ----------------------------------------------------------------------

def _uniform(task) -> tuple[np.ndarray, np.ndarray]:
    """Interval lengths and phase labels of a one-phase task."""
    return (np.full(task.intervals, task.horizon / task.intervals),
            np.zeros(task.intervals, np.int64))


def _drive_spec(params: VLWIPParams, o: PlanOptions) -> PlanSpec:
    task = DriveTask()
    task = dataclasses.replace(task, x_goal=or_default(o.x_goal, task.x_goal),
                               horizon=or_default(o.horizon, task.horizon),
                               intervals=or_default(o.intervals, task.intervals))
    check_reach(task.x_goal, task.horizon, params)
    y0, U0 = task_lib.drive_initial_guess(params, task)
    dts, phase = _uniform(task)
    # the closed-form ground model: the KKT model to rounding, a third of its solve
    # and compile time (the MPC plans on it too)
    return PlanSpec("drive", task_lib.fast_drive_problem(task.intervals), y0, U0,
                    task_lib.drive_data(params, task), dts, phase, task.x_goal, None, np.inf,
                    terrain_lib.flat(), True, task)


def _swingup_spec(params: VLWIPParams, o: PlanOptions) -> PlanSpec:
    if o.x_goal is not None:
        raise RequestError(f"--x-goal {o.x_goal:g}: the swingup task leaves x free")
    task = SwingUpTask()
    horizon, N = or_default(o.horizon, task.horizon), or_default(o.intervals, task.intervals)
    n_lying = max(1, round(N * task.intervals_lying / task.intervals))
    if N - n_lying < 1:
        raise RequestError(f"--intervals {N} is too few for the lying and the free phase")
    window = (0.0, or_default(o.liftoff_window, task.liftoff_window[1]))
    if window[1] >= horizon:  # the whole horizon: the body may coast on the support
        window = (0.0, horizon * (1.0 - 1.0 / N))
    task = dataclasses.replace(task, horizon=horizon, intervals=N, intervals_lying=n_lying,
                               theta0=or_default(o.theta0, task.theta0), liftoff_window=window,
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
    gap_start, gap_end = or_default(o.gap_start, task.gap_start), or_default(o.gap_end, task.gap_end)
    x_goal, horizon = or_default(o.x_goal, task.x_goal), or_default(o.horizon, task.horizon)
    if gap_end <= gap_start:
        raise RequestError(f"--gap-end {gap_end:g} must exceed --gap-start {gap_start:g}")
    if gap_start <= 0:
        raise RequestError(f"--gap-start {gap_start:g} must lie ahead of the start x = 0")
    if x_goal < gap_end:
        raise RequestError(f"--x-goal {x_goal:g} lies before the gap's far edge "
                           f"--gap-end {gap_end:g}")
    check_reach(x_goal, horizon, params)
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
                    solver=or_default(o.solver, JUMP_SOLVERS[0]))


# -- solving and forces --------------------------------------------------------------

def _solve_direct(spec: PlanSpec):
    sol = ocp.solve(spec.problem, spec.x0, spec.U0, spec.data, options=ocp.SolverOptions())
    return jax.block_until_ready(sol), {}


def _solve_jump(spec: PlanSpec):
    """``spec.solver == "shooting"`` (the default): one multiple-shooting solve
    from the naive knots on the closed-form model, the walk only if it did
    not converge (:func:`vlwip_jax.tasks.solve_jump_default`);
    ``"continuation"``: the walk of :func:`vlwip_jax.tasks.solve_jump` from
    the naive guess. With ``spec.warm`` (the timing optimisation's best plan)
    first one multiple-shooting solve warm from it, whatever the solver."""
    if spec.warm is not None:
        sol = jax.block_until_ready(task_lib.solve_jump_shooting(
            spec.data, spec.task, warm=spec.warm, closed_form=spec.closed_form))
        if bool(sol.converged):
            return sol, {"solver": "shooting, warm from the timing's best plan", "solves": 1,
                         "failures": 0}
    if spec.solver == "shooting" or spec.warm is not None:
        res = task_lib.solve_jump_default(spec.data, spec.task)
        walk = {"solver": res.method, "solves": res.solves, "failures": res.failures}
        if res.method != "shooting":
            walk["solver"] = "shooting did not converge; continuation"
        return res.solution, walk
    res = jax.block_until_ready(task_lib.solve_jump(spec.data, spec.task))
    return res.solution, {"solver": "continuation", "solves": int(res.solves),
                          "failures": int(res.failures)}


def _solve_swingup(spec: PlanSpec):
    """One multiple-shooting solve from the naive knots, the continuation in
    the free phase's duration from the guess policy's rollout only if it did
    not converge (:func:`vlwip_jax.tasks.solve_swingup`); with ``spec.warm``
    (the lift-off optimisation's best plan) first one solve warm from it."""
    if spec.warm is not None:
        res = jax.block_until_ready(task_lib.solve_swingup(spec.data, spec.task, spec.warm))
        if bool(res.solution.converged):
            return res.solution, {"solver": "warm from the lift-off timing's best plan",
                                  "solves": 1, "failures": 0}
    res = jax.block_until_ready(task_lib.solve_swingup(spec.data, spec.task))  # "auto"
    solves = int(res.solves)  # 1: the one solve converged; more: it fell back to the walk
    return res.solution, {"solver": "shooting" if solves == 1 else
                          "shooting did not converge; continuation",
                          "solves": solves, "failures": int(res.failures)}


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


def _kkt_forces(force_fn):
    """The ground force of the reduced model's KKT system at each interval's start."""
    def forces(spec: PlanSpec, Y, V, check: PlanCheck) -> np.ndarray:
        p = spec.data.params
        return np.asarray(jax.vmap(lambda y, v: force_fn(p, y, v))(Y[:-1], V))
    return forces


def _checked_forces(spec: PlanSpec, Y, V, check: PlanCheck) -> np.ndarray:
    """The independent check's force: at the post-impact interval start, 0 in flight."""
    return np.asarray(check.lam)


PLANNERS: dict[str, Planner] = {
    "drive": Planner("T1: drive to --x-goal upright and stop (reduced ground state)",
                     _drive_spec, _solve_direct, _kkt_forces(task_lib.ground_force)),
    "swingup": Planner("T2: from driving on four wheels (lying on the support) to balancing "
                       "on two", _swingup_spec, _solve_swingup,
                       lambda spec, Y, V, check: np.asarray(check.lam), _check_swingup,
                       plan_timing.optimize_liftoff),
    "jump": Planner("T3: jump over the gap [--gap-start, --gap-end] to --x-goal (three phases)",
                    _jump_spec, _solve_jump, _checked_forces),
}
TIMED_TASKS = ("jump",)  # the tasks --optimize-time applies to


def _planner_of(spec: PlanSpec) -> Planner:
    return CONTACT_JUMP if isinstance(spec.task, ContactJumpTask) else PLANNERS[spec.name]


def build_plan(name: str, params: VLWIPParams, options: PlanOptions = PlanOptions()) -> PlanSpec:
    """The :class:`PlanSpec` of task ``name`` with ``options``; raises
    :class:`RequestError` for an unknown task, an option that does not apply
    to it, or numbers that cannot be feasible."""
    if name not in PLANNERS:
        raise RequestError(f"unknown task {name!r}; choose from {', '.join(PLANNERS)}")
    if options.step_height is not None and not options.contact_implicit:
        raise RequestError("--step-height needs --contact-implicit (the scheduled jump "
                           "knows the pit only)")
    if options.gentle_first and not options.contact_implicit:
        raise RequestError("--gentle-first needs --contact-implicit")
    if options.contact_sweeps is not None and not options.contact_implicit:
        raise RequestError("--contact-sweeps needs --contact-implicit")
    for flag, value in (("--landing-margin", options.landing_margin),
                        ("--landing-rise", options.landing_rise)):
        if value is not None and not options.contact_implicit:
            raise RequestError(f"{flag} needs --contact-implicit (a planning margin of the "
                               "contact-implicit jump)")
        if value is not None and options.step_height is not None:
            raise RequestError(f"{flag} shapes the pit: give it without --step-height")
    if options.solver is not None and options.solver not in JUMP_SOLVERS:
        raise RequestError(f"--solver {options.solver!r}: choose from {', '.join(JUMP_SOLVERS)}")
    if options.solver is not None and (name != "jump" or options.contact_implicit):
        raise RequestError(f"--solver {options.solver} applies to the scheduled jump only")
    if options.contact_implicit:
        if name != "jump":
            raise RequestError(f"--contact-implicit applies to the jump task only, not {name}")
        if options.optimize_time is not None and options.optimize_time != "total":
            raise RequestError(f"--optimize-time {options.optimize_time} is not available with "
                               "--contact-implicit: it has no phases (no mode schedule) to "
                               "time; --optimize-time [total] chooses its horizon T")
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
        spec, timing = (planner.optimize_time or plan_timing.optimize_timing)(
            spec, params, options, out, progress)
    elif planner.optimize is not None:
        spec, timing = planner.optimize(spec, params, options, out, progress)
    N = spec.problem.horizon  # the timing may have changed the grid (--contact-implicit)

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
