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
import os
import sys
from pathlib import Path
from typing import Sequence

import jax

from vlwip_jax import __version__
from vlwip_jax.cli import mpc, plan, simulate, sweep, tune
from vlwip_jax.cli.common import BAD_INPUT, EXIT_USAGE

__all__ = ["main", "console_main", "enable_compilation_cache", "compilation_cache_dir",
           "build_parser", "COMMANDS"]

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


def compilation_cache_dir(environ=os.environ) -> Path | None:
    """Where the ``vlwip`` console script keeps JAX's persistent compilation
    cache: ``$VLWIP_COMPILATION_CACHE`` (``0`` or ``off``: none), else
    ``$XDG_CACHE_HOME/vlwip_jax/jax`` (default ``~/.cache``); ``None`` when
    ``JAX_COMPILATION_CACHE_DIR`` is set (JAX then uses that) or the cache
    is off. Most of a first run of a command is XLA compilation (10-30 s per
    solver on a CPU core); a later run reads it back in about a second."""
    if environ.get("JAX_COMPILATION_CACHE_DIR"):
        return None
    own = environ.get("VLWIP_COMPILATION_CACHE")
    if own is not None:
        return None if own.strip().lower() in ("", "0", "off", "no", "false") else Path(own)
    base = environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "vlwip_jax" / "jax"


def enable_compilation_cache() -> Path | None:
    """Turn on JAX's persistent compilation cache in
    :func:`compilation_cache_dir` for this process (the console script and
    ``scripts/``; a library call of :func:`main` leaves the caller's JAX
    configuration alone). Returns the directory, or ``None`` (off, JAX's own
    ``JAX_COMPILATION_CACHE_DIR``, or not writable)."""
    where = compilation_cache_dir()
    if where is None:
        return None
    try:
        where.mkdir(parents=True, exist_ok=True)
    except OSError:  # a read-only home: run without the cache
        return None
    jax.config.update("jax_compilation_cache_dir", str(where))
    return where


def console_main() -> int:
    """The ``vlwip`` console script: :func:`main` with the persistent
    compilation cache on (:func:`enable_compilation_cache`)."""
    enable_compilation_cache()
    return main()
