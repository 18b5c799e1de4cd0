"""Wall time of the paper-scale robustness sweeps (T4 noise, T5 terrain; MPC and PD).

For each physics path (``rollout``: C MuJoCo via ``mujoco.rollout`` with the
batched controller jitted per control step; ``mjx``: the whole closed loop as
one compiled MJX program) it runs ``vlwip_jax.experiments.sweeps.run_sweep``
with ``--trials`` trials x the task's 5 levels and reports wall time (solve of
the T1 plan and compilation included, and without them) and episodes/s.
Baseline: a plain Python loop over C MuJoCo (``mj_step`` per physics step, the
jitted single-episode controller per control step) on ``--baseline-episodes``
episodes per sweep, scaled to the sweep's episode count.

MJX on a CPU is slow (about 10x below C MuJoCo per physics step), so ``--mjx-trials``
(default 2) runs one reduced MJX batch (timed twice: compile and run apart)
and its paper-scale time is extrapolated (said so in the table).

Writes (replaces) its own section ``## Robustness sweeps`` of ``docs/benchmarks.md``.

    python benchmarks/sweep.py [--trials 20] [--paths rollout,mjx] [--mjx-trials 2] \
        [--controllers pd,mpc]
"""

from __future__ import annotations

import argparse
import datetime
import os
import pathlib
import platform
import shutil
import sys
import tempfile
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from vlwip_jax.experiments import sweeps as sw  # noqa: E402
from vlwip_jax.sim import batched as bt  # noqa: E402
from vlwip_jax.sim import mujoco_model as mm  # noqa: E402

DOC = pathlib.Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"
SECTION = "## Robustness sweeps"


def python_loop(config, controller, episodes: bt.Episodes, model) -> float:
    """Seconds per episode of a plain Python loop over C MuJoCo (same episodes,
    same noise, same controller: jitted per step, unbatched; a controller
    with ``sense`` gets every reading in between, as in the sweeps)."""
    cfg = bt.LoopConfig.for_model(model, controller, config.episode, config.fall_angle)
    sub, dt = cfg.substeps, cfg.timestep
    init = jax.jit(lambda seed, sigma, s: controller.init(bt.observe(seed, 0, sigma, s)))
    step = jax.jit(lambda c, seed, sigma, k, s: controller.step(
        c, bt.observe(seed, k * sub, sigma, s), k * controller.period)[:2])
    sense = None if controller.sense is None else jax.jit(
        lambda c, seed, sigma, j, s: controller.sense(c, bt.observe(seed, j, sigma, s), j * dt))
    start = time.perf_counter()
    warm = True
    for i in range(episodes.size):
        m = model
        if episodes.hfield is not None:
            m = bt._with_hfield(model, episodes.hfield[i])
        d = mujoco.MjData(m)
        s0 = np.asarray(episodes.state0[i])
        mm.state_from_template(m, d, s0, forward=False)
        seed, sigma = np.uint32(episodes.seed[i]), float(episodes.sigma[i])
        c = init(seed, sigma, jnp.asarray(s0))
        for k in range(cfg.steps):
            s = mm.qpos_to_state(m, d)
            if abs(s[4]) > cfg.fall_angle:
                break
            c, u = step(c, seed, sigma, k, jnp.asarray(s))
            d.ctrl[:] = np.asarray(u)
            for i in range(1, sub + 1):
                mujoco.mj_step(m, d)
                if sense is not None and i < sub:
                    c = sense(c, seed, sigma, k * sub + i, jnp.asarray(mm.qpos_to_state(m, d)))
        if warm:  # exclude the first episode's compilation
            start, warm = time.perf_counter(), False
    n = episodes.size - 1
    return (time.perf_counter() - start) / max(n, 1)


def run(kind: str, physics: str, trials: int, root: pathlib.Path, chunk: int | None,
        controllers: list[str]) -> dict:
    config = sw.make_config(kind, trials=trials, physics=physics, chunk_size=chunk)
    out = root / f"{kind}-{physics}-{trials}"
    if kind == "noise":  # the T1 plan once, shared (its solve is timed separately)
        src = root / "plan_t1.npz"
        t0 = time.perf_counter()
        sw.drive_plan(config.params, cache=src)
        plan_s = time.perf_counter() - t0
        out.mkdir(parents=True, exist_ok=True)
        shutil.copy(src, out / "plan_t1.npz")
    else:
        plan_s = 0.0
    t0 = time.perf_counter()
    summary = sw.run_sweep(config, controllers, out, fresh=True, figures=False)
    wall = time.perf_counter() - t0
    return dict(kind=kind, physics=physics, trials=trials, episodes=summary["episodes_run"],
                wall=wall, plan=plan_s, rate=summary["episodes_per_s"], summary=summary,
                config=config)


