"""``vlwip mpc``: one closed-loop episode of a planning task in MuJoCo
(:mod:`vlwip_jax.experiments.episodes`). Exit 0 if the goal was reached, 3 if
not (or if the plan it needs did not converge), 2 on bad input or a task that
is not available."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vlwip_jax.cli import common
from vlwip_jax.control.jump_mpc import JumpMPCSettings
from vlwip_jax.control.mpc import MPCSettings
from vlwip_jax.experiments import episodes
from vlwip_jax.experiments.common import PlanFailed
from vlwip_jax.tasks import CONTROL_PERIOD

DEFAULT_OUT = Path("out/mpc")


def add(subparsers) -> None:
    mpc, jump_mpc, defaults = MPCSettings(), JumpMPCSettings(), episodes.EpisodeOptions()
    p = subparsers.add_parser(
        "mpc",
        help="closed loop in MuJoCo: MPC or the PD baseline on a planning task",
        description="Run one closed-loop episode of a task (drive: T1; jump: T3 in the pit "
        "scene; swingup: not available, its plan is infeasible with the task's limits) with "
        "the MPC (drive: vlwip_jax.control.mpc; jump: vlwip_jax.control.jump_mpc, re-solving "
        "with constant knots and shifting phase limits), the jump plan's LQR tracker "
        "(--controller track, jump only) or the paper's PD tracking the T1 plan (drive "
        "only), in C MuJoCo or MJX, the simulated robot with "
        "the box's inertia. Writes OUT/log.npz, OUT/summary.json, OUT/closed_loop.png and "
        "OUT/closed_loop.gif. Exit 0 if the goal was reached (drive: within 5 cm, upright, "
        "still; jump: pit cleared, upright, within 10 cm), "
        "3 if not, 2 on bad input or a task that is not available yet.",
    )
    p.add_argument("task", choices=list(episodes.EPISODES), help="what to control")
    p.add_argument("--controller", choices=episodes.CONTROLLERS, default=defaults.controller,
                   help="controller: mpc (both tasks), pd (drive), track (jump: the plan's "
                   "time-varying LQR, no re-solve) (default: %(default)s)")
    p.add_argument("--sim", choices=episodes.SIMULATORS, default=defaults.sim,
                   help="simulator: C MuJoCo (Python loop, timed steps) or MJX (one jitted "
                   "scan) (default: %(default)s)")
    p.add_argument("--duration", type=common.positive, default=defaults.duration,
                   help="episode length [s] (default: %(default)g)")
    p.add_argument("--period", type=common.positive, default=None,
                   help="control period [s], a multiple of the 1 ms MuJoCo step (default: "
                   + ", ".join(f"{k} {v:g}" for k, v in CONTROL_PERIOD.items())
                   + "; track as mpc)")
    p.add_argument("--sigma", type=common.non_negative, default=defaults.sigma,
                   help="observation noise standard deviation (default: %(default)g)")
    p.add_argument("--seed", type=int, default=defaults.seed,
                   help="noise seed (default: %(default)s)")
    p.add_argument("--intervals", type=common.positive_int, default=None,
                   help=f"MPC knots N (default: drive {mpc.intervals}, jump "
                   f"{jump_mpc.intervals})")
    p.add_argument("--iterations", type=common.positive_int, default=None,
                   help="MPC iLQR iterations per step (default: drive "
                   f"{mpc.iterations}, jump {jump_mpc.iterations})")
    p.add_argument("--design", choices=episodes.DESIGNS, default=defaults.design,
                   help="drive MPC: energy = T1's minimum energy with the terminal goal (the "
                   "paper's formulation); goal = T4's goal tracking with an LQR terminal cost "
                   "on a receding 1 s horizon (what `vlwip sweep noise` runs) "
                   "(default: %(default)s)")
    p.add_argument("--estimator", choices=episodes.ESTIMATORS, default=defaults.estimator,
                   help="drive MPC state estimate: a Kalman filter fed every 1 ms reading, or "
                   "the fixed-gain observer on one reading per step (default: %(default)s)")
    p.add_argument("--horizon-min", type=common.positive, default=defaults.horizon_min,
                   help="MPC shortest horizon T_min [s] (default: %(default)g)")
    p.add_argument("--inertia", choices=episodes.INERTIAS, default=defaults.inertia,
                   help="simulated body's rotational inertia (default: %(default)s)")
    p.add_argument("--contact-implicit", action="store_true",
                   help="jump --controller track: track the plan made through the contact "
                   "simulator (no mode schedule; phases from its contact forces)")
    p.add_argument("--plan", default=None, metavar="PLAN_NPZ",
                   help="jump --contact-implicit: track this plan.npz of `vlwip plan jump "
                   "--contact-implicit` instead of planning first")
    common.add_params_option(p)
    common.add_output_options(p, DEFAULT_OUT)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``vlwip mpc``; returns the exit status (0 goal reached, 3 not)."""
    params = common.params_from(args)
    options = episodes.EpisodeOptions(
        controller=args.controller, sim=args.sim, duration=args.duration, period=args.period,
        sigma=args.sigma, seed=args.seed, intervals=args.intervals, iterations=args.iterations,
        design=args.design, estimator=args.estimator, horizon_min=args.horizon_min,
        inertia=args.inertia, contact_implicit=args.contact_implicit,
        plan_file=args.plan)
    try:
        result = episodes.episode_task(args.task, params, options, args.out,
                                       gif=not args.no_gif, fps=args.fps,
                                       progress=common.progress)
    except PlanFailed as err:
        print(f"vlwip mpc {args.task}: {err}", file=sys.stderr)
        return common.EXIT_FAILED
    if not result.success:
        print(f"vlwip mpc {args.task}: {result.failure}", file=sys.stderr)
        return common.EXIT_FAILED
    return common.EXIT_OK
