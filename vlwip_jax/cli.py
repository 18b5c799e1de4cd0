"""Command-line interface: ``vlwip <command> [options]``.

Commands:

* ``simulate`` -- closed-loop simulation of a scenario under the paper's PD
  balance controller, written as ``trajectory.npz``, ``summary.json``,
  ``trajectory.png`` and ``animation.gif``.
* ``plan`` -- trajectory optimisation of a planning task (``drive`` T1,
  ``swingup`` T2, ``jump`` T3; :mod:`vlwip_jax.ocp.tasks`, solved by
  :func:`vlwip_jax.ocp.solve`), written as ``plan.npz`` (``t`` (N+1,),
  ``states`` (N+1, 10) full ``[q, qd]``, ``controls`` (N, 2) ``[tau, f]``,
  ``forces`` (N, 2) ground force ``[lambda_x, lambda_z]`` per interval (zero
  in flight), ``phase`` (N,) 0 ground/pre-takeoff, 1 flight, 2
  post-touchdown, and for ``swingup`` ``support_force`` (N,)),
  ``summary.json`` (status, cost, violation, iterations, warm solve and
  compile times, the independent :func:`vlwip_jax.ocp.checks.check_plan`
  defects), ``plan.png`` and ``plan.gif``. The solve runs twice: the first
  call compiles and solves, the second (warm) call times the solve alone.
  Exit 0 if the solve converged; otherwise everything is still written, a
  one-line message names the status and max violation, and the exit status
  is 3. Defaults come from :class:`~vlwip_jax.tasks.DriveTask`,
  :class:`~vlwip_jax.tasks.SwingUpTask` and :class:`~vlwip_jax.tasks.JumpTask`;
  a request that cannot be feasible (``--gap-end <= --gap-start``, a goal
  behind the gap or farther than ``mu g T^2 / 4`` -- rest to rest at the
  friction-limited acceleration ``mu g`` -- from the start) is bad input.

Each command is a pair of functions, ``_add_<name>(subparsers)`` that declares
its options and ``cmd_<name>(args) -> int`` that runs it, listed in
:data:`COMMANDS`; a new command (``plan``, ``mpc``, ``sweep``) is a new pair.
Every default number comes from :mod:`vlwip_jax.tasks`,
:mod:`vlwip_jax.params` or :class:`vlwip_jax.sim.SimConfig`, except the few
demo constants named below. Computation runs in float64. Bad input ends with a
one-line message on stderr and exit status 2; a plan that did not converge
ends with exit status 3.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import sys
import time
from pathlib import Path
from typing import Callable, NamedTuple, Sequence

import jax
import numpy as np

from vlwip_jax import __version__
from vlwip_jax import terrain as terrain_lib
from vlwip_jax.control import pd_control, speed_reference
from vlwip_jax.params import ParameterError, VLWIPParams
from vlwip_jax.sim import SimConfig, rollout_policy
from vlwip_jax.tasks import DriveTask, JumpTask, PDGains, SwingUpTask, TerrainSweep
from vlwip_jax.terrain import TerrainError

__all__ = ["main", "build_parser", "SCENARIOS", "Scenario", "COMMANDS"]

# Demo constants (the scenarios beyond tasks.md's T1-T5):
PIT_DURATION = 3.0  # s: drive 1 m at TerrainSweep.target_speed, fall in, settle
TILT_ANGLE = 0.3  # rad: initial pitch of the "tilted" release
TILT_DURATION = 3.0  # s: the PD recovers within about 1 s, then re-centres x
DROP_HEIGHT = 0.3  # m: wheel clearance above the ground at release
DROP_DURATION = 2.0  # s: fall (0.25 s), impact, settle
DEFAULT_PERLIN_HEIGHT = TerrainSweep().heights[1]  # m: the first non-flat T5 height
DEFAULT_SEED = 0  # Perlin terrain seed
DEFAULT_OUT = Path("out/simulate")
DEFAULT_PLAN_OUT = Path("out/plan")
EXIT_NOT_CONVERGED = 3  # vlwip plan: the solve did not converge

STATE_NAMES = ("x", "z", "phi", "l", "theta", "xd", "zd", "phid", "ld", "thetad")


class UsageError(ValueError):
    """Bad command-line input; reported as ``vlwip <cmd>: error: ...``, exit 2."""


# -- argument types --------------------------------------------------------------

def _number(kind: str, test: Callable[[float], bool]) -> Callable[[str], float]:
    """An argparse ``type`` for a float that must be ``kind`` (``test`` holds)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not (np.isfinite(value) and test(value)):
            raise argparse.ArgumentTypeError(f"must be {kind}, got {text}")
        return value
    parse.__name__ = f"{kind} number"
    return parse


positive = _number("positive", lambda v: v > 0)
non_negative = _number("non-negative", lambda v: v >= 0)
finite = _number("finite", lambda v: True)
gif_rate = _number("in (0, 50] (GIF frame delays)", lambda v: 0 < v <= 50)


def _param_override(text: str) -> tuple[str, float]:
    """``NAME=VALUE`` for a :class:`VLWIPParams` field."""
    fields = [f.name for f in dataclasses.fields(VLWIPParams)]
    name, sep, value = text.partition("=")
    if not sep or name not in fields:
        raise argparse.ArgumentTypeError(
            f"expected NAME=VALUE with NAME one of {', '.join(fields)}; got {text!r}"
        )
    return name, finite(value)


def _add_params_option(parser: argparse.ArgumentParser) -> None:
    defaults = VLWIPParams().as_dict()
    parser.add_argument(
        "--param", metavar="NAME=VALUE", type=_param_override, action="append", default=[],
        help="override a robot parameter (repeatable), e.g. --param mu=0.5; defaults: "
        + ", ".join(f"{k}={v:g}" for k, v in defaults.items()),
    )


def _params_from(args: argparse.Namespace) -> VLWIPParams:
    return VLWIPParams().replace(**dict(args.param))


# -- scenarios -------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Scenario:
    """A closed-loop demo: where the robot starts, on what, for how long.

    Attributes:
      help: one line for ``--help``.
      duration: default episode length [s].
      speed: default PD speed target [m/s].
      terrain: ``(args) -> terrain`` (uses ``--seed``, ``--height``).
      start: ``(params) -> state0`` (10,).
    """

    help: str
    duration: float
    speed: float
    terrain: Callable[[argparse.Namespace], object]
    start: Callable[[VLWIPParams], np.ndarray]


