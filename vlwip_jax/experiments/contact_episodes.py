"""``vlwip mpc jump --contact-implicit``: the jump planned through the contact
simulator (no mode schedule), tracked by the plan's time-varying LQR in the
task's C MuJoCo scene (the pit, or a heightfield of a step up)."""

from __future__ import annotations

import time

from vlwip_jax.experiments.common import PlanFailed, Progress, RequestError, quiet
from vlwip_jax.experiments.episodes import (EPISODE_DURATION, EpisodeOptions, EpisodeResult,
                                            episode_title, rate_text, simulate_episode)
from vlwip_jax.model.params import VLWIPParams

__all__ = ["contact_jump_episode", "contact_jump_scene", "track_contact_plan", "terrain_text",
           "STEP_HFIELD_SPACING"]

# m: the heightfield's column spacing of the MuJoCo step scene (the step's
# edge is smoothed over 2 cm; MuJoCo interpolates linearly between columns)
STEP_HFIELD_SPACING = 0.005


def contact_jump_scene(params: VLWIPParams, ctask, inertia: str = "box"):
    """The C MuJoCo scene of a contact-implicit jump task ``ctask``
    (:class:`~vlwip_jax.tasks.contact_jump.ContactJumpTask`) and the ground
    drawn under it: ``(MjModel, terrain)``. The pit is the T3 scene (box
    floors); a step up is a heightfield of the task's profile, its columns
    :data:`STEP_HFIELD_SPACING` apart."""
    from vlwip_jax.sim import mujoco_model

    geometry = mujoco_model.RobotGeometry(body_inertia=inertia)
    if ctask.has_pit:
        ground = ctask.jump_task().terrain()
        return mujoco_model.make_scene(params, "pit", terrain=ground, geometry=geometry), ground
    ground = ctask.terrain()
    model = mujoco_model.make_scene(
        params, "perlin", terrain=ground, geometry=geometry,
        hfield=mujoco_model.HFieldSpec(spacing=STEP_HFIELD_SPACING), elevation=ctask.step_height)
    return model, ground


def contact_jump_episode(params: VLWIPParams, options: EpisodeOptions,
                         progress: Progress = quiet) -> EpisodeResult:
    """The jump planned through the contact simulator (no mode schedule),
    tracked by the plan's time-varying LQR (:mod:`vlwip_jax.control.jump`,
    the phases read off the plan's contact forces, its clock
    :data:`~vlwip_jax.control.jump.CONTACT_PLAN_TRACKING`) in the task's scene
    (:func:`contact_jump_scene`). Success as for T3 (on a step: on its
    top). Raises :class:`PlanFailed` if the annealing walk does not reach
    the simulator's own settings with a feasible plan."""
    from vlwip_jax.experiments import contact_planning
    from vlwip_jax.tasks import contact_walk

    if options.controller != "track":
        raise RequestError("jump --contact-implicit: --controller track only (the MPC re-solves "
                           "the scheduled T3 problem)")
    ctask = contact_planning.contact_task()
    if options.plan_file is not None:  # the plan's own pit and goal
        try:
            ctask = contact_planning.plan_file_task(options.plan_file)
        except (OSError, ValueError) as err:
            raise RequestError(f"--plan {options.plan_file}: {err}") from None
    # the scene and the clock are checked before minutes of planning
    _contact_tracking_setup(params, ctask, options)
    start = time.perf_counter()
    if options.plan_file is not None:
        try:
            plan = contact_planning.load_tracker_plan(options.plan_file, ctask)
        except (OSError, ValueError, KeyError) as err:
            raise RequestError(f"--plan {options.plan_file}: {err}") from None
        plan_cost = None
        progress(f"mpc jump --contact-implicit: tracking the plan in {options.plan_file} "
                 f"({terrain_text(ctask)}, goal x = {ctask.x_goal:g} m)")
    else:
        progress("mpc jump --contact-implicit: planning through the contact simulator "
                 "(annealing walk, minutes) ...")
        result = contact_walk.solve_contact_jump(params, ctask,
                                                 progress=lambda line: progress("  " + line))
        if not (result.reached_final and result.levels[-1].accepted):
            raise PlanFailed("the contact-implicit plan did not reach the simulator's "
                             "settings with a feasible plan")
        plan = contact_planning.tracker_plan(ctask, result, params)
        plan_cost = result.levels[-1].cost
    return track_contact_plan(params, ctask, plan, options, progress=progress,
                              plan_wall_time=time.perf_counter() - start, plan_cost=plan_cost)


def terrain_text(ctask) -> str:
    """``ctask``'s terrain in words, for progress lines: its pit or its step."""
    if ctask.has_pit:
        return f"pit [{ctask.gap_start:g}, {ctask.gap_end:g}] m, {ctask.pit_depth:g} m deep"
    return f"a {ctask.step_height:g} m step up at x = {ctask.step_position:g} m"


