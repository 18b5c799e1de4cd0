"""Push limits and model mismatch of the four controllers, in C MuJoCo.

    python scripts/robustness.py [--out DIR] [--what push mismatch grid]
                                 [--controllers drive-mpc drive-pd jump-mpc jump-track]

Builds the controllers for the nominal robot once (the T3 plan: ~15 s),
then runs the episodes of :mod:`vlwip_jax.experiments.robustness`: ``push``
(the largest 50 ms push on the body each survives, by bisection, at the
times of ``PushTest``), ``mismatch`` (issue 14's eight cases: body mass,
wheel radius, ``mu``) and ``grid`` (one parameter at a time over
``ModelMismatch``'s finer grid). Every episode is appended to
``DIR/results.jsonl`` as it ends (a rerun skips the finished ones); the
tables go to ``DIR/push.md``, ``DIR/mismatch.md`` and ``DIR/grid.md``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def run(argv: list[str] | None = None) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)  # the planners' float64

    from vlwip_jax.experiments import robustness as rb
    from vlwip_jax.experiments.common import PlanFailed, RequestError, check_writable

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/robustness"),
                        help="output folder (default: %(default)s)")
    parser.add_argument("--what", nargs="+", choices=("push", "mismatch", "grid"),
                        default=["push", "mismatch", "grid"])
    parser.add_argument("--controllers", nargs="+", choices=rb.CONTROLLERS,
                        default=list(rb.CONTROLLERS))
    args = parser.parse_args(argv)
    start = time.perf_counter()

    def progress(line: str) -> None:
        print(f"[robustness {time.perf_counter() - start:6.0f} s] {line}", flush=True)

    try:
        check_writable(args.out)
        args.out.mkdir(parents=True, exist_ok=True)
        benches = rb.build_benches(args.controllers, progress=progress)
    except RequestError as err:
        parser.error(str(err))
    except PlanFailed as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    store = rb.ResultStore(args.out / "results.jsonl")
    progress(f"{len(store.rows)} finished episodes read back from {store.path}")
    if "mismatch" in args.what:
        rows = rb.mismatch(benches, store, progress=progress)
        (args.out / "mismatch.md").write_text(rb.mismatch_markdown(rows))
        progress(f"wrote {args.out / 'mismatch.md'}")
    if "grid" in args.what:
        rows = rb.mismatch(benches, store, rb.grid_cases(), progress=progress)
        (args.out / "grid.md").write_text(rb.mismatch_markdown(rows))
        progress(f"wrote {args.out / 'grid.md'}")
    if "push" in args.what:
        limits = rb.push_limits(benches, store, progress=progress)
        (args.out / "push.md").write_text(rb.push_markdown(limits))
        progress(f"wrote {args.out / 'push.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(run())