def _upright(params: VLWIPParams, theta: float = 0.0, clearance: float = 0.0) -> np.ndarray:
    """At rest, upright at ``l_nominal`` with pitch ``theta`` [rad], the wheel
    ``clearance`` [m] above flat ground (the T1/T3 start when both are 0)."""
    s = JumpTask().start_state(params)
    s[1] += clearance
    s[4] = theta
    return s


def _pit_terrain(args):
    task = JumpTask()
    return terrain_lib.pit(task.gap_start, task.gap_end, task.pit_depth)


def _flat_terrain(args):
    return terrain_lib.flat()


def _perlin_terrain(args):
    sweep = TerrainSweep()
    return terrain_lib.perlin(
        jax.random.PRNGKey(args.seed), args.height, wavelength=sweep.wavelength,
        octaves=sweep.octaves, persistence=sweep.persistence, flat_until=sweep.flat_until,
    )


SCENARIOS: dict[str, Scenario] = {
    "pit": Scenario(
        "drive at the T5 speed into the T3 pit (JumpTask gap and depth) without jumping",
        PIT_DURATION, TerrainSweep().target_speed, _pit_terrain, _upright),
    "tilted": Scenario(
        f"released at rest at theta = {TILT_ANGLE} rad on flat ground, PD recovers",
        TILT_DURATION, 0.0, _flat_terrain, functools.partial(_upright, theta=TILT_ANGLE)),
    "perlin": Scenario(
        "drive at the T5 speed over seeded T5 Perlin terrain of height --height",
        TerrainSweep().episode, TerrainSweep().target_speed, _perlin_terrain, _upright),
    "drop": Scenario(
        f"dropped upright from {DROP_HEIGHT} m above flat ground, PD balances",
        DROP_DURATION, 0.0, _flat_terrain, functools.partial(_upright, clearance=DROP_HEIGHT)),
}


def pd_policy(state, t, *, params: VLWIPParams, gains: PDGains, speed: float):
    """The paper's PD law tracking :func:`~vlwip_jax.control.speed_reference`
    at ``speed`` [m/s]: ``state`` (10,), ``t`` [s] -> ``u = [tau, f]`` (2,)."""
    desired, feedforward = speed_reference(params, t, speed)
    return pd_control(gains, desired, feedforward, state)


# -- simulate --------------------------------------------------------------------

def _add_simulate(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="closed-loop simulation of a scenario under the PD controller",
        description="Simulate a scenario with the JAX contact simulator and the paper's PD\n"
        "balance controller; write trajectory.npz, summary.json, trajectory.png and\n"
        "animation.gif to --out.",
        epilog="scenarios:\n" + "\n".join(f"  {k:8s}{s.help}" for k, s in SCENARIOS.items()),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--scenario", choices=sorted(SCENARIOS), default="pit",
                   help="what to simulate (default: %(default)s)")
    p.add_argument("--duration", type=positive, default=None,
                   help="episode length [s] (default: per scenario: "
                   + ", ".join(f"{k} {s.duration:g}" for k, s in SCENARIOS.items()) + ")")
    p.add_argument("--dt", type=positive, default=SimConfig().dt,
                   help="physics and control step [s] (default: %(default)g)")
    p.add_argument("--speed", type=finite, default=None,
                   help="PD speed target [m/s] (default: per scenario: "
                   + ", ".join(f"{k} {s.speed:g}" for k, s in SCENARIOS.items()) + ")")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED,
                   help="Perlin terrain seed (default: %(default)s)")
    p.add_argument("--height", type=non_negative, default=DEFAULT_PERLIN_HEIGHT,
                   help="Perlin terrain height H [m] (default: %(default)g)")
    _add_params_option(p)
    _add_output_options(p)
    p.set_defaults(func=cmd_simulate)


def _add_output_options(parser: argparse.ArgumentParser, default_out: Path = DEFAULT_OUT
                         ) -> None:
    parser.add_argument("--out", type=Path, default=default_out,
                        help="output folder (default: %(default)s)")
    parser.add_argument("--no-gif", action="store_true", help="skip the animation")
    parser.add_argument("--fps", type=gif_rate, default=30.0,
                        help="animation frame rate, at most 50 (default: %(default)g)")


def _progress(message: str) -> None:
    print(f"[vlwip] {message}", flush=True)


def cmd_simulate(args: argparse.Namespace) -> int:
    """Run ``vlwip simulate``; returns the exit status."""
    scenario = SCENARIOS[args.scenario]
    params = _params_from(args)
    duration = scenario.duration if args.duration is None else args.duration
    speed = scenario.speed if args.speed is None else args.speed
    intervals = int(round(duration / args.dt))
    if intervals < 1:
        raise UsageError(f"--duration {duration:g} s is shorter than one step --dt {args.dt:g} s")
    terrain = scenario.terrain(args)
    state0 = scenario.start(params)
    config = SimConfig(dt=args.dt)
    policy = functools.partial(pd_policy, params=params, gains=PDGains(), speed=speed)

    _progress(f"simulate {args.scenario}: {duration:g} s in {intervals} steps of "
              f"{args.dt * 1e3:g} ms, PD speed target {speed:g} m/s")
    start = time.perf_counter()
    traj = rollout_policy(params, terrain, state0, policy, intervals, config)
    traj = jax.tree_util.tree_map(np.asarray, jax.block_until_ready(traj))
    wall = time.perf_counter() - start
    _progress(f"simulated in {wall:.2f} s wall time (JIT compilation included)")
    if not np.all(np.isfinite(traj.states)):
        print("vlwip simulate: warning: the simulation diverged (non-finite states)",
              file=sys.stderr)

    summary = _summary(args, traj, params, terrain, config, speed, wall)
    _write_outputs(args, traj, params, terrain, summary)
    return 0


