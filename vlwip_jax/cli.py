"""Command-line interface: ``vlwip <command> [options]``.

Commands:

* ``simulate`` -- closed-loop simulation of a scenario under the paper's PD
  balance controller, written as ``trajectory.npz``, ``summary.json``,
  ``trajectory.png`` and ``animation.gif``.

Each command is a pair of functions, ``_add_<name>(subparsers)`` that declares
its options and ``cmd_<name>(args) -> int`` that runs it, listed in
:data:`COMMANDS`; a new command (``plan``, ``mpc``, ``sweep``) is a new pair.
Every default number comes from :mod:`vlwip_jax.tasks`,
:mod:`vlwip_jax.params` or :class:`vlwip_jax.sim.SimConfig`, except the few
demo constants named below. Computation runs in float64. Bad input ends with a
one-line message on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

import jax
import numpy as np

from vlwip_jax import __version__
from vlwip_jax import terrain as terrain_lib
from vlwip_jax.control import pd_control, speed_reference
from vlwip_jax.params import ParameterError, VLWIPParams
from vlwip_jax.sim import SimConfig, rollout_policy
from vlwip_jax.tasks import JumpTask, PDGains, TerrainSweep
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


def _add_output_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT,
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


# -- the parser and the entry point -----------------------------------------------

COMMANDS: tuple[Callable, ...] = (_add_simulate,)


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
      stderr; ``--help`` returns 0). The command runs in float64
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