def mjx_direct(kind: str, trials: int, root: pathlib.Path, controller: str,
               repeat: bool = True) -> dict:
    """MJX on one batch of ``5 * trials`` episodes of ``controller``: first call
    (compile + run) and, with ``repeat``, a second call (run) timed apart;
    without it the one call's wall time (compilation included) is all.
    Returns the timings and the per-level means of the sweep's first metric."""
    config = sw.make_config(kind, trials=trials, physics="mjx", chunk_size=5 * trials)
    plan = sw.drive_plan(config.params, cache=root / "plan_t1.npz") if kind == "noise" else None
    ctrl = sw.make_controller(controller, config, plan)
    model = sw.scene_for(config)
    with jax.enable_x64(True):
        lc = bt.LoopConfig.for_model(model, ctrl, config.episode, config.fall_angle)
        run = bt.mjx_closed_loop(ctrl, model, lc)
        li, tr = sw._chunks(config)[0]
        eps = sw.episodes_for(config, li, tr)
        t0 = time.perf_counter()
        out = run(eps)
        first = time.perf_counter() - t0
        second = None
        if repeat:
            t0 = time.perf_counter()
            out = run(eps)
            second = time.perf_counter() - t0
    metric = sw.METRICS[kind][0]
    values = sw.metrics_from(config, out, eps.state0, ctrl.period)[metric]
    levels = np.asarray(config.levels)[li]
    means = {float(v): (float(np.mean(values[levels == v])), int(np.sum(out.terminated[levels == v])))
             for v in config.levels}
    return dict(kind=kind, physics="mjx", controller=controller, trials=trials,
                episodes=eps.size, wall=first,
                compile=None if second is None else max(first - second, 0.0),
                run=first if second is None else second, plan=0.0,
                rate=eps.size / (first if second is None else second),
                fell=int(np.sum(out.terminated)), means=means, metric=metric)


def _level_key(row: dict, level: float) -> str:
    """The key of ``level`` in a rollout summary's results (written as str(float))."""
    keys = list(row["summary"]["results"][next(iter(row["summary"]["results"]))])
    return min(keys, key=lambda k: abs(float(k) - level))