def _summary(args, traj, params, terrain, config, speed, wall) -> dict:
    """What ``summary.json`` holds (plain Python types)."""
    from vlwip_jax.viz import PHASE_NAMES, contact_phases  # matplotlib: only when drawing
    phases = contact_phases(traj.wheel_gap)
    return {
        "scenario": args.scenario,
        "seed": args.seed,
        "duration_s": float(traj.t[-1]),
        "intervals": int(traj.controls.shape[0]),
        "dt_s": config.dt,
        "speed_target_m_s": speed,
        "terrain": {"type": type(terrain).__name__,
                    **{k: np.asarray(v).tolist() for k, v in terrain._asdict().items()
                       if np.ndim(v) == 0}},
        "final_state": dict(zip(STATE_NAMES, traj.states[-1].tolist())),
        "max_penetration_m": float(np.max(np.maximum(-traj.wheel_gap, 0.0))),
        "max_wheel_force_n": float(np.max(np.linalg.norm(traj.wheel_force, axis=1))),
        "time_in_phase_s": {
            PHASE_NAMES[p]: float(np.sum(phases == p) * config.control_period)
            for p in range(len(PHASE_NAMES))
        },
        "sim_wall_time_s": wall,
        "params": params.as_dict(),
    }


def _write_outputs(args, traj, params, terrain, summary) -> None:
    """The four output files; progress on stdout."""
    from vlwip_jax import viz  # matplotlib: only when drawing

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    np.savez(out / "trajectory.npz", **traj._asdict())
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    _progress(f"wrote {out / 'trajectory.npz'} and {out / 'summary.json'}")
    title = f"vlwip simulate --scenario {args.scenario}"
    phases = viz.contact_phases(traj.wheel_gap)
    viz.plot_trajectory(traj, params, out / "trajectory.png", title=title, phases=phases)
    _progress(f"wrote {out / 'trajectory.png'}")
    if not args.no_gif:
        start = time.perf_counter()
        viz.animate_trajectory(traj, params, terrain, out / "animation.gif", fps=args.fps,
                               title=title)
        _progress(f"wrote {out / 'animation.gif'} ({time.perf_counter() - start:.1f} s)")


# -- plan ------------------------------------------------------------------------

