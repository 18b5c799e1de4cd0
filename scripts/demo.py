"""The main demo: the VL-WIP drives under PD into the T3 pit and falls in.

    python scripts/demo.py [--out DIR] [other `vlwip simulate` options]

Writes ``trajectory.npz``, ``summary.json``, ``trajectory.png`` and
``animation.gif`` to ``DIR`` (default ``out/demo``). A thin wrapper of
``vlwip simulate --scenario pit`` (see ``vlwip simulate --help``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from vlwip_jax.cli import main

DEMO_OUT = Path("out/demo")


def run(argv: list[str] | None = None) -> int:
    """Run the demo; returns the exit status of ``vlwip simulate``."""
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        epilog="Other options go to `vlwip simulate` (see `vlwip simulate --help`).")
    parser.add_argument("--out", type=Path, default=DEMO_OUT,
                        help="output folder (default: %(default)s)")
    args, simulate_options = parser.parse_known_args(argv)
    start = time.perf_counter()
    status = main(["simulate", "--scenario", "pit", "--out", str(args.out), *simulate_options])
    if status == 0:
        shown = [str(args.out / f) for f in ("animation.gif", "trajectory.png")
                 if (args.out / f).exists()]
        print(f"[demo] done in {time.perf_counter() - start:.1f} s; see {' and '.join(shown)}")
    return status


if __name__ == "__main__":
    sys.exit(run())
