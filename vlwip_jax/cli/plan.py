"""``vlwip plan``: trajectory optimisation of a planning task
(:mod:`vlwip_jax.experiments.planning`). Exit 0 if the solve converged;
otherwise everything is still written, one line names the status and the
max violation, and the exit status is 3."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vlwip_jax.cli import common
from vlwip_jax.experiments import planning
from vlwip_jax.tasks import DriveTask, JumpTask, SwingUpTask
from vlwip_jax.tasks.contact_jump import LANDING_MARGIN, LANDING_RISE

DEFAULT_OUT = Path("out/plan")


def add(subparsers) -> None:
    drive, swing, jump = DriveTask(), SwingUpTask(), JumpTask()
    n_jump = jump.intervals_pre + jump.intervals_flight + jump.intervals_post
    p = subparsers.add_parser(
        "plan",
        help="trajectory optimisation of a planning task (drive, swingup, jump)",
        description="Plan a task with the augmented-Lagrangian iLQR (vlwip_jax.ocp); write\n"
        "plan.npz, summary.json, plan.png and plan.gif to --out. Exit 0 if the solve\n"
        "converged, 3 if not (the outputs are written all the same).",
        epilog="tasks:\n" + "\n".join(f"  {k:9s}{t.help}" for k, t in planning.PLANNERS.items()),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("task", choices=list(planning.PLANNERS), help="what to plan")
    p.add_argument("--horizon", type=common.positive, default=None,
                   help=f"horizon T [s] (default: drive {drive.horizon:g}, swingup "
                   f"{swing.horizon:g}, jump {jump.horizon:g})")
    p.add_argument("--intervals", type=common.positive_int, default=None,
                   help=f"intervals N (default: drive {drive.intervals}, swingup "
                   f"{swing.intervals}, jump {n_jump}, split {jump.intervals_pre}:"
                   f"{jump.intervals_flight}:{jump.intervals_post} pre:flight:post)")
    p.add_argument("--x-goal", type=common.finite, default=None,
                   help=f"goal wheel position [m] (default: drive {drive.x_goal:g}, jump "
                   f"{jump.x_goal:g}; swingup leaves x free)")
    p.add_argument("--gap-start", type=common.finite, default=None,
                   help=f"jump: wheel-centre x of the gap's near edge [m] "
                   f"(default: {jump.gap_start:g})")
    p.add_argument("--gap-end", type=common.finite, default=None,
                   help=f"jump: wheel-centre x of the gap's far edge [m] "
                   f"(default: {jump.gap_end:g})")
    p.add_argument("--optimize-time", nargs="?", const="total", default=None,
                   choices=planning.TIMING_MODES,
                   help="jump: optimise the timing by gradient first (envelope-theorem "
                   "dJ*/dT, secant steps, warm multiple-shooting re-solves, until its projected "
                   "gradient vanishes): 'total' (the default when given) the total T "
                   f"with the fixed split within [{jump.horizon_bounds[0]:g}, "
                   f"{jump.horizon_bounds[1]:g}] s, 'phases' each phase's duration; with "
                   "--contact-implicit 'total' only: the walk, then descent on T at its last "
                   "level, T snapped to whole 1 ms steps per interval and re-solved. "
                   "Most of a first run is compilation; the vlwip command keeps it in JAX's "
                   "persistent cache (~/.cache/vlwip_jax/jax; VLWIP_COMPILATION_CACHE=DIR or "
                   "off) for the next runs")
    p.add_argument("--solver", choices=planning.JUMP_SOLVERS, default=None,
                   help="jump: 'shooting' (the default: one multiple-shooting solve from the "
                   "start state at every knot; the walk if it does not converge) or "
                   "'continuation' (the walk of AL-iLQR solves from an easy hop alone)")
    p.add_argument("--timing-steps", type=common.positive_int,
                   default=planning.PlanOptions().timing_steps,
                   help="jump --optimize-time, swingup lift-off: optimiser steps "
                   "(default %(default)s)")
    p.add_argument("--theta0", type=common.finite, default=None,
                   help=f"swingup: pitch lying on the support [rad] (default {swing.theta0:.4f}; "
                   "-pi/2 is refused with the reason)")
    p.add_argument("--liftoff-window", type=common.positive, default=None,
                   help=f"swingup: end of the lift-off window [s] (default "
                   f"{swing.liftoff_window[1]:g}; >= --horizon opens it to the whole horizon)")
    p.add_argument("--liftoff-time", type=common.non_negative, default=None,
                   help="swingup: fix the lift-off at this time [s] instead of optimising it")
    p.add_argument("--contact-implicit", action="store_true",
                   help="jump: plan through the contact simulator (wheel, support wheels, end "
                   "stops on the terrain) with no mode schedule, no gap rows, no impact model; "
                   "the phases are read off the plan's contact forces, and the plan is "
                   "re-simulated open loop in the JAX simulator as its check")
    p.add_argument("--step-height", type=common.positive, default=None,
                   help="jump --contact-implicit: a step up of this rise [m] at x = 1 m "
                   "instead of the pit")
    p.add_argument("--landing-margin", type=common.non_negative, default=None,
                   help="jump --contact-implicit: plan on the pit widened by this [m] past "
                   "its far edge, so the plan lands on flat ground with room (judged on the "
                   f"real pit; default {LANDING_MARGIN:g})")
    p.add_argument("--landing-rise", type=common.non_negative, default=None,
                   help="jump --contact-implicit: plan with the ground past the pit's far edge "
                   f"raised by this [m] (judged on the real pit; default {LANDING_RISE:g})")
    p.add_argument("--gentle-first", action="store_true",
                   help="jump --contact-implicit: the walk's first solve with the later "
                   "solves' gentler penalty growth (measured: makes --step-height 0.2 work)")
    p.add_argument("--contact-sweeps", type=common.positive_int, default=None,
                   help="jump --contact-implicit: Gauss-Seidel sweeps of the contact model in "
                   "the planner and its check (default 1; 4 stops a body dropped onto the "
                   "leg's end stop from bouncing off it)")
    common.add_params_option(p)
    common.add_output_options(p, DEFAULT_OUT)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``vlwip plan``; returns the exit status (0 converged, 3 not)."""
    params = common.params_from(args)
    options = planning.PlanOptions(
        horizon=args.horizon, intervals=args.intervals, x_goal=args.x_goal,
        gap_start=args.gap_start, gap_end=args.gap_end, optimize_time=args.optimize_time,
        timing_steps=args.timing_steps, theta0=args.theta0, liftoff_window=args.liftoff_window,
        liftoff_time=args.liftoff_time, contact_implicit=args.contact_implicit,
        step_height=args.step_height, landing_margin=args.landing_margin,
        landing_rise=args.landing_rise, gentle_first=args.gentle_first,
        contact_sweeps=args.contact_sweeps, solver=args.solver)
    result = planning.plan_task(args.task, params, options, args.out, gif=not args.no_gif,
                                fps=args.fps, progress=common.progress)
    if not result.converged:
        summary = result.summary
        print(f"vlwip plan {args.task}: not converged: status {summary['status']}, "
              f"max violation {summary['max_violation']:.3g}", file=sys.stderr)
        return common.EXIT_FAILED
    if result.summary.get("resim_success") is False:
        summary = result.summary
        print(f"vlwip plan {args.task}: the plan re-simulated open loop misses the goal: "
              f"cleared {summary['resim_cleared']}, x error "
              f"{summary['resim_final_x_error_m']:.3g} m, theta "
              f"{summary['resim_final_theta_rad']:.3g} rad", file=sys.stderr)
        return common.EXIT_FAILED
    return common.EXIT_OK