def _contact_tracking_setup(params: VLWIPParams, ctask, options: EpisodeOptions):
    """The tracker's settings (``options``' over :data:`CONTACT_PLAN_TRACKING`)
    and the task's scene ``(tracking, model, ground)``; :class:`RequestError`
    if the period is no whole number of the scene's steps."""
    from vlwip_jax.control.jump import CONTACT_PLAN_TRACKING
    from vlwip_jax.sim import closed_loop

    tracking = CONTACT_PLAN_TRACKING._replace(**{
        k: v for k, v in (("period", options.period),
                          ("impact_intervals", options.impact_intervals),
                          ("retime_window", options.retime_window)) if v is not None})
    model, ground = contact_jump_scene(params, ctask, options.inertia)
    try:
        closed_loop.substeps_of(model, tracking.period)
    except ValueError as err:
        raise RequestError(str(err)) from None
    return tracking, model, ground


def track_contact_plan(params: VLWIPParams, ctask, plan, options: EpisodeOptions | None = None,
                       *, progress: Progress = quiet, plan_wall_time: float = 0.0,
                       plan_cost: float | None = None) -> EpisodeResult:
    """Track a contact-implicit plan (a :class:`~vlwip_jax.control.jump.JumpPlan`
    of :func:`~vlwip_jax.experiments.contact_planning.tracker_plan` or
    :func:`~vlwip_jax.experiments.contact_planning.load_tracker_plan`, on its own
    grid) for ``ctask`` (:class:`~vlwip_jax.tasks.contact_jump.ContactJumpTask`:
    its terrain and goal) with the plan's LQR in ``options.sim``; success as for
    T3 (on a step: on its top). ``options.duration`` ``None``: the jump's
    episode length; ``options`` ``None``: C MuJoCo, the defaults."""
    from vlwip_jax.control.jump import jump_controller, jump_metrics, step_jump_metrics
    from vlwip_jax.experiments import contact_planning

    if options is None:
        options = EpisodeOptions(controller="track", contact_implicit=True)
    if options.duration is None:
        options = options._replace(duration=EPISODE_DURATION["jump"])
    tracking, model, ground = _contact_tracking_setup(params, ctask, options)
    period = tracking.period
    # the plan's own horizon (a plan of --optimize-time chose its T)
    task = contact_planning.plan_task_of(ctask, plan.t).jump_task()
    if not ((plan.phase == 1).any() and (plan.phase == 2).any()):
        raise PlanFailed("the contact-implicit plan has no flight to track")
    try:
        controller = jump_controller(params, plan, period=period, task=task,
                                     impact_intervals=tracking.impact_intervals,
                                     retime_window=tracking.retime_window,
                                     landing_rise=0.0 if ctask.has_pit else ctask.step_height)
    except ValueError as err:
        text = str(err)
        for field in ("impact_intervals", "retime_window"):
            text = text.replace(field, "--" + field.replace("_", "-"))
        raise RequestError(text) from None
    progress(f"plan in {plan_wall_time:.1f} s; track at {1 / period:g} Hz in {options.sim}, "
             f"{options.duration:g} s, sigma {options.sigma:g}")
    ep, wall, summary = simulate_episode(options, controller, model, task, params)
    if ctask.has_pit:
        metrics = jump_metrics(ep.states, params, task)
    else:
        metrics = step_jump_metrics(ep.states, params, ctask.step_position, ctask.step_height,
                                    ctask.x_goal)
    summary.update(metrics, task="jump", contact_implicit=True, wall_time_s=wall,
                   plan_wall_time_s=plan_wall_time, plan_cost=plan_cost,
                   plan_file=options.plan_file,
                   impact_intervals=tracking.impact_intervals,
                   retime_window_s=tracking.retime_window,
                   sigma=options.sigma, seed=options.seed, inertia=options.inertia,
                   replanning="none (plan tracking with the contact-implicit plan's LQR gains)",
                   params=params.as_dict())
    # a step's "cleared" is its top reached (step_jump_metrics)
    passed = "cleared" if ctask.has_pit else "on the top"
    progress(f"episode in {wall:.1f} s: {passed} {metrics['cleared']}, x error "
             f"{metrics['x_error']:.3g} m, final theta {metrics['final_theta']:.3g} rad, "
             f"max |theta| {metrics['max_abs_theta']:.3g} rad" + rate_text(summary))
    failure = "" if summary["success"] else (
        f"goal not reached: {passed} {metrics['cleared']}, x error {metrics['x_error']:.3g} m")
    return EpisodeResult("jump", ep, summary, ground, episode_title("jump", options), failure)
