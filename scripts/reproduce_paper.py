"""Reproduce the paper's experiments T1-T5 into one folder, with one results table.

    python scripts/reproduce_paper.py --out DIR [--trials N] [--quick] [--skip PART ...]

Runs, each as the corresponding ``vlwip`` command into ``DIR/<part>/``:

* ``plan-drive``    T1 plan (``vlwip plan drive``);
* ``plan-swingup``  T2 plan (``vlwip plan swingup``; infeasible with the task's numbers:
  the command explains why and the table records it);
* ``plan-jump``     T3 plan with the timing optimised (``vlwip plan jump --optimize-time``);
* ``mpc-drive``, ``pd-drive``  T1 in closed loop in MuJoCo (``vlwip mpc drive``);
* ``mpc-jump``      T3 in closed loop over the real pit, the re-solving MPC (``vlwip mpc jump``);
* ``track-jump``    the same with the plan's LQR tracker (``--controller track``);
* ``sweep-noise``, ``sweep-terrain``  T4 and T5 (``vlwip sweep``, MPC and PD).

Every part's figures stay in its folder; ``DIR/results.md`` collects the headline
numbers of every ``summary.json`` and the wall time of each part, rewritten after each
part (``DIR/results.json`` keeps them: a later run into the same ``DIR``, e.g. with
``--skip``, updates the parts it runs and keeps the others). A part that fails is
recorded as failed (with its exit status) and the others still run. ``--quick`` runs
short versions (2 trials, 6 timing steps) to check the pipeline.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

PARTS = ("plan-drive", "plan-swingup", "plan-jump", "mpc-drive", "pd-drive", "mpc-jump",
         "track-jump", "sweep-noise", "sweep-terrain")


def _commands(out: Path, trials: int, quick: bool) -> dict[str, list[str]]:
    steps = "6" if quick else "25"
    return {
        "plan-drive": ["plan", "drive"],
        "plan-swingup": ["plan", "swingup"],
        "plan-jump": ["plan", "jump", "--optimize-time", "--timing-steps", steps],
        "mpc-drive": ["mpc", "drive", "--controller", "mpc", "--sim", "mujoco"],
        "pd-drive": ["mpc", "drive", "--controller", "pd", "--sim", "mujoco"],
        "mpc-jump": ["mpc", "jump", "--controller", "mpc", "--sim", "mujoco"],
        "track-jump": ["mpc", "jump", "--controller", "track", "--sim", "mujoco"],
        "sweep-noise": ["sweep", "noise", "--controllers", "mpc,pd", "--trials", str(trials)],
        "sweep-terrain": ["sweep", "terrain", "--controllers", "mpc,pd", "--trials", str(trials)],
    }


def _row(part: str, status: int, seconds: float, summary: dict | None) -> str:
    if summary is None:
        return f"| {part} | exit {status} | {seconds:.0f} | (no summary) |"
    keys = ("converged", "status", "cost", "max_violation", "horizon_s", "defect_max",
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
    for part, cmd in _commands(args.out, trials, args.quick).items():
        if part in args.skip:
            continue
        folder = args.out / part
        full = [sys.executable, "-m", "vlwip_jax.cli", *cmd, "--out", str(folder)]
        if args.quick and not part.startswith("sweep"):
            full.append("--no-gif")
        print(f"[reproduce] {part}: {' '.join(cmd)}", flush=True)
        start = time.perf_counter()
        status = subprocess.call(full)
        seconds = time.perf_counter() - start
        path = folder / "summary.json"
        summary = json.loads(path.read_text()) if path.exists() else None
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
    sys.exit(run())