PLAN_TASKS: dict[str, str] = {
    "drive": "T1: drive to --x-goal upright and stop (reduced ground state)",
    "swingup": "T2: swing up from lying behind the wheel while driving (support force)",
    "jump": "T3: jump over the gap [--gap-start, --gap-end] to --x-goal (three phases)",
}


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def _add_plan(subparsers) -> None:
    drive, swing, jump = DriveTask(), SwingUpTask(), JumpTask()
    n_jump = jump.intervals_pre + jump.intervals_flight + jump.intervals_post
    p = subparsers.add_parser(
        "plan",
        help="trajectory optimisation of a planning task (drive, swingup, jump)",
        description="Plan a task with the augmented-Lagrangian iLQR (vlwip_jax.ocp); write\n"
        "plan.npz, summary.json, plan.png and plan.gif to --out. Exit 0 if the solve\n"
        "converged, 3 if not (the outputs are written all the same).",
        epilog="tasks:\n" + "\n".join(f"  {k:9s}{h}" for k, h in PLAN_TASKS.items()),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("task", choices=list(PLAN_TASKS), help="what to plan")
    p.add_argument("--horizon", type=positive, default=None,
                   help=f"horizon T [s] (default: drive {drive.horizon:g}, swingup "
                   f"{swing.horizon:g}, jump {jump.horizon:g})")
    p.add_argument("--intervals", type=_positive_int, default=None,
                   help=f"intervals N (default: drive {drive.intervals}, swingup "
                   f"{swing.intervals}, jump {n_jump}, split {jump.intervals_pre}:"
                   f"{jump.intervals_flight}:{jump.intervals_post} pre:flight:post)")
    p.add_argument("--x-goal", type=finite, default=None,
                   help=f"goal wheel position [m] (default: drive {drive.x_goal:g}, jump "
                   f"{jump.x_goal:g}; swingup leaves x free)")
    p.add_argument("--gap-start", type=finite, default=None,
                   help=f"jump: wheel-centre x of the gap's near edge [m] "
                   f"(default: {jump.gap_start:g})")
    p.add_argument("--gap-end", type=finite, default=None,
                   help=f"jump: wheel-centre x of the gap's far edge [m] "
                   f"(default: {jump.gap_end:g})")
    p.add_argument("--optimize-time", nargs="?", const="total", default=None,
                   choices=("total", "phases"),
                   help="jump: optimise the timing by gradient first (optax, envelope-theorem "
                   "dJ*/dT): 'total' (the default when given) the total T with the fixed "
                   f"split within [{jump.horizon_bounds[0]:g}, {jump.horizon_bounds[1]:g}] s, "
                   "'phases' each phase's duration")
    p.add_argument("--timing-steps", type=_positive_int, default=25,
                   help="jump --optimize-time: optimiser steps (default 25)")
    _add_params_option(p)
    _add_output_options(p, DEFAULT_PLAN_OUT)
    p.set_defaults(func=cmd_plan)


def _split_intervals(total: int, task: JumpTask) -> tuple[int, int, int]:
    """``total`` jump intervals in the proportions of ``task``'s counts."""
    counts = np.array([task.intervals_pre, task.intervals_flight, task.intervals_post], float)
    n_pre, n_flight = (max(1, int(round(total * c / counts.sum()))) for c in counts[:2])
    n_post = total - n_pre - n_flight
    if n_post < 1:
        raise UsageError(f"--intervals {total} is too few for the three jump phases "
                         "(at least 3)")
    return n_pre, n_flight, n_post


def _check_reach(x_goal: float, horizon: float, params: VLWIPParams) -> None:
    """Rest to rest at the friction-limited acceleration ``mu g`` reaches
    ``mu g T^2 / 4`` at most; a goal beyond that cannot be feasible."""
    reach = float(params.mu) * float(params.g) * horizon**2 / 4.0
    if abs(x_goal) > reach:
        raise UsageError(f"--x-goal {x_goal:g} m is out of reach in --horizon {horizon:g} s: "
                         f"rest to rest at mu g covers at most {reach:.3g} m")


class _Plan(NamedTuple):
    """One planning task ready to solve, plus what the outputs need."""

    problem: object
    x0: object
    U0: object
    data: object
    X0: object  # state guess for the infeasible start, or None
    dts: np.ndarray  # (N,)
    phase: np.ndarray  # (N,) int
    x_goal: float | None
    gap: tuple[float, float] | None
    z_max: float
    terrain: object
    reduced: bool  # states are the reduced ground state (lift them)
    task: object = None  # the task dataclass (jump: interval counts, bounds)


def _build_plan(args: argparse.Namespace, params: VLWIPParams) -> _Plan:
    from vlwip_jax.ocp import tasks as ocp_tasks

    name = args.task
    if name != "jump" and (args.gap_start is not None or args.gap_end is not None):
        raise UsageError(f"--gap-start/--gap-end apply to the jump task only, not {name}")
    if name == "drive":
        task = DriveTask()
        task = dataclasses.replace(
            task, x_goal=task.x_goal if args.x_goal is None else args.x_goal,
            horizon=task.horizon if args.horizon is None else args.horizon,
            intervals=task.intervals if args.intervals is None else args.intervals)
        _check_reach(task.x_goal, task.horizon, params)
        y0, U0 = ocp_tasks.drive_initial_guess(params, task)
        return _Plan(ocp_tasks.drive_problem(task.intervals), y0, U0,
                     ocp_tasks.drive_data(params, task), None,
                     np.full(task.intervals, task.horizon / task.intervals),
                     np.zeros(task.intervals, np.int64), task.x_goal, None, np.inf,
                     terrain_lib.flat(), True)
    if name == "swingup":
        if args.x_goal is not None:
            raise UsageError(f"--x-goal {args.x_goal:g}: the swingup task leaves x free")
        task = SwingUpTask()
        task = dataclasses.replace(
            task, horizon=task.horizon if args.horizon is None else args.horizon,
            intervals=task.intervals if args.intervals is None else args.intervals)
        lift = ocp_tasks.swingup_liftoff_acceleration(params, task)
        if lift <= 0.0:
            raise UsageError(
                f"swingup is infeasible with these parameters: lying on its support "
                f"(theta = {task.theta0:.4g} rad, at rest in pitch) only the motor torque "
                f"lifts the body, and tau_max = {float(params.tau_max):g} N m is below "
                f"gravity's m_b g l_min = {float(params.m_b * params.g * params.l_min):.3g} N m "
                f"(best pitch acceleration {lift:.3g} rad/s^2); raise tau_max (e.g. "
                f"--param tau_max=15) or lower m_b / l_min")
        y0, U0 = ocp_tasks.swingup_initial_guess(params, task)
        return _Plan(ocp_tasks.swingup_problem(task.intervals), y0, U0,
                     ocp_tasks.swingup_data(params, task), None,
                     np.full(task.intervals, task.horizon / task.intervals),
                     np.zeros(task.intervals, np.int64), None, None, np.inf,
                     terrain_lib.flat(), True)
    task = JumpTask()
    gap_start = task.gap_start if args.gap_start is None else args.gap_start
    gap_end = task.gap_end if args.gap_end is None else args.gap_end
    x_goal = task.x_goal if args.x_goal is None else args.x_goal
    horizon = task.horizon if args.horizon is None else args.horizon
    if gap_end <= gap_start:
        raise UsageError(f"--gap-end {gap_end:g} must exceed --gap-start {gap_start:g}")
    if gap_start <= 0:
        raise UsageError(f"--gap-start {gap_start:g} must lie ahead of the start x = 0")
    if x_goal < gap_end:
        raise UsageError(f"--x-goal {x_goal:g} lies before the gap's far edge "
                         f"--gap-end {gap_end:g}")
    _check_reach(x_goal, horizon, params)
    if args.intervals is not None:
        n_pre, n_fl, n_post = _split_intervals(args.intervals, task)
        task = dataclasses.replace(task, intervals_pre=n_pre, intervals_flight=n_fl,
                                   intervals_post=n_post)
    task = dataclasses.replace(task, gap_start=gap_start, gap_end=gap_end, x_goal=x_goal,
                               horizon=horizon)
    data = ocp_tasks.jump_data(params, task)
    s0, U0 = ocp_tasks.jump_initial_guess(params, task, data)  # the naive guess
    counts = (task.intervals_pre, task.intervals_flight, task.intervals_post)
    return _Plan(ocp_tasks.jump_problem(counts), s0, U0, data, None,
                 np.asarray(ocp_tasks.jump_interval_dts(data, task)),
                 ocp_tasks.jump_phase_labels(task).astype(np.int64), x_goal,
                 (gap_start, gap_end), task.z_max,
                 terrain_lib.pit(gap_start, gap_end, task.pit_depth), False, task)


def _plan_forces(name: str, params: VLWIPParams, plan: _Plan, Y, V, check) -> np.ndarray:
    """Ground force ``[lambda_x, lambda_z]`` (N, 2) per interval (zero in flight)."""
    from vlwip_jax.ocp import tasks as ocp_tasks

    if name == "drive":
        p = plan.data.params
        return np.asarray(jax.vmap(lambda y, u: ocp_tasks.ground_force(p, y, u))(Y[:-1], V))
    if name == "swingup":  # the KKT force with the support force acting on the body
        p = plan.data.params
        return np.asarray(jax.vmap(lambda y, v: ocp_tasks.swingup_ground_force(p, y, v))(Y[:-1], V))
    return np.asarray(check.lam)  # at the post-impact interval start, 0 in flight


def cmd_plan(args: argparse.Namespace) -> int:
    """Run ``vlwip plan``; returns the exit status (0 converged, 3 not)."""
    from vlwip_jax import ocp
    from vlwip_jax.ocp import tasks as ocp_tasks
    from vlwip_jax.ocp.checks import check_plan

    params = _params_from(args)
    plan = _build_plan(args, params)
    N = plan.problem.horizon
    horizon = float(np.sum(plan.dts))
    goal = "x free" if plan.x_goal is None else f"goal x = {plan.x_goal:g} m"
    gap = "" if plan.gap is None else f", gap [{plan.gap[0]:g}, {plan.gap[1]:g}] m"
    _progress(f"plan {args.task}: {N} intervals over {horizon:g} s, {goal}{gap}")

    options = ocp.SolverOptions()
    if args.optimize_time is not None and args.task != "jump":
        raise UsageError(f"--optimize-time applies to the jump task only, not {args.task}")
    timing = None
    if args.optimize_time is not None:
        plan, timing = _optimize_jump_timing(args, params, plan)
        horizon = float(np.sum(plan.dts))
    walk = {}

    def run():
        if args.task == "jump":  # continuation from the naive guess (ocp.tasks.solve_jump)
            res = jax.block_until_ready(ocp_tasks.solve_jump(plan.data, plan.task))
            walk.update(solves=int(res.solves), failures=int(res.failures))
            return res.solution
        return jax.block_until_ready(ocp.solve(plan.problem, plan.x0, plan.U0, plan.data,
                                               options=options))

    start = time.perf_counter()
    run()
    first = time.perf_counter() - start
    _progress(f"first solve (compilation included) in {first:.2f} s")
    start = time.perf_counter()
    sol = run()
    warm = time.perf_counter() - start
    status = ocp.Status(int(sol.status)).name
    converged = bool(sol.converged)
    _progress(f"warm solve in {warm:.2f} s: {status}, cost {float(sol.cost):.6g}, "
              f"max violation {float(sol.max_violation):.3g}, "
              f"{int(sol.outer_iterations)} outer / {int(sol.inner_iterations)} inner iterations")

    Y, V = sol.states, sol.controls
    states = np.asarray(ocp_tasks.lift_ground_state(plan.data.params, Y) if plan.reduced else Y)
    controls = np.asarray(V)[:, :2]
    extra = {"support_force": np.asarray(V)[:, 2]} if V.shape[1] > 2 else {}
    t = np.concatenate([[0.0], np.cumsum(plan.dts)])
    check = check_plan(params, states, controls, plan.phase == 1, plan.dts,
                       x_goal=plan.x_goal, gap=plan.gap, z_max=plan.z_max)
    forces = _plan_forces(args.task, params, plan, Y, V, check)
    _progress(f"check_plan: defect max {check.defect_max:.3g}, "
              f"CoM flight error {check.com_flight_error:.3g} m")

    summary = {
        "task": args.task,
        "converged": converged,
        "status": status,
        "cost": float(sol.cost),
        "max_violation": float(sol.max_violation),
        "iterations": {"outer": int(sol.outer_iterations), "inner": int(sol.inner_iterations)},
        "solve_time_s": warm,
        "compile_time_s": max(first - warm, 0.0),
        "horizon_s": horizon,
        "intervals": int(N),
        "time_optimized": timing is not None,
        "timing": timing,
        "continuation": walk or None,
        "x_goal_m": plan.x_goal,
        "gap_m": None if plan.gap is None else list(plan.gap),
        "final_state": dict(zip(STATE_NAMES, states[-1].tolist())),
        "defect_max": check.defect_max,
        "com_flight_error": check.com_flight_error,
        "params": params.as_dict(),
    }
    _write_plan_outputs(args, params, plan, summary, dict(
        t=t, states=states, controls=controls, forces=forces, phase=plan.phase, **extra))
    if not converged:
        print(f"vlwip plan {args.task}: not converged: status {status}, max violation "
              f"{float(sol.max_violation):.3g}", file=sys.stderr)
        return EXIT_NOT_CONVERGED
    return 0


def _optimize_jump_timing(args, params, plan: _Plan):
    """``--optimize-time``: gradient descent on the jump's timing; returns the
    plan at the best converged timing and the history for the summary."""
    import jax.numpy as jnp

    from vlwip_jax.ocp import tasks as ocp_tasks
    from vlwip_jax.ocp import timing as ocp_timing

    mode = args.optimize_time
    _progress(f"optimising the timing ({mode}) from T = {float(np.sum(plan.dts)):.3f} s, "
              f"{args.timing_steps} steps at most")

    def progress(step, r):
        _progress(f"  step {step:3d}: T = {r.horizon:.4f} s, durations "
                  f"[{', '.join(f'{v:.4f}' for v in r.durations)}] s, cost {r.cost:.6g}, "
                  f"dJ/dD [{', '.join(f'{v:+.4f}' for v in r.gradient)}], "
                  f"defect {r.defect_max:.2g}, CoM error {r.com_flight_error:.2g} m, "
                  f"{'converged' if r.converged else 'NOT converged'} ({r.solve_time_s:.1f} s)")

    history, best = ocp_timing.optimize_jump_timing(
        params, plan.task, mode=mode, steps=args.timing_steps,
        horizon=float(np.sum(plan.dts)), progress=progress)
    if best is None:
        raise UsageError("--optimize-time: no timing visited gave a converged plan")
    durations = np.asarray(history[best].durations)
    _progress(f"best timing: T = {durations.sum():.4f} s, durations "
              f"[{', '.join(f'{v:.4f}' for v in durations)}] s, cost {history[best].cost:.6g}")
    data = plan.data._replace(durations=jnp.asarray(durations))
    plan = plan._replace(data=data, dts=np.asarray(ocp_tasks.jump_interval_dts(data, plan.task)))
    timing = {"mode": mode, "best_index": best,
              "history": [r._asdict() for r in history]}
    _plot_timing(args.out, history, best)
    return plan, timing


def _plot_timing(out: Path, history, best) -> None:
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
    _progress(f"wrote {out / 'timing.png'}")


def _write_plan_outputs(args, params, plan: _Plan, summary: dict, arrays: dict) -> None:
    """``plan.npz``, ``summary.json``, ``plan.png`` and (unless ``--no-gif``) ``plan.gif``."""
    from vlwip_jax import viz  # matplotlib: only when drawing
    from vlwip_jax.sim import Trajectory

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    np.savez(out / "plan.npz", **arrays)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    _progress(f"wrote {out / 'plan.npz'} and {out / 'summary.json'}")
    states, phase = arrays["states"], arrays["phase"]
    n = phase.shape[0]
    support = np.zeros((n, 2))
    if "support_force" in arrays:  # vertical, on the body's second set of wheels
        support[:, 1] = arrays["support_force"]
    # height of the wheel above the ground at each flight interval's end (so
    # that the animation labels the phases), 0 on the ground
    gap = np.where(phase == 1, np.maximum(states[1:, 1] - float(params.R_w), 0.0), 0.0)
    traj = Trajectory(arrays["t"], states, arrays["controls"], arrays["forces"], support, gap)
    title = f"vlwip plan {args.task} ({summary['status']})"
    viz.plot_trajectory(traj, params, out / "plan.png", title=title, phases=phase)
    _progress(f"wrote {out / 'plan.png'}")
    if not args.no_gif:
        start = time.perf_counter()
        viz.animate_trajectory(traj, params, plan.terrain, out / "plan.gif", fps=args.fps,
                               title=title)
        _progress(f"wrote {out / 'plan.gif'} ({time.perf_counter() - start:.1f} s)")


# -- sweep -----------------------------------------------------------------------

DEFAULT_SWEEP_OUT = "out/sweep-{kind}"


def _name_list(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list of names, got {text!r}")
    return names


def _float_list(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}")
    return values


def _add_sweep(subparsers) -> None:
    from vlwip_jax.tasks import NoiseSweep

    noise, rough = NoiseSweep(), TerrainSweep()
    p = subparsers.add_parser(
        "sweep",
        help="robustness sweeps: T4 sensor noise, T5 rough terrain (paper Sec. VI)",
        description="Closed-loop robustness sweeps in the MuJoCo simulator "
        "(vlwip_jax.experiments.sweeps): 'noise' (T4: T1 with Gaussian observation noise "
        f"sigma in {list(noise.sigmas)}) and 'terrain' (T5: drive at {rough.target_speed:g} m/s "
        f"over Perlin terrain of height H in {list(rough.heights)} m). Writes OUT/results.csv "
        "(one row per episode), OUT/summary.json (mean, std, n per controller and level; wall "
        "time, episodes/s, backend) and the figures (PNG). Finished chunks are kept: rerunning "
        "with the same arguments resumes.",
    )
    p.add_argument("kind", choices=("noise", "terrain"), help="which sweep")
    p.add_argument("--controllers", type=_name_list, default=["pd"], metavar="NAMES",
                   help="comma-separated controllers: pd, mpc, pd-kf (the PD on the MPC's "
                   "Kalman estimate), pd-tuned (needs --tuned) (default: pd)")
    p.add_argument("--trials", type=int, default=None,
                   help=f"episodes per level (default: {noise.trials})")
    p.add_argument("--levels", type=_float_list, default=None, metavar="VALUES",
                   help="comma-separated sigmas (noise) or heights H [m] (terrain); default: "
                   "the task's")
    p.add_argument("--seed", type=int, default=0, help="seed of trial 0; trial j uses seed+j (default: 0)")
    p.add_argument("--episode", type=positive, default=None,
                   help=f"episode length [s] (default: {noise.episode:g})")
    p.add_argument("--physics", choices=("auto", "rollout", "mjx"), default="auto",
                   help="C MuJoCo via mujoco.rollout, or MJX; auto: rollout on a CPU, mjx on an "
                   "accelerator")
    p.add_argument("--chunk-size", type=int, default=None,
                   help="episodes per chunk (written as it finishes; default: 50)")
    p.add_argument("--fall-angle", type=positive, default=float(np.degrees(rough.fall_angle)),
                   metavar="DEG", help="|theta| [deg] that ends an episode (default: "
                   f"{np.degrees(rough.fall_angle):g})")
    p.add_argument("--threads", type=int, default=None,
                   help="mujoco.rollout threads (default: all cores)")
    p.add_argument("--fresh", action="store_true", help="discard finished chunks in --out")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--tuned", type=Path, default=None, metavar="DIR",
                   help="output of `vlwip tune pd` (for controller pd-tuned)")
    p.add_argument("--out", type=Path, default=None,
                   help=f"output folder (default: {DEFAULT_SWEEP_OUT})")
    _add_params_option(p)
    p.set_defaults(func=cmd_sweep)


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run ``vlwip sweep``; returns the exit status (0 done, 2 bad input)."""
    from vlwip_jax.experiments import sweeps

    params = _params_from(args)
    if args.threads is not None and args.threads < 1:
        raise UsageError(f"--threads must be positive, got {args.threads}")
    out = args.out if args.out is not None else Path(DEFAULT_SWEEP_OUT.format(kind=args.kind))
    try:
        config = sweeps.make_config(
            args.kind, levels=args.levels, trials=args.trials, seed=args.seed,
            episode=args.episode, physics=args.physics, chunk_size=args.chunk_size,
            fall_angle=float(np.radians(args.fall_angle)), params=params)
        _progress(f"sweep {args.kind}: controllers {','.join(args.controllers)}, levels "
                  f"{list(config.levels)}, {config.trials} trials, {config.episode:g} s episodes, "
                  f"physics {config.physics}, out {out}")
        summary = sweeps.run_sweep(config, args.controllers, out, nthread=args.threads,
                                   fresh=args.fresh, figures=not args.no_figures,
                                   tuned=args.tuned)
    except sweeps.SweepError as err:
        raise UsageError(str(err)) from None
    rate = summary["episodes_per_s"]
    _progress(f"wrote {out / 'results.csv'} and {out / 'summary.json'}: "
              f"{summary['episodes_run']} episodes in {summary['wall_time_s']:.1f} s"
              + (f" ({rate:.2f} episodes/s)" if rate else ""))
    return 0


# -- mpc -------------------------------------------------------------------------

DEFAULT_MPC_OUT = Path("out/mpc")
DEFAULT_MPC_PERIOD = {"mpc": 0.01, "pd": 0.001}  # s: control periods of the two controllers
EXIT_EPISODE_FAILED = 3  # vlwip mpc: the episode did not reach the goal


def _add_mpc(subparsers) -> None:
    from vlwip_jax.control.jump_mpc import JumpMPCSettings
    from vlwip_jax.control.mpc import MPC_TASKS, MPCSettings
    from vlwip_jax.tasks import NoiseSweep

    mpc = MPCSettings()
    p = subparsers.add_parser(
        "mpc",
        help="closed loop in MuJoCo: MPC or the PD baseline on a planning task",
        description="Run one closed-loop episode of a task (drive: T1; jump: T3 in the pit "
        "scene; swingup: not available, its plan is infeasible with the tasks.md limits) with "
        "the MPC (drive: vlwip_jax.control.mpc; jump: vlwip_jax.control.jump_mpc, re-solving "
        "with constant knots and shifting phase limits), the jump plan's LQR tracker "
        "(--controller track, jump only) or the paper's PD tracking the T1 plan (drive "
        "only), in C MuJoCo or MJX, the simulated robot with "
        "the box's inertia. Writes OUT/log.npz, OUT/summary.json, OUT/closed_loop.png and "
        "OUT/closed_loop.gif. Exit 0 if the goal was reached (drive: within 5 cm, upright, "
        "still; jump: pit cleared, upright, within 10 cm), "
        "3 if not, 2 on bad input or a task that is not available yet.",
    )
    p.add_argument("task", choices=list(MPC_TASKS), help="what to control")
    p.add_argument("--controller", choices=("mpc", "pd", "track"), default="mpc",
                   help="controller: mpc (both tasks), pd (drive), track (jump: the plan's "
                   "time-varying LQR, no re-solve) (default: %(default)s)")
    p.add_argument("--sim", choices=("mujoco", "mjx"), default="mujoco",
                   help="simulator: C MuJoCo (Python loop, timed steps) or MJX (one jitted "
                   "scan) (default: %(default)s)")
    p.add_argument("--duration", type=positive, default=NoiseSweep().episode,
                   help="episode length [s] (default: %(default)g)")
    p.add_argument("--period", type=positive, default=None,
                   help="control period [s], a multiple of the 1 ms MuJoCo step (default: "
                   + ", ".join(f"{k} {v:g}" for k, v in DEFAULT_MPC_PERIOD.items()) + ")")
    p.add_argument("--sigma", type=non_negative, default=0.0,
                   help="observation noise standard deviation (default: %(default)g)")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default: %(default)s)")
    p.add_argument("--intervals", type=_positive_int, default=None,
                   help=f"MPC knots N (default: drive {mpc.intervals}, jump "
                   f"{JumpMPCSettings().intervals})")
    p.add_argument("--iterations", type=_positive_int, default=None,
                   help="MPC iLQR iterations per step (default: drive "
                   f"{mpc.iterations}, jump {JumpMPCSettings().iterations})")
    p.add_argument("--design", choices=("energy", "goal"), default="energy",
                   help="drive MPC: energy = T1's minimum energy with the terminal goal (the "
                   "paper's formulation); goal = T4's goal tracking with an LQR terminal cost "
                   "on a receding 1 s horizon (what `vlwip sweep noise` runs) "
                   "(default: %(default)s)")
    p.add_argument("--estimator", choices=("kalman", "observer"), default="kalman",
                   help="drive MPC state estimate: a Kalman filter fed every 1 ms reading, or "
                   "the fixed-gain observer on one reading per step (default: %(default)s)")
    p.add_argument("--horizon-min", type=positive, default=mpc.horizon_min,
                   help="MPC shortest horizon T_min [s] (default: %(default)g)")
    p.add_argument("--inertia", choices=("box", "point"), default="box",
                   help="simulated body's rotational inertia (default: %(default)s)")
    _add_params_option(p)
    _add_output_options(p, DEFAULT_MPC_OUT)
    p.set_defaults(func=cmd_mpc)


def cmd_mpc(args: argparse.Namespace) -> int:
    """Run ``vlwip mpc``; returns the exit status (0 goal reached, 3 not)."""
    from vlwip_jax.control import pd_tracking_controller
    from vlwip_jax.control.mpc import (NOISE_SETTINGS, MPCSettings, drive_plan, mpc_controller,
                                       sweep_controller)
    from vlwip_jax.sim import closed_loop, mujoco_model

    if args.task == "jump":
        return _cmd_mpc_jump(args)
    if args.controller == "track":
        raise UsageError("--controller track is the jump plan's tracker: jump only")
    if args.task != "drive":
        raise UsageError(f"MPC for {args.task!r} is not available: its plan is infeasible "
                         f"with the tasks.md limits (see vlwip plan {args.task})")
    params = _params_from(args)
    task = DriveTask()
    period = DEFAULT_MPC_PERIOD[args.controller] if args.period is None else args.period
    model = mujoco_model.make_scene(
        params, "flat", geometry=mujoco_model.RobotGeometry(body_inertia=args.inertia))
    try:
        closed_loop.substeps_of(model, period)
        if args.controller == "mpc":
            base = MPCSettings() if args.design == "energy" else NOISE_SETTINGS
            overrides = dict(horizon_min=args.horizon_min)
            if args.intervals is not None:
                overrides["intervals"] = args.intervals
            if args.iterations is not None:
                overrides["iterations"] = args.iterations
            if args.estimator == "observer":
                overrides["kalman"] = None
            settings = dataclasses.replace(base, **overrides)
            if args.design == "energy":
                controller = mpc_controller("drive", params, period=period,
                                            settings=settings, drive_task=task)
            else:
                controller = sweep_controller("noise", params, period=period, settings=settings)
        else:
            t, X, U = drive_plan(params, task)
            controller = pd_tracking_controller(params, t, X, U, period=period)
    except ValueError as err:
        raise UsageError(str(err)) from None
    _progress(f"mpc {args.task}: {args.controller} at {1 / period:g} Hz in {args.sim}, "
              f"{args.duration:g} s, sigma {args.sigma:g}")
    ep, wall, summary = _run_episode(args, controller, model, task, params)
    summary.update(task=args.task, wall_time_s=wall, sigma=args.sigma, seed=args.seed,
                   inertia=args.inertia, params=params.as_dict())
    if args.controller == "mpc":
        summary.update(design=args.design, estimator=args.estimator)
    rate = ("" if summary["rate_hz_mean"] is None else
            f", rate {summary['rate_hz_mean']:.0f} +- {summary['rate_hz_std']:.0f} Hz "
            f"(p05 {summary['rate_hz_p05']:.0f})")
    _progress(f"episode in {wall:.1f} s: goal error {summary['goal_error']:.4g}, "
              f"fallbacks {summary['fallbacks']}{rate}")
    title = f"vlwip mpc {args.task} --controller {args.controller} --sim {args.sim}"
    for path in closed_loop.write_outputs(args.out, ep, params, summary, gif=not args.no_gif,
                                          fps=args.fps, title=title):
        _progress(f"wrote {path}")
    if not summary["success"]:
        print(f"vlwip mpc {args.task}: goal not reached: goal error "
              f"{summary['goal_error']:.3g}", file=sys.stderr)
        return EXIT_EPISODE_FAILED
    return 0


def _run_episode(args, controller, model, task, params):
    """One ``vlwip mpc`` episode in ``args.sim`` from the task's start:
    ``(episode, wall time [s], summary)``."""
    from vlwip_jax.sim import closed_loop

    run = closed_loop.run_mujoco if args.sim == "mujoco" else closed_loop.run_mjx
    start = time.perf_counter()
    ep = run(controller, model, task.start_state(params), args.duration, sigma=args.sigma,
             seed=args.seed)
    wall = time.perf_counter() - start
    return ep, wall, closed_loop.summarize(ep, task.x_goal, args.controller)


def _cmd_mpc_jump(args: argparse.Namespace) -> int:
    """``vlwip mpc jump`` in the pit scene (no floor between g- and g+,
    ``JumpTask.pit_depth`` deep), from the converged T3 plan:

    * ``--controller mpc``: :mod:`vlwip_jax.control.jump_mpc`, a real-time
      re-solve at every step with a constant number of knots and phase limits
      that shift with time and with the detected contacts;
    * ``--controller track``: :mod:`vlwip_jax.control.jump`, the plan's
      time-varying LQR, phases switched on the simulated touchdown, LQR
      balancing at ``x_goal`` (no re-solve).

    Exit 0 if the robot cleared the pit and rests upright within 10 cm of the
    goal (:func:`~vlwip_jax.control.jump.jump_metrics`), 3 if not."""
    from vlwip_jax.control.jump import jump_controller, jump_metrics, jump_plan
    from vlwip_jax.control.jump_mpc import JumpMPCSettings, jump_mpc_controller
    from vlwip_jax.sim import closed_loop, mujoco_model

    if args.controller == "pd":
        raise UsageError("jump: --controller mpc (re-solving) or track (the plan's LQR); "
                         "the paper's PD baseline is defined for the drive (T4) only")
    params = _params_from(args)
    task = JumpTask()
    period = DEFAULT_MPC_PERIOD["mpc"] if args.period is None else args.period
    model = mujoco_model.make_scene(
        params, "pit", terrain=terrain_lib.pit(task.gap_start, task.gap_end, task.pit_depth),
        geometry=mujoco_model.RobotGeometry(body_inertia=args.inertia))
    settings = JumpMPCSettings()
    try:
        closed_loop.substeps_of(model, period)
        if args.intervals is not None:
            settings = dataclasses.replace(settings, intervals=args.intervals)
        if args.iterations is not None:
            settings = dataclasses.replace(settings, iterations=args.iterations)
        settings = settings.validate()
    except ValueError as err:
        raise UsageError(str(err)) from None
    _progress("mpc jump: solving the T3 plan (continuation, ~1-3 min) ...")
    start = time.perf_counter()
    try:
        plan = jump_plan(params, task)
    except RuntimeError as err:
        print(f"vlwip mpc jump: {err}", file=sys.stderr)
        return EXIT_NOT_CONVERGED
    plan_wall = time.perf_counter() - start
    if args.controller == "mpc":
        controller = jump_mpc_controller(params, plan, period=period, task=task,
                                         settings=settings)
        replanning = (f"real-time re-solve every step: {settings.intervals} knots, "
                      f"{settings.iterations} iLQR iteration(s), shifting phase limits")
    else:
        controller = jump_controller(params, plan, period=period, task=task)
        replanning = "none (plan tracking with the plan's LQR gains)"
    _progress(f"plan in {plan_wall:.1f} s; {args.controller} at {1 / period:g} Hz in {args.sim}, "
              f"{args.duration:g} s, sigma {args.sigma:g}")
    ep, wall, summary = _run_episode(args, controller, model, task, params)
    metrics = jump_metrics(ep.states, params, task)
    summary.update(metrics, task=args.task, wall_time_s=wall, plan_wall_time_s=plan_wall,
                   sigma=args.sigma, seed=args.seed, inertia=args.inertia,
                   replanning=replanning, params=params.as_dict())
    _progress(f"episode in {wall:.1f} s: cleared {metrics['cleared']}, x error "
              f"{metrics['x_error']:.3g} m, final theta {metrics['final_theta']:.3g} rad, "
              f"max |theta| {metrics['max_abs_theta']:.3g} rad, fallbacks {summary['fallbacks']}"
              + ("" if summary["rate_hz_mean"] is None else
                 f", rate {summary['rate_hz_mean']:.0f} +- {summary['rate_hz_std']:.0f} Hz"))
    title = f"vlwip mpc jump --controller {args.controller} --sim {args.sim}"
    pit = terrain_lib.pit(task.gap_start, task.gap_end, task.pit_depth)
    for path in closed_loop.write_outputs(args.out, ep, params, summary, gif=not args.no_gif,
                                          fps=args.fps, title=title, terrain=pit):
        _progress(f"wrote {path}")
    if not summary["success"]:
        print(f"vlwip mpc jump: goal not reached: cleared {metrics['cleared']}, x error "
              f"{metrics['x_error']:.3g} m", file=sys.stderr)
        return EXIT_EPISODE_FAILED
    return 0


# -- the parser and the entry point -----------------------------------------------

from vlwip_jax.tuning import cli as _tuning_cli  # noqa: E402  (vlwip tune)

COMMANDS: tuple[Callable, ...] = (_add_simulate, _add_plan, _add_sweep, _add_mpc,
                                  _tuning_cli.add_parser)


def build_parser() -> argparse.ArgumentParser:
    """The ``vlwip`` parser with one subparser per entry of :data:`COMMANDS`."""
    parser = argparse.ArgumentParser(
        prog="vlwip",
        description="Variable-Length Wheeled Inverted Pendulum (Dinev et al., IROS 2020) "
        "in JAX: simulation, planning and control.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in COMMANDS:
        add(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``vlwip`` console script.

    Args:
      argv: the arguments after ``vlwip`` (default: ``sys.argv[1:]``).

    Returns:
      The exit status: 0 on success, 2 on bad input (with a message on
      stderr; ``--help`` returns 0), 3 for a plan that did not converge. The command runs in float64
      (``jax.enable_x64``, scoped to the call, so a caller's JAX configuration
      is left as it was)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as done:  # --help, --version, or a usage error (status 2)
        return done.code if isinstance(done.code, int) else 2
    try:
        with jax.enable_x64(True):
            return args.func(args)
    except (UsageError, ParameterError, TerrainError, OSError) as err:
        subparser = f"{parser.prog} {args.command}"
        print(f"{subparser}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
