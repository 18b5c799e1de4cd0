"""Reproduce the paper's experiments T1-T5 into one folder, with one results table.

    python scripts/reproduce_paper.py --out DIR [--trials N] [--quick] [--skip PART ...]

Runs each part into ``DIR/<part>/`` with the library function behind the
``vlwip`` command named here (same outputs, same exit statuses):

* ``plan-drive``    T1 plan (``vlwip plan drive``);
* ``plan-swingup``  T2 plan from the tilted start, the lift-off time optimised
  (``vlwip plan swingup``);
* ``plan-swingup-paper``  T2 from the paper's ``theta0 = -pi/2`` (``vlwip plan swingup
  --theta0 -1.5708``): infeasible with the project's motor, the part explains why
  and the table records it;
* ``plan-jump``     T3 plan with the timing optimised (``vlwip plan jump --optimize-time``);
* ``mpc-drive``, ``pd-drive``  T1 in closed loop in MuJoCo (``vlwip mpc drive``);
* ``mpc-swingup``, ``track-swingup``  T2 in closed loop in MuJoCo, the robot lying on
  the support wheels of its leg's outer tube at 3 m/s: the re-solving MPC and the
  plan's LQR tracker (``vlwip mpc swingup [--controller track]``);
* ``mpc-jump``      T3 in closed loop over the real pit, the re-solving MPC (``vlwip mpc jump``);
* ``track-jump``    the same with the plan's LQR tracker (``--controller track``);
* ``sweep-noise``, ``sweep-terrain``  T4 and T5 (``vlwip sweep``, MPC and PD).

Every part's figures stay in its folder; ``DIR/results.md`` collects the headline
numbers of every summary and the wall time of each part, rewritten after each
part (``DIR/results.json`` keeps them: a later run into the same ``DIR``, e.g. with
``--skip``, updates the parts it runs and keeps the others). A part that fails is
recorded as failed (with its exit status: 2 bad input, 3 not converged or goal
missed, 1 an error) and the others still run. ``--quick`` runs short versions
(2 trials, 6 timing steps, no GIFs) to check the pipeline.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
import time
import traceback
from pathlib import Path
from typing import Callable

import jax

from vlwip_jax.cli import enable_compilation_cache
from vlwip_jax.cli.common import BAD_INPUT, EXIT_FAILED, EXIT_OK, EXIT_USAGE
from vlwip_jax.experiments import episodes, planning, sweeps
from vlwip_jax.experiments.common import PlanFailed
from vlwip_jax.model.params import VLWIPParams

PARTS = ("plan-drive", "plan-swingup", "plan-swingup-paper", "plan-jump", "mpc-drive",
         "pd-drive", "mpc-swingup", "track-swingup", "mpc-jump", "track-jump", "sweep-noise",
         "sweep-terrain")
EXIT_ERROR = 1  # an unexpected exception (its traceback is printed)

# A part: (folder, gif, progress) -> (succeeded, summary).
Part = Callable[[Path, bool, Callable[[str], None]], tuple[bool, dict]]


def _plan(task: str, options: planning.PlanOptions, out, gif, progress):
    result = planning.plan_task(task, VLWIPParams(), options, out, gif=gif, progress=progress)
    return result.converged, result.summary


def _episode(task: str, controller: str, out, gif, progress):
    options = episodes.EpisodeOptions(controller=controller, sim="mujoco")
    result = episodes.episode_task(task, VLWIPParams(), options, out, gif=gif,
                                   progress=progress)
    return result.success, result.summary


def _sweep(kind: str, trials: int, out, gif, progress):
    config = sweeps.make_config(kind, trials=trials, params=VLWIPParams())
    progress(f"sweep {kind}: levels {list(config.levels)}, {config.trials} trials, "
             f"physics {config.physics}")
    return True, sweeps.run_sweep(config, ["mpc", "pd"], out)


def _parts(trials: int, quick: bool) -> dict[str, tuple[str, Part]]:
    """Each part's equivalent ``vlwip`` command (for the progress line) and its function."""
    steps = 6 if quick else 25
    timed = planning.PlanOptions(optimize_time="total", timing_steps=steps)
    p = functools.partial
    return {
        "plan-drive": ("plan drive", p(_plan, "drive", planning.PlanOptions())),
        "plan-swingup": (f"plan swingup --timing-steps {steps}",
                         p(_plan, "swingup", planning.PlanOptions(timing_steps=steps))),
        "plan-swingup-paper": ("plan swingup --theta0 -1.5708",
                               p(_plan, "swingup", planning.PlanOptions(theta0=-math.pi / 2))),
        "plan-jump": (f"plan jump --optimize-time --timing-steps {steps}",
                      p(_plan, "jump", timed)),
        "mpc-drive": ("mpc drive --controller mpc", p(_episode, "drive", "mpc")),
        "pd-drive": ("mpc drive --controller pd", p(_episode, "drive", "pd")),
        "mpc-swingup": ("mpc swingup --controller mpc", p(_episode, "swingup", "mpc")),
        "track-swingup": ("mpc swingup --controller track",
                          p(_episode, "swingup", "track")),
        "mpc-jump": ("mpc jump --controller mpc", p(_episode, "jump", "mpc")),
        "track-jump": ("mpc jump --controller track", p(_episode, "jump", "track")),
        "sweep-noise": (f"sweep noise --controllers mpc,pd --trials {trials}",
                        p(_sweep, "noise", trials)),
        "sweep-terrain": (f"sweep terrain --controllers mpc,pd --trials {trials}",
                          p(_sweep, "terrain", trials)),
    }


