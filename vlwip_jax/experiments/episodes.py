"""``vlwip mpc``: one closed-loop episode of a planning task in C MuJoCo or
MJX, with the simulated robot's own body (box or point inertia).

:data:`EPISODES` holds each task's runner: ``drive`` (T1 on flat ground: the
MPC in its T1 minimum-energy design or T4's goal-tracking design, or the
paper's PD tracking the T1 plan) and ``jump`` (T3 over the pit, from the
converged T3 plan: the re-solving jump MPC or the plan's LQR tracker) and
``swingup`` (T2 on flat ground with the support wheels on the leg's outer
tube, from the converged T2 plan: the re-solving swing-up MPC or the plan's
LQR tracker).
Outputs (:func:`write_episode`): ``log.npz``, ``summary.json``,
``closed_loop.png`` and ``closed_loop.gif``.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Callable, NamedTuple

from vlwip_jax.control.jump_mpc import JumpMPCSettings
from vlwip_jax.control.mpc import MPCSettings
from vlwip_jax.experiments.common import (PlanFailed, Progress, RequestError, check_writable,
                                          quiet)
from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.ocp.realtime import with_rti
from vlwip_jax.tasks import CONTROL_PERIOD, DriveTask, JumpTask, NoiseSweep, SwingUpTask
from vlwip_jax.tasks.swingup import EPISODE as SWINGUP_EPISODE, SETTLE_START

__all__ = ["EpisodeOptions", "EpisodeResult", "EPISODES", "CONTROLLERS", "SIMULATORS",
           "EPISODE_DURATION", "swingup_start",
           "DESIGNS", "ESTIMATORS", "INERTIAS", "run_episode", "write_episode",
           "episode_task", "gate_readings", "simulate_episode", "episode_title", "rate_text"]

CONTROLLERS = ("mpc", "pd", "track")
# episode lengths [s] when none is asked for (T2 must reach T + 1 s and hold)
EPISODE_DURATION = {"drive": NoiseSweep().episode, "jump": NoiseSweep().episode,
                    "swingup": SWINGUP_EPISODE}
SIMULATORS = ("mujoco", "mjx")
DESIGNS = ("energy", "goal")
ESTIMATORS = ("kalman", "observer")
INERTIAS = ("box", "point")


class EpisodeOptions(NamedTuple):
    """How to run an episode (``None``: the task's or controller's default).

    Attributes:
      controller: ``"mpc"``, ``"pd"`` (drive) or ``"track"`` (jump, swingup).
      sim: ``"mujoco"`` (C MuJoCo, a Python loop with timed steps) or
        ``"mjx"`` (one jitted scan).
      duration: episode length [s] (``None``: :data:`EPISODE_DURATION`).
      period: control period [s], a multiple of the MuJoCo step
        (default: :data:`~vlwip_jax.tasks.CONTROL_PERIOD` of the controller).
      sigma: observation noise standard deviation [state units].
      seed: noise seed.
      intervals, iterations: MPC knots and iLQR iterations per step.
      design: drive MPC: ``"energy"`` (T1's minimum energy with the terminal
        goal) or ``"goal"`` (T4's goal tracking, LQR terminal cost, receding
        1 s horizon).
      estimator: drive MPC: ``"kalman"`` (fed every reading) or
        ``"observer"`` (fixed gain, one reading per step).
      horizon_min: drive MPC shortest horizon ``T_min`` [s].
      inertia: the simulated body's rotational inertia, ``"box"`` or ``"point"``.
      gate: the controller behind the reading gate
        (:func:`vlwip_jax.control.gating.gated`, its noise allowance from
        ``sigma``); ``False``: the raw readings.
      faults: :class:`~vlwip_jax.sim.closed_loop.ReadingFault` s injected
        into the readings (C MuJoCo and MJX).
      contact_implicit: jump: track the plan made through the contact
        simulator (:mod:`vlwip_jax.tasks.contact_jump`) instead of T3's.
      plan_file: jump --contact-implicit: the ``plan.npz`` of ``vlwip plan
        jump --contact-implicit`` to track (``None``: plan here, minutes).
      impact_intervals: jump --contact-implicit: flight intervals before the
        plan's touchdown that a late, still airborne wheel does not enter
        (:func:`vlwip_jax.control.jump.jump_controller`; ``None``:
        :data:`~vlwip_jax.control.jump.CONTACT_PLAN_TRACKING`'s, as are the
        period and ``retime_window``).
      retime_window: jump --contact-implicit: how long before the plan's
        take-off [s] the plan's clock follows the wheel's position.
    """

    controller: str = "mpc"
    sim: str = "mujoco"
    duration: float | None = None
    period: float | None = None
    sigma: float = 0.0
    seed: int = 0
    intervals: int | None = None
    iterations: int | None = None
    design: str = "energy"
    estimator: str = "kalman"
    horizon_min: float = MPCSettings().horizon_min
    inertia: str = "box"
    gate: bool = True
    faults: tuple = ()
    contact_implicit: bool = False
    plan_file: str | None = None
    impact_intervals: int | None = None
    retime_window: float | None = None


class EpisodeResult(NamedTuple):
    """One episode and its summary.

    Attributes:
      task: the task's name in :data:`EPISODES`.
      episode: the :class:`~vlwip_jax.sim.closed_loop.Episode`.
      summary: what ``summary.json`` holds (``success`` among it).
      terrain: the ground drawn under the robot (``None``: flat).
      title: the figures' title.
      failure: why the goal was not reached, one line (``""`` on success).
      support: the GIF's support wheels on the leg's outer tube ``(p_x, p_z,
        radius)`` [m] (``None``: at the body, not drawn as such).
    """

    task: str
    episode: object
    summary: dict
    terrain: object
    title: str
    failure: str
    support: tuple | None = None

    @property
    def success(self) -> bool:
        return bool(self.summary["success"])


def simulate_episode(options: EpisodeOptions, controller, model, task, params,
                     start_state=None):
    """The episode from ``start_state`` (default the task's start), the
    controller behind the reading gate: ``(episode, wall time [s], summary)``.
    A task without ``x_goal`` (T2: x is free) is scored at its final ``x``."""
    from vlwip_jax.model.state import S
    from vlwip_jax.sim import closed_loop

    if start_state is None:
        start_state = task.start_state(params)
    faults = {"faults": options.faults} if options.faults else {}
    run = {"mujoco": closed_loop.run_mujoco, "mjx": closed_loop.run_mjx}[options.sim]
    start = time.perf_counter()
    ep = run(gate_readings(controller, params, options), model, start_state,
             options.duration, sigma=options.sigma, seed=options.seed, **faults)
    wall = time.perf_counter() - start
    x_goal = getattr(task, "x_goal", None)
    summary = closed_loop.summarize(ep, float(ep.states[-1, S.x]) if x_goal is None else x_goal,
                                    options.controller)
    summary.update(gate=options.gate, faults=[
        {"t": float(f.t), "component": closed_loop.STATE_NAMES[f.component],
         "value": float(f.value), "duration": float(f.duration)} for f in options.faults])
    return ep, wall, summary


def gate_readings(controller, params: VLWIPParams, options: EpisodeOptions):
    """``controller`` behind the reading gate (``options.gate``), its noise
    allowance the episode's ``sigma``; as is otherwise."""
    if not options.gate:
        return controller
    from vlwip_jax.control.gating import GateSettings, gated, reading_gate

    return gated(controller, reading_gate(params, GateSettings(noise_std=options.sigma)))


def _mpc_settings(settings, model, period: float, options: EpisodeOptions):
    """``settings`` (a dataclass with ``intervals``, ``rti`` and
    ``validate``) with the episode's ``--intervals``/``--iterations``, checked
    together with ``period`` against ``model``'s timestep; a bad value is a
    :class:`RequestError` naming it."""
    from vlwip_jax.sim import closed_loop

    try:
        closed_loop.substeps_of(model, period)
        if options.intervals is not None:
            settings = dataclasses.replace(settings, intervals=options.intervals)
        if options.iterations is not None:
            settings = with_rti(settings, iterations=options.iterations)
        return settings.validate()
    except ValueError as err:
        raise RequestError(str(err)) from None


def _iterations(settings) -> str:
    """What a step of the jump or swing-up MPC iterates, for the summary."""
    rti = settings.rti
    if rti.tolerance is None:
        return f"{rti.iterations} iLQR iteration(s)"
    return (f"iLQR iterations to a violation of {rti.tolerance:g} (budget "
            f"{rti.iterations}; else the last converged plan's policy, a fallback)")


def episode_title(name: str, options: EpisodeOptions) -> str:
    """The figure title of an episode: the command that reproduces it."""
    return f"vlwip mpc {name} --controller {options.controller} --sim {options.sim}"


def rate_text(summary: dict) -> str:
    """The controller's step rate for a progress line (none on MJX)."""
    if summary["rate_hz_mean"] is None:
        return ""
    return (f", rate {summary['rate_hz_mean']:.0f} +- {summary['rate_hz_std']:.0f} Hz "
            f"(p05 {summary['rate_hz_p05']:.0f})")


# -- drive (T1) ----------------------------------------------------------------------

def _drive_mpc(params, task, options: EpisodeOptions, period: float):
    from vlwip_jax.control.mpc import NOISE_SETTINGS, mpc_controller, sweep_controller

    base = MPCSettings() if options.design == "energy" else NOISE_SETTINGS
    overrides = dict(horizon_min=options.horizon_min)
    if options.intervals is not None:
        overrides["intervals"] = options.intervals
    if options.estimator == "observer":
        overrides["kalman"] = None
    settings = dataclasses.replace(base, **overrides)
    if options.iterations is not None:
        settings = with_rti(settings, iterations=options.iterations)
    if options.design == "energy":
        return mpc_controller("drive", params, period=period, settings=settings,
                              drive_task=task)
    return sweep_controller("noise", params, period=period, settings=settings)


def _drive_pd(params, task, options: EpisodeOptions, period: float):
    from vlwip_jax.control import pd_tracking_controller
    from vlwip_jax.control.mpc import drive_plan

    try:
        t, X, U = drive_plan(params, task)
    except RuntimeError as err:
        raise PlanFailed(str(err)) from None
    return pd_tracking_controller(params, t, X, U, period=period)


_DRIVE_CONTROLLERS = {"mpc": _drive_mpc, "pd": _drive_pd}


def _drive(params: VLWIPParams, options: EpisodeOptions, progress: Progress) -> EpisodeResult:
    """T1 on flat ground; success: within 5 cm of the goal, upright and still."""
    from vlwip_jax.sim import closed_loop, mujoco_model

    if options.controller not in _DRIVE_CONTROLLERS:
        raise RequestError("--controller track is the jump's and the swing-up's plan tracker: "
                           "jump and swingup only")
    task = DriveTask()
    period = CONTROL_PERIOD[options.controller] if options.period is None else options.period
    model = mujoco_model.make_scene(
        params, "flat", geometry=mujoco_model.RobotGeometry(body_inertia=options.inertia))
    try:
        closed_loop.substeps_of(model, period)
        controller = _DRIVE_CONTROLLERS[options.controller](params, task, options, period)
    except ValueError as err:
        raise RequestError(str(err)) from None
    progress(f"mpc drive: {options.controller} at {1 / period:g} Hz in {options.sim}, "
             f"{options.duration:g} s, sigma {options.sigma:g}")
    ep, wall, summary = simulate_episode(options, controller, model, task, params)
    summary.update(task="drive", wall_time_s=wall, sigma=options.sigma, seed=options.seed,
                   inertia=options.inertia, params=params.as_dict())
    if options.controller == "mpc":
        summary.update(design=options.design, estimator=options.estimator)
    progress(f"episode in {wall:.1f} s: goal error {summary['goal_error']:.4g}, "
             f"fallbacks {summary['fallbacks']}, rejected readings "
             f"{summary['rejected_readings']}{rate_text(summary)}")
    failure = "" if summary["success"] else (
        f"goal not reached: goal error {summary['goal_error']:.3g}")
    return EpisodeResult("drive", ep, summary, None, episode_title("drive", options), failure)


# -- jump (T3) -----------------------------------------------------------------------

def _jump(params: VLWIPParams, options: EpisodeOptions, progress: Progress) -> EpisodeResult:
    """T3 in the pit scene (no floor between the gap's edges,
    ``JumpTask.pit_depth`` deep), from the converged T3 plan:

    * ``mpc``: :mod:`vlwip_jax.control.jump_mpc`, a real-time re-solve at
      every step with a constant number of knots and phase limits that shift
      with time and with the detected contacts;
    * ``track``: :mod:`vlwip_jax.control.jump`, the plan's time-varying LQR,
      phases switched on the simulated touchdown, LQR balancing at ``x_goal``.

    Success: the pit cleared, upright, within 10 cm of the goal
    (:func:`~vlwip_jax.control.jump.jump_metrics`). Raises :class:`PlanFailed`
    if the T3 plan does not converge."""
    from vlwip_jax.control.jump import jump_controller, jump_metrics, jump_plan
    from vlwip_jax.control.jump_mpc import jump_mpc_controller
    from vlwip_jax.sim import mujoco_model

    if options.controller == "pd":
        raise RequestError("jump: --controller mpc (re-solving) or track (the plan's LQR); "
                           "the paper's PD baseline is defined for the drive (T4) only")
    if options.contact_implicit:
        from vlwip_jax.experiments.contact_episodes import contact_jump_episode

        return contact_jump_episode(params, options, progress)
    task = JumpTask()
    pit = task.terrain()
    # the tracker runs at the MPC's rate
    period = CONTROL_PERIOD["mpc"] if options.period is None else options.period
    model = mujoco_model.make_scene(
        params, "pit", terrain=pit,
        geometry=mujoco_model.RobotGeometry(body_inertia=options.inertia))
    settings = JumpMPCSettings()
    settings = _mpc_settings(settings, model, period, options)
    progress("mpc jump: solving the T3 plan (one multiple-shooting solve, ~15 s) ...")
    start = time.perf_counter()
    try:
        plan = jump_plan(params, task)
    except RuntimeError as err:
        raise PlanFailed(str(err)) from None
    plan_wall = time.perf_counter() - start
    if options.controller == "mpc":
        controller = jump_mpc_controller(params, plan, period=period, task=task,
                                         settings=settings)
        replanning = (f"real-time re-solve every step: {settings.intervals} knots, "
                      f"{_iterations(settings)}, shifting phase limits")
    else:
        controller = jump_controller(params, plan, period=period, task=task)
        replanning = "none (plan tracking with the plan's LQR gains)"
    progress(f"plan in {plan_wall:.1f} s; {options.controller} at {1 / period:g} Hz in "
             f"{options.sim}, {options.duration:g} s, sigma {options.sigma:g}")
    ep, wall, summary = simulate_episode(options, controller, model, task, params)
    metrics = jump_metrics(ep.states, params, task)
    summary.update(metrics, task="jump", wall_time_s=wall, plan_wall_time_s=plan_wall,
                   sigma=options.sigma, seed=options.seed, inertia=options.inertia,
                   replanning=replanning, params=params.as_dict())
    progress(f"episode in {wall:.1f} s: cleared {metrics['cleared']}, x error "
             f"{metrics['x_error']:.3g} m, final theta {metrics['final_theta']:.3g} rad, "
             f"max |theta| {metrics['max_abs_theta']:.3g} rad, fallbacks {summary['fallbacks']}"
             f", rejected readings {summary['rejected_readings']}" + rate_text(summary))
    failure = "" if summary["success"] else (
        f"goal not reached: cleared {metrics['cleared']}, x error {metrics['x_error']:.3g} m")
    return EpisodeResult("jump", ep, summary, pit, episode_title("jump", options), failure)


# -- swing-up (T2) -------------------------------------------------------------------

def swingup_start(model, params: VLWIPParams, task: SwingUpTask):
    """T2's start in MuJoCo (10,): the robot put down at rest on its support
    wheels (``task.start_state`` at rest, the leg's force holding the body,
    ``m_b g cos(theta0)``), left ``tasks.swingup.SETTLE_START`` to settle into its
    contacts, then the whole robot given its forward speed and the wheel its
    rolling spin."""
    import math

    from vlwip_jax.model.state import S
    from vlwip_jax.sim import closed_loop

    rest = task.start_state(params)
    rest[[S.xd, S.phid]] = 0.0
    hold = [0.0, float(params.m_b) * float(params.g) * math.cos(task.theta0)]
    s = closed_loop.settled_state(model, rest, hold, SETTLE_START)
    s[S.xd], s[S.phid] = task.speed, task.speed / float(params.R_w)
    s[[S.zd, S.ld, S.thetad]] = 0.0
    return s


def _swingup(params: VLWIPParams, options: EpisodeOptions, progress: Progress) -> EpisodeResult:
    """T2 on flat ground, the MuJoCo robot with support wheels on its leg's
    outer tube that hold it at ``theta0`` (``RobotGeometry.support_pitch``),
    from the converged T2 plan (lift-off optimised in its window):

    * ``mpc``: :func:`vlwip_jax.control.swingup.swingup_mpc_controller`, a
      real-time re-solve at every step, constant knots, the lying and free
      phases shifting with time and with the detected lift-off;
    * ``track``: :func:`vlwip_jax.control.swingup.swingup_controller`, the
      plan's time-varying LQR, then LQR balancing.

    Success (:func:`~vlwip_jax.control.swingup.swingup_metrics`): lifted off,
    never back on the support, never below ``theta0``, upright and still
    from ``T + 1 s`` to the end. Raises :class:`PlanFailed` if the plan does
    not converge."""
    from vlwip_jax.control import swingup as su
    from vlwip_jax.sim import mujoco_model

    if options.controller == "pd":
        raise RequestError("swingup: --controller mpc (re-solving) or track (the plan's LQR); "
                           "the paper's PD baseline is defined for the drive (T4) only")
    task = SwingUpTask()
    period = CONTROL_PERIOD["mpc"] if options.period is None else options.period
    geometry = mujoco_model.RobotGeometry(body_inertia=options.inertia,
                                          support_pitch=task.theta0)
    model = mujoco_model.make_scene(params, "flat", geometry=geometry)
    settings = su.SwingUpMPCSettings()
    settings = _mpc_settings(settings, model, period, options)
    progress("mpc swingup: solving the T2 plan (lift-off optimised; minutes on one core) ...")
    start = time.perf_counter()
    try:
        plan = su.swingup_plan(params, task, progress=progress)
    except RuntimeError as err:
        raise PlanFailed(str(err)) from None
    plan_wall = time.perf_counter() - start
    if options.controller == "mpc":
        controller = su.swingup_mpc_controller(params, plan, period=period, task=task,
                                               settings=settings)
        replanning = (f"real-time re-solve every step: {settings.intervals} knots, "
                      f"{_iterations(settings)}, shifting phases")
    else:
        controller = su.swingup_controller(params, plan, period=period, task=task)
        replanning = "none (plan tracking with the plan's LQR gains)"
    progress(f"plan in {plan_wall:.1f} s (lift-off {plan.liftoff_time:.3f} s, J "
             f"{plan.cost:.4f}); {options.controller} at {1 / period:g} Hz in {options.sim}, "
             f"{options.duration:g} s, sigma {options.sigma:g}")
    # x is free in T2: the goal error is that of [theta, xd, ld, thetad]
    ep, wall, summary = simulate_episode(options, controller, model, task, params,
                                  start_state=swingup_start(model, params, task))
    metrics = su.swingup_metrics(ep.t, ep.states, params, task, ep.support_force,
                                 plan.liftoff_time, settings.liftoff_pitch)
    summary.update(metrics, task="swingup", x_goal=None, wall_time_s=wall,
                   plan_wall_time_s=plan_wall, plan_cost=plan.cost, sigma=options.sigma,
                   seed=options.seed, inertia=options.inertia, replanning=replanning,
                   params=params.as_dict())
    progress(f"episode in {wall:.1f} s: lift-off {metrics['liftoff_time_s']} s (plan "
             f"{plan.liftoff_time:.3f} s), final theta {metrics['final_theta']:.3g} rad, xd "
             f"{metrics['final_xd']:.3g} m/s, fell back {metrics['fell_back']}, fallbacks "
             f"{summary['fallbacks']}, unconverged {summary['unconverged']}" + rate_text(summary))
    failure = "" if summary["success"] else (
        f"goal not reached: lifted off {metrics['lifted_off']}, fell back "
        f"{metrics['fell_back']}, theta - theta0 >= {metrics['min_theta_minus_theta0']:.3g}, "
        f"settled {metrics['settled']} (final theta {metrics['final_theta']:.3g} rad, xd "
        f"{metrics['final_xd']:.3g} m/s)")
    r_s = geometry.support_radius
    support = (*mujoco_model.tube_support_position(params, r_s, task.theta0), r_s)
    return EpisodeResult("swingup", ep, summary, None, episode_title("swingup", options), failure,
                         support)


EpisodeRunner = Callable[[VLWIPParams, EpisodeOptions, Progress], EpisodeResult]
EPISODES: dict[str, EpisodeRunner] = {"drive": _drive, "swingup": _swingup, "jump": _jump}


def run_episode(name: str, params: VLWIPParams, options: EpisodeOptions = EpisodeOptions(), *,
                progress: Progress = quiet) -> EpisodeResult:
    """One episode of task ``name``; raises :class:`RequestError` for a
    request that cannot run and :class:`PlanFailed` if the plan it needs
    does not converge."""
    if name not in EPISODES:
        raise RequestError(f"unknown task {name!r}; choose from {', '.join(EPISODES)}")
    for field, allowed in (("controller", CONTROLLERS), ("sim", SIMULATORS),
                           ("design", DESIGNS), ("estimator", ESTIMATORS),
                           ("inertia", INERTIAS)):
        if getattr(options, field) not in allowed:
            raise RequestError(f"--{field} {getattr(options, field)!r}: choose from "
                               f"{', '.join(allowed)}")
    if options.duration is None:
        options = options._replace(duration=EPISODE_DURATION[name])
    if options.contact_implicit and name != "jump":
        raise RequestError(f"--contact-implicit applies to the jump task only, not {name}")
    if options.plan_file is not None and not options.contact_implicit:
        raise RequestError("--plan needs jump --contact-implicit")
    for field in ("impact_intervals", "retime_window"):
        if getattr(options, field) is not None and not options.contact_implicit:
            raise RequestError(f"--{field.replace('_', '-')} needs jump --contact-implicit")
    return EPISODES[name](params, options, progress)


def write_episode(out: Path, result: EpisodeResult, params: VLWIPParams, *, gif: bool = True,
                  fps: float = 30.0, progress: Progress = quiet) -> list[Path]:
    """``log.npz``, ``summary.json``, ``closed_loop.png`` and (``gif``)
    ``closed_loop.gif`` in ``out``; returns the paths."""
    from vlwip_jax.sim import closed_loop

    paths = closed_loop.write_outputs(out, result.episode, params, result.summary, gif=gif,
                                      fps=fps, title=result.title, terrain=result.terrain,
                                      support=result.support)
    for path in paths:
        progress(f"wrote {path}")
    return paths


def episode_task(name: str, params: VLWIPParams, options: EpisodeOptions, out: Path, *,
                 gif: bool = True, fps: float = 30.0,
                 progress: Progress = quiet) -> EpisodeResult:
    """``vlwip mpc``: refuse an unwritable ``out`` before any work, run the
    episode and write its outputs (whether or not it reached the goal)."""
    check_writable(out)
    result = run_episode(name, params, options, progress=progress)
    write_episode(out, result, params, gif=gif, fps=fps, progress=progress)
    return result
