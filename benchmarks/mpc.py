"""MPC rate for T1 in closed loop (tasks.md "MPC rate"), beside the paper's.

Rate = 1 / wall time of one MPC step, from the observation to the applied
control (``controller.step`` jitted, ``np.asarray(u)`` and ``data.ctrl`` set),
over a C MuJoCo closed-loop episode of T1 (``vlwip_jax.sim.closed_loop.run_mujoco``;
the simulated robot with the box's inertia), after compilation, on one CPU
core: the script pins itself to core 0 (``os.sched_setaffinity``) and asks XLA
for one CPU thread *before* importing JAX. Replaces its own section of
``docs/benchmarks.md`` (between the markers), leaving the others.

    python benchmarks/mpc.py [--duration 5] [--period 0.01] [--repeats 1] [--no-doc]
"""

from __future__ import annotations

import os

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                           + " --xla_cpu_multi_thread_eigen=false").strip()
if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {0})

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import datetime  # noqa: E402
import pathlib  # noqa: E402
import platform  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

jax.config.update("jax_enable_x64", True)

from vlwip_jax.control.mpc import MPCSettings, mpc_controller  # noqa: E402
from vlwip_jax.params import default_params  # noqa: E402
from vlwip_jax.sim import mujoco_model as mm  # noqa: E402
from vlwip_jax.sim.closed_loop import rate_stats, run_mujoco, summarize  # noqa: E402
from vlwip_jax.tasks import PAPER_MPC_RATE_HZ, DriveTask  # noqa: E402

DOC = pathlib.Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"
BEGIN, END = "<!-- mpc-rate:begin -->", "<!-- mpc-rate:end -->"


def _load() -> str:
    try:
        return f"{os.getloadavg()[0]:.1f}"
    except OSError:
        return "n/a"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=5.0, help="episode [s]")
    ap.add_argument("--period", type=float, default=0.01, help="control period [s]")
    ap.add_argument("--intervals", type=int, default=MPCSettings().intervals)
    ap.add_argument("--iterations", default="1,2",
                    help="comma-separated iLQR iterations per step, one row each")
    ap.add_argument("--repeats", type=int, default=1, help="episodes (rates pooled)")
    ap.add_argument("--no-doc", action="store_true", help="do not touch docs/benchmarks.md")
    args = ap.parse_args()

    P = default_params()
    task = DriveTask()
    model = mm.make_scene(P, "flat")
    paper = PAPER_MPC_RATE_HZ["drive"]
    load_before = _load()
    rows = []
    for iterations in [int(v) for v in args.iterations.split(",")]:
        settings = dataclasses.replace(MPCSettings(), intervals=args.intervals,
                                       iterations=iterations)
        c = mpc_controller("drive", P, period=args.period, settings=settings, drive_task=task)
        times, summaries = [], []
        for _ in range(args.repeats):
            ep = run_mujoco(c, model, task.start_state(P), args.duration)
            times.append(ep.step_time)
            summaries.append(summarize(ep, task.x_goal, "mpc"))
        r = rate_stats(np.concatenate(times))
        s = summaries[-1]
        row = dict(r, iterations=iterations, steps=sum(x["steps"] for x in summaries),
                   fallbacks=sum(x["fallbacks"] for x in summaries),
                   unconverged=sum(x["unconverged"] for x in summaries),
                   goal_error=max(x["goal_error"] for x in summaries),
                   success=all(x["success"] for x in summaries))
        rows.append(row)
        print(f"T1 MPC rate, {iterations} iteration(s)/step: {r['rate_hz_mean']:.0f} +- "
              f"{r['rate_hz_std']:.0f} Hz, p05 {r['rate_hz_p05']:.0f} Hz, median step "
              f"{r['step_ms_median']:.3f} ms; {row['steps']} steps, fallbacks "
              f"{row['fallbacks']}, unconverged {row['unconverged']}; goal error "
              f"{row['goal_error']:.2e}, success {row['success']} "
              f"(paper {paper[0]:.0f} +- {paper[1]:.0f} Hz)")
    if args.no_doc:
        return
    cmd = (f"python benchmarks/mpc.py --duration {args.duration:g} --period {args.period:g} "
           f"--intervals {args.intervals} --iterations {args.iterations} --repeats {args.repeats}")
    table = [
        f"| this (JAX, RTI, {row['iterations']} it/step) | {row['rate_hz_mean']:.0f} | "
        f"{row['rate_hz_std']:.0f} | {row['rate_hz_p05']:.0f} | {row['step_ms_median']:.3f} | "
        f"{row['steps']} | {row['fallbacks']} | {row['unconverged']} | "
        f"{row['goal_error']:.1e} | {row['success']} |" for row in rows]
    section = "\n".join([
        BEGIN,
        f"## MPC rate, T1 closed loop ({datetime.date.today()}, float64)",
        "",
        f"Command: `{cmd}`  ",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, pinned to core 0 with one XLA "
        f"thread, jax {jax.__version__} on {jax.default_backend()}; load average "
        f"{load_before} before / {_load()} after (other processes share the cores).",
        "",
        "Rate = 1 / wall time of one MPC step, observation to applied control, over a C "
        "MuJoCo closed-loop T1 episode (box inertia), after compilation. MPC: "
        f"{args.intervals} knots, shrinking horizon max(3 s - t, 1 s), a fixed number of "
        "real-time AL-iLQR iterations per step (it/step), warm-started (`vlwip_jax.control.mpc`, "
        "`vlwip_jax.ocp.realtime`).",
        "",
        "| | mean [Hz] | std [Hz] | 5th pct [Hz] | median step [ms] | steps | fallbacks "
        "| unconverged | goal error | success |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |",
        *table,
        f"| paper (CasADi + KNITRO, i9-9980HK) | {paper[0]:.0f} | {paper[1]:.0f} | | | | | | | |",
        "",
        "\"unconverged\": steps whose fresh plan violates a constraint by more than 1e-2 "
        "(terminal goal rows in m, rad, m/s) after its fixed iteration budget; they are "
        "applied (a fallback is counted only for non-finite or > 1.0 violations). "
        "Goal error: the largest over the repeats of the final L2 error over "
        "[x - 1, theta, xd, ld, thetad]. A loaded machine shows in the std and the 5th "
        "percentile (steps preempted by other processes). Noise-free episodes: with "
        "observation noise (T4) this MPC is not yet robust, see `vlwip_jax.control.mpc`.",
        END,
    ])
    text = DOC.read_text() if DOC.exists() else "# Benchmarks\n"
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        _, tail = rest.split(END, 1)
        text = head + section + tail
    else:
        text = text.rstrip("\n") + "\n\n" + section + "\n"
    DOC.write_text(text)
    print(f"wrote {DOC}")


if __name__ == "__main__":
    main()
