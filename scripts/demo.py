"""The main demo: the VL-WIP plans the T3 jump and jumps over the real pit in MuJoCo.

    python scripts/demo.py [--out DIR] [other `vlwip mpc jump` options]

Plans the jump from standing still (one multiple-shooting solve from the naive guess, ~15 s
with compilation), then jumps in closed loop in C MuJoCo, the real box-shaped
body under the receding-horizon MPC warm-started from that plan, over a pit
with no floor between x = 1.0 and 1.5 m, lands and comes to rest at x = 2.5 m.
Writes ``log.npz``, ``summary.json``, ``closed_loop.png`` and
``closed_loop.gif`` to ``DIR`` (default ``out/demo``).
A thin wrapper of ``vlwip mpc jump`` (see ``vlwip mpc --help``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from vlwip_jax.cli import enable_compilation_cache, main

DEMO_OUT = Path("out/demo")


def run(argv: list[str] | None = None) -> int:
    """Run the demo; returns the exit status of ``vlwip mpc jump``."""
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        epilog="Other options go to `vlwip mpc jump` (see `vlwip mpc --help`).")
    parser.add_argument("--out", type=Path, default=DEMO_OUT,
                        help="output folder (default: %(default)s)")
    args, options = parser.parse_known_args(argv)
    start = time.perf_counter()
    status = main(["mpc", "jump", "--controller", "mpc", "--sim", "mujoco",
                   "--out", str(args.out), *options])
    if status == 0:
        shown = [str(args.out / f) for f in ("closed_loop.gif", "closed_loop.png")
                 if (args.out / f).exists()]
        print(f"[demo] done in {time.perf_counter() - start:.1f} s; see {' and '.join(shown)}")
    return status


if __name__ == "__main__":
    enable_compilation_cache()  # reruns read their compiled solvers back
    sys.exit(run())
