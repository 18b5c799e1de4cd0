"""The ``vlwip`` command: ``vlwip <command> [options]``.

* ``simulate`` -- a closed-loop scenario under the paper's PD in the JAX
  contact simulator;
* ``plan`` -- trajectory optimisation of a planning task (T1 drive, T2
  swingup, T3 jump);
* ``sweep`` -- the robustness sweeps (T4 sensor noise, T5 rough terrain);
* ``mpc`` -- one closed-loop episode in MuJoCo (MPC, PD or the jump tracker).

Each command is a module with ``add(subparsers)``, which declares its
options, and ``run(args) -> int``, which calls the library functions of
:mod:`vlwip_jax.experiments` and returns the exit status; :data:`COMMANDS`
lists them. Computation runs in float64. Bad input ends with a one-line
message on stderr and exit status 2; a plan that did not converge or an
episode that missed its goal, with exit status 3.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

import jax

from vlwip_jax import __version__
from vlwip_jax.cli import mpc, plan, simulate, sweep, tune
from vlwip_jax.cli.common import BAD_INPUT, EXIT_USAGE

__all__ = ["main", "build_parser", "COMMANDS"]

COMMANDS = (simulate, plan, sweep, mpc, tune)


def build_parser() -> argparse.ArgumentParser:
    """The ``vlwip`` parser with one subparser per module of :data:`COMMANDS`."""
    parser = argparse.ArgumentParser(
        prog="vlwip",
        description="Variable-Length Wheeled Inverted Pendulum (Dinev et al., IROS 2020) "
        "in JAX: simulation, planning and control.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for command in COMMANDS:
        command.add(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``vlwip`` console script.

    Args:
      argv: the arguments after ``vlwip`` (default: ``sys.argv[1:]``).

    Returns:
      The exit status: 0 on success, 2 on bad input (with a message on
      stderr; ``--help`` returns 0), 3 for a plan that did not converge or an
      episode that missed its goal. The command runs in float64
      (``jax.enable_x64``, scoped to the call, so a caller's JAX configuration
      is left as it was)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as done:  # --help, --version, or a usage error (status 2)
        return done.code if isinstance(done.code, int) else EXIT_USAGE
    try:
        with jax.enable_x64(True):
            return args.func(args)
    except BAD_INPUT as err:
        print(f"{parser.prog} {args.command}: error: {err}", file=sys.stderr)
        return EXIT_USAGE