def _run_part(part: str, run: Part, folder: Path, gif: bool) -> tuple[int, dict | None]:
    """Run one part in float64: ``(exit status, summary or None)``, the
    statuses of the ``vlwip`` command."""
    def progress(message: str) -> None:
        print(f"[reproduce] {part}: {message}", flush=True)

    try:
        with jax.enable_x64(True):
            ok, summary = run(folder, gif, progress)
    except BAD_INPUT as err:
        print(f"[reproduce] {part}: error: {err}", file=sys.stderr, flush=True)
        return EXIT_USAGE, None
    except PlanFailed as err:
        print(f"[reproduce] {part}: {err}", file=sys.stderr, flush=True)
        return EXIT_FAILED, None
    except Exception:  # noqa: BLE001 -- a failed part must not stop the others
        traceback.print_exc()
        return EXIT_ERROR, None
    return (EXIT_OK if ok else EXIT_FAILED), summary


def _row(part: str, status: int, seconds: float, summary: dict | None) -> str:
    if summary is None:
        return f"| {part} | exit {status} | {seconds:.0f} | (no summary) |"
    keys = ("converged", "status", "cost", "max_violation", "horizon_s", "defect_max",
            "liftoff_time_s", "plan_liftoff_time_s", "final_theta", "final_xd",
            "com_flight_error", "success", "goal_error", "rate_hz_mean", "fallbacks",
            "wall_time_s", "episodes_per_s")
    shown = []
    for k in keys:
        if k in summary and summary[k] is not None and not isinstance(summary[k], (dict, list)):
            v = summary[k]
            shown.append(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}")
    return f"| {part} | exit {status} | {seconds:.0f} | {', '.join(shown)} |"


def _sweep_table(summary: dict) -> list[str]:
    """Per controller and level: mean +- std of every metric (vlwip sweep's summary)."""
    lines = []
    for ctrl, levels in (summary.get("results") or {}).items():
        for level, metrics in levels.items():
            cells = [f"{m} {v['mean']:.3g} +- {v['std']:.3g} (n {v['n']})"
                     for m, v in metrics.items() if isinstance(v, dict) and "mean" in v]
            cells.append(f"terminated {metrics.get('terminated', 0)}")
            lines.append(f"| {ctrl} | {level} | {'; '.join(cells)} |")
    return lines


def run(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/paper"))
    parser.add_argument("--trials", type=int, default=20, help="sweep trials per level")
    parser.add_argument("--quick", action="store_true", help="short versions of every part")
    parser.add_argument("--skip", nargs="*", default=[], choices=PARTS, help="parts to skip")
    args = parser.parse_args(argv)
    trials = 2 if args.quick else args.trials
    args.out.mkdir(parents=True, exist_ok=True)
    store = args.out / "results.json"
    done = json.loads(store.read_text()) if store.exists() else {}
    for part, (command, part_fn) in _parts(trials, args.quick).items():
        if part in args.skip:
            continue
        print(f"[reproduce] {part}: vlwip {command}", flush=True)
        start = time.perf_counter()
        status, summary = _run_part(part, part_fn, args.out / part, gif=not args.quick)
        seconds = time.perf_counter() - start
        done[part] = {"row": _row(part, status, seconds, summary), "status": status,
                      "seconds": seconds,
                      "sweep": _sweep_table(summary) if part.startswith("sweep") and summary
                      else None}
        print(f"[reproduce] {part}: exit {status} in {seconds:.0f} s", flush=True)
        store.write_text(json.dumps(done, indent=1))
        _write(args.out, done)
    return 0


def _write(out: Path, done: dict) -> None:
    parts = [p for p in PARTS if p in done]
    total = sum(done[p]["seconds"] for p in parts)
    lines = ["# Paper reproduction", "", "| part | result | wall time [s] | headline |",
             "| --- | --- | ---: | --- |", *[done[p]["row"] for p in parts], "",
             f"Total wall time of the parts: {total:.0f} s.", ""]
    for p in parts:
        if done[p]["sweep"]:
            lines += [f"## {p}", "", "| controller | level | metrics |", "| --- | --- | --- |",
                      *done[p]["sweep"], ""]
    (out / "results.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    enable_compilation_cache()  # reruns read their compiled solvers back
    sys.exit(run())