def write_section(text: str) -> None:
    doc = DOC.read_text() if DOC.exists() else "# Benchmarks\n"
    parts = doc.split("\n## ")
    head, sections = parts[0], ["## " + p for p in parts[1:]]
    # drop the old section but keep the marker comments that close it (another
    # benchmark's "<!-- ...:begin -->" may sit at its end)
    kept = []
    for s in sections:
        if s.startswith(SECTION):
            tail = [ln for ln in s.rstrip("\n").split("\n") if ln.startswith("<!--")]
            if tail and kept:
                kept[-1] = kept[-1].rstrip("\n") + "\n\n" + "\n".join(tail) + "\n"
            continue
        kept.append(s)
    sections = kept
    doc = "\n".join([head.rstrip("\n") + "\n"] + [s.rstrip("\n") + "\n" for s in sections]
                    + [text.rstrip("\n") + "\n"])
    DOC.write_text(doc)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--paths", default="rollout,mjx")
    ap.add_argument("--mjx-trials", type=int, default=2)
    ap.add_argument("--chunk", type=int, default=None, help="episodes per chunk (default: sweeps.DEFAULT_CHUNK)")
    ap.add_argument("--baseline-episodes", type=int, default=5)
    ap.add_argument("--controllers", default="pd,mpc", help="comma-separated: pd, mpc")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    controllers = [c for c in args.controllers.split(",") if c]
    paths = [p for p in args.paths.split(",") if p]
    load0 = os.getloadavg()[0]
    root = pathlib.Path(tempfile.mkdtemp(prefix="vlwip-sweep-bench-"))
    rows, baseline = [], {}
    for kind in sw.KINDS:
        for physics in paths:
            if physics == "rollout":  # one run_sweep call for every controller
                r = run(kind, physics, args.trials, root, args.chunk, controllers)
                r["paper_s"] = r["wall"]
                r["compile"] = r["run"] = None
                r["controller"] = ",".join(controllers)
                batch = [r]
            else:
                batch = []
                full = args.mjx_trials == args.trials
                for c in controllers:
                    r = mjx_direct(kind, args.mjx_trials, root, c, repeat=not full)
                    r["paper_s"] = (r["wall"] if full else
                                    r["compile"] + r["run"] * args.trials / args.mjx_trials)
                    batch.append(r)
            for r in batch:
                rows.append(r)
                print(f"{kind} {physics} {r['controller']}: {r['episodes']} episodes in "
                      f"{r['wall']:.1f} s (+ plan {r['plan']:.1f} s), {r['rate']:.2f} "
                      "episodes/s", file=sys.stderr, flush=True)
        # baseline: plain Python loop on a few episodes, one per level in turn
        config = sw.make_config(kind, trials=args.trials, physics="rollout")
        plan = sw.drive_plan(config.params, cache=root / "plan_t1.npz") if kind == "noise" else None
        n = max(2, args.baseline_episodes + 1)
        li = np.concatenate([[0], np.arange(n - 1) % len(config.levels)])  # first: warm-up
        eps = sw.episodes_for(config, li, np.arange(n))
        for c in controllers:
            ctrl = sw.make_controller(c, config, plan)
            with jax.enable_x64(True):
                baseline[kind, c] = python_loop(config, ctrl, eps, sw.scene_for(config))
            print(f"{kind} python loop {c}: {baseline[kind, c]:.2f} s/episode", file=sys.stderr,
                  flush=True)
    n_eps = args.trials * 5
    lines = [
        f"{SECTION} ({datetime.date.today()}, float64, {', '.join(controllers)})\n",
        f"Command: `python benchmarks/sweep.py --trials {args.trials} --paths {args.paths} "
        f"--mjx-trials {args.mjx_trials} --controllers {args.controllers}`  ",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, jax {jax.__version__} on "
        f"{jax.default_backend()}, mujoco {mujoco.__version__}, load average at start "
        f"{load0:.1f} (other processes share the cores); 5 levels x {args.trials} trials, "
        "5 s episodes; PD at every 1 ms physics step, MPC at 100 Hz.",
        "Rollout rows: the whole paper-scale `run_sweep` call for all the controllers "
        "(controller jit, chunk writes), "
        "without the T1 plan solve (column 'plan', T4 only); episodes/s over that wall time. "
        + (f"MJX rows, per controller: the paper-scale batch of {5 * args.trials} episodes "
         "as one compiled call, timed once (compilation included; episodes/s over that "
         "call)." if args.mjx_trials == args.trials else
         f"MJX rows, per controller: one compiled batch of {5 * args.mjx_trials} episodes "
         f"({args.mjx_trials} trials x 5 levels) run twice: compile = first - second call, "
         "episodes/s from the second call; paper scale = compile + run scaled linearly to "
         f"{5 * args.trials} episodes (extrapolated)."),
        "",
        "| sweep | physics | controllers | episodes run | wall [s] | compile [s] | plan [s] "
        "| episodes/s | paper scale [s] |",
        "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        measured = r["physics"] == "rollout" or args.mjx_trials == args.trials
        note = "" if measured else " (extrapolated)"
        comp = "-" if r["compile"] is None else f"{r['compile']:.1f}"
        lines.append(f"| {r['kind']} | {r['physics']} | {r['controller']} | {r['episodes']} | "
                     f"{r['wall']:.1f} | "
                     f"{comp} | {r['plan']:.1f} | {r['rate']:.2f} | {r['paper_s']:.0f}{note} |")
    lines += ["", "Baseline, a plain Python loop over C MuJoCo (`mj_step` per physics step, the jitted "
              f"unbatched controller per control step), {args.baseline_episodes} episodes taking "
              "the levels in turn (terminating at the fall as the sweep does), after compilation:", "",
              "| sweep | controller | loop [s/episode] | loop, paper scale [s] |",
              "| --- | --- | ---: | ---: |"]
    for (kind, c), v in baseline.items():
        lines.append(f"| {kind} | {c} | {v:.2f} | {v * n_eps:.0f} |")
    for kind in sw.KINDS:
        roll = [r for r in rows if r["kind"] == kind and r["physics"] == "rollout"]
        loop = sum(baseline[kind, c] * n_eps for c in controllers)
        if roll:
            lines.append(f"\n{kind}: rollout path {roll[0]['wall']:.0f} s for every controller "
                         f"vs the Python loop's {loop:.0f} s: {loop / roll[0]['wall']:.1f}x.")
    roll_total = sum(r["wall"] + r["plan"] for r in rows if r["physics"] == "rollout")
    if any(r["physics"] == "rollout" for r in rows):
        lines += ["", f"Both paper-scale sweeps on the rollout path (the CPU default), T1 plan "
                  f"included: {roll_total:.0f} s (target: under 300 s)."]
    mjx_rows = [r for r in rows if r["physics"] == "mjx"]
    if mjx_rows:
        lines += ["", f"Per-level means on both physics paths ({args.mjx_trials} MJX trials, "
                  f"{args.trials} rollout trials per level; fallen in brackets):", "",
                  "| sweep | controller | metric | level | rollout | mjx |",
                  "| --- | --- | --- | ---: | ---: | ---: |"]
        for r in mjx_rows:
            roll = next((q for q in rows if q["physics"] == "rollout" and q["kind"] == r["kind"]),
                        None)
            for level, (mean, fell) in r["means"].items():
                ref = "-"
                if roll is not None:
                    v = roll["summary"]["results"][r["controller"]][_level_key(roll, level)]
                    ref = f"{v[r['metric']]['mean']:.3g} ({v['terminated']})"
                lines.append(f"| {r['kind']} | {r['controller']} | {r['metric']} | {level:g} | "
                             f"{ref} | {mean:.3g} ({fell}) |")
    for r in rows:
        if r["physics"] == "rollout":
            for c in controllers:
                res = r["summary"]["results"][c]
                metric = sw.METRICS[r["kind"]][0]
                vals = ", ".join(f"{float(k):g}: {v[metric]['mean']:.3g} +- "
                                 f"{v[metric]['std']:.2g} ({v['terminated']} fell)"
                                 for k, v in res.items())
                lines.append(f"\n{c.upper()} {r['kind']} {metric} (mean +- std per level): "
                             f"{vals}.")
    text = "\n".join(lines) + "\n"
    print(text)
    if not args.no_write:
        write_section(text)
    shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
