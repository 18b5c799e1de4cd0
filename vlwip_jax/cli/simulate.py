"""``vlwip simulate``: a closed-loop scenario under the paper's PD in the JAX
contact simulator (:mod:`vlwip_jax.experiments.scenarios`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vlwip_jax.cli import common
from vlwip_jax.experiments import scenarios
from vlwip_jax.experiments.common import check_writable
from vlwip_jax.sim import SimConfig

DEFAULT_OUT = Path("out/simulate")


def add(subparsers) -> None:
    table = scenarios.SCENARIOS
    p = subparsers.add_parser(
        "simulate",
        help="closed-loop simulation of a scenario under the PD controller",
        description="Simulate a scenario with the JAX contact simulator and the paper's PD\n"
        "balance controller; write trajectory.npz, summary.json, trajectory.png and\n"
        "animation.gif to --out.",
        epilog="scenarios:\n" + "\n".join(f"  {k:8s}{s.help}" for k, s in table.items()),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--scenario", choices=sorted(table), default="pit",
                   help="what to simulate (default: %(default)s)")
    p.add_argument("--duration", type=common.positive, default=None,
                   help="episode length [s] (default: per scenario: "
                   + ", ".join(f"{k} {s.duration:g}" for k, s in table.items()) + ")")
    p.add_argument("--dt", type=common.positive, default=SimConfig().dt,
                   help="physics and control step [s] (default: %(default)g)")
    p.add_argument("--speed", type=common.finite, default=None,
                   help="PD speed target [m/s] (default: per scenario: "
                   + ", ".join(f"{k} {s.speed:g}" for k, s in table.items()) + ")")
    p.add_argument("--seed", type=int, default=scenarios.DEFAULT_SEED,
                   help="Perlin terrain seed (default: %(default)s)")
    p.add_argument("--height", type=common.non_negative, default=scenarios.DEFAULT_PERLIN_HEIGHT,
                   help="Perlin terrain height H [m] (default: %(default)g)")
    common.add_params_option(p)
    common.add_output_options(p, DEFAULT_OUT)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``vlwip simulate``; returns the exit status."""
    params = common.params_from(args)
    check_writable(args.out)
    sim = scenarios.simulate(args.scenario, params, duration=args.duration, speed=args.speed,
                             dt=args.dt, seed=args.seed, height=args.height,
                             progress=common.progress)
    if sim.diverged:
        print("vlwip simulate: warning: the simulation diverged (non-finite states)",
              file=sys.stderr)
    scenarios.write_simulation(args.out, sim, params, gif=not args.no_gif, fps=args.fps,
                               progress=common.progress)
    return common.EXIT_OK
