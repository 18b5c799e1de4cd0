"""``vlwip mpc``: one closed-loop episode of a planning task in MuJoCo
(:mod:`vlwip_jax.experiments.episodes`). Exit 0 if the goal was reached, 3 if
not (or if the plan it needs did not converge), 2 on bad input or a task that
is not available."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from vlwip_jax.cli import common
from vlwip_jax.control.jump import CONTACT_PLAN_TRACKING
from vlwip_jax.control.jump_mpc import JumpMPCSettings
from vlwip_jax.control.mpc import MPCSettings
from vlwip_jax.experiments import episodes
from vlwip_jax.experiments.common import PlanFailed
from vlwip_jax.model.state import STATE_NAMES
from vlwip_jax.sim.closed_loop import ReadingFault
from vlwip_jax.tasks import CONTROL_PERIOD

DEFAULT_OUT = Path("out/mpc")
FAULT_FORMAT = "T:COMPONENT=VALUE[:DURATION]"


def reading_fault(text: str) -> ReadingFault:
    """``T:COMPONENT=VALUE[:DURATION]``, e.g. ``1.5:x=1e6`` (the one reading
    at 1.5 s) or ``2:theta=nan:0.05`` (every reading for 50 ms): an argparse
    ``type``."""
    when, _, rest = text.partition(":")
    what, _, duration = rest.partition(":")
    name, sep, value = what.partition("=")
    try:
        t, v, d = float(when), float(value), float(duration or 0.0)
    except ValueError:
        t = v = d = None
    if not sep or name not in STATE_NAMES or t is None:
        raise argparse.ArgumentTypeError(
            f"expected {FAULT_FORMAT} with COMPONENT one of {', '.join(STATE_NAMES)} and "
            f"numbers for T, VALUE (nan, inf allowed) and DURATION; got {text!r}")
    if not (np.isfinite(t) and t >= 0 and np.isfinite(d) and d >= 0):
        raise argparse.ArgumentTypeError(f"T and DURATION must be finite seconds >= 0; "
                                         f"got {text!r}")
    return ReadingFault(t=t, component=STATE_NAMES.index(name), value=v, duration=d)


def add(subparsers) -> None:
    mpc, jump_mpc, defaults = MPCSettings(), JumpMPCSettings(), episodes.EpisodeOptions()
    p = subparsers.add_parser(
        "mpc",
        help="closed loop in MuJoCo: MPC or the PD baseline on a planning task",
        description="Run one closed-loop episode of a task (drive: T1; jump: T3 in the pit "
        "scene; swingup: T2 on flat ground, lying on support wheels on the leg's outer tube) "
        "with the MPC (drive: vlwip_jax.control.mpc; jump: vlwip_jax.control.jump_mpc; "
        "swingup: vlwip_jax.control.swingup; the last two re-solving with constant knots and "
        "shifting phase limits), the plan's LQR tracker (--controller track, jump and "
        "swingup) or the paper's PD tracking the T1 plan (drive only), in C MuJoCo or MJX, "
        "the simulated robot with the box's inertia. Writes OUT/log.npz, OUT/summary.json, "
        "OUT/closed_loop.png and OUT/closed_loop.gif. Exit 0 if the goal was reached (drive: "
        "within 5 cm, upright, still; jump: pit cleared, upright, within 10 cm; swingup: "
        "lifted off, never back on the support, upright and still from T + 1 s on), "
        "3 if not, 2 on bad input or a task that is not available yet.",
    )
    p.add_argument("task", choices=list(episodes.EPISODES), help="what to control")
    p.add_argument("--controller", choices=episodes.CONTROLLERS, default=defaults.controller,
                   help="controller: mpc (every task), pd (drive), track (jump, swingup: the "
                   "plan's time-varying LQR, no re-solve) (default: %(default)s)")
    p.add_argument("--sim", choices=episodes.SIMULATORS, default=defaults.sim,
                   help="simulator: C MuJoCo (Python loop, timed steps) or MJX (one jitted "
                   "scan) (default: %(default)s)")
    p.add_argument("--duration", type=common.positive, default=None,
                   help="episode length [s] (default: "
                   + ", ".join(f"{k} {v:g}" for k, v in episodes.EPISODE_DURATION.items()) + ")")
    p.add_argument("--period", type=common.positive, default=None,
                   help="control period [s], a multiple of the 1 ms MuJoCo step (default: "
                   + ", ".join(f"{k} {v:g}" for k, v in CONTROL_PERIOD.items())
                   + f"; track as mpc; jump --contact-implicit {CONTACT_PLAN_TRACKING.period:g})")
    p.add_argument("--sigma", type=common.non_negative, default=defaults.sigma,
                   help="observation noise standard deviation (default: %(default)g)")
    p.add_argument("--seed", type=int, default=defaults.seed,
                   help="noise seed (default: %(default)s)")
    p.add_argument("--intervals", type=common.positive_int, default=None,
                   help=f"MPC knots N (default: drive {mpc.intervals}, jump "
                   f"{jump_mpc.intervals})")
    p.add_argument("--iterations", type=common.positive_int, default=None,
                   help="MPC iLQR iterations per step (default: drive "
                   f"{mpc.rti.iterations}, jump {jump_mpc.rti.iterations})")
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
    p.add_argument("--corrupt-reading", metavar=FAULT_FORMAT, type=reading_fault,
                   action="append", default=[],
                   help="overwrite component COMPONENT of the sensor readings with VALUE "
                   "(any number, nan, inf) from T [s] for DURATION [s] (default 0: the one "
                   "reading at T); repeatable. E.g. 1.5:x=1e6, 2:theta=nan:0.05")
    p.add_argument("--no-gate", action="store_true",
                   help="give the controller the raw readings (default: behind the reading "
                   "gate, which replaces implausible components by the model's prediction)")
    p.add_argument("--contact-implicit", action="store_true",
                   help="jump --controller track: track the plan made through the contact "
                   "simulator (no mode schedule; phases from its contact forces)")
    p.add_argument("--plan", default=None, metavar="PLAN_NPZ",
                   help="jump --contact-implicit: track this plan.npz of `vlwip plan jump "
                   "--contact-implicit` instead of planning first")
    p.add_argument("--impact-intervals", type=int, default=None, metavar="N",
                   help="jump --contact-implicit: a wheel still airborne at the plan's "
                   "touchdown is tracked with the gains of the flight interval N before the "
                   "last (whose gains carry the impact) (default: "
                   f"{CONTACT_PLAN_TRACKING.impact_intervals})")
    p.add_argument("--retime-window", type=common.non_negative, default=None, metavar="S",
                   help="jump --contact-implicit: for the last S seconds of the run-up the "
                   "plan's clock follows the wheel's position, so that the push comes where "
                   "the plan pushes; 0: the clock (default: "
                   f"{CONTACT_PLAN_TRACKING.retime_window:g})")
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
        inertia=args.inertia, gate=not args.no_gate, faults=tuple(args.corrupt_reading),
        contact_implicit=args.contact_implicit, plan_file=args.plan,
        impact_intervals=args.impact_intervals, retime_window=args.retime_window)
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
