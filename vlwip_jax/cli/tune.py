"""``vlwip tune {pd,mpc} --task {terrain,noise} --train-seeds N --steps K --out DIR``.

Tunes the controller's parameters (the PD's six gains, or the T5/T4 MPC's
tracking weights) by gradient descent through closed-loop episodes in the JAX
contact simulator (:mod:`vlwip_jax.tuning.loop`) and writes to ``DIR``:
``params.json`` (tuned parameters beside the defaults), ``history.csv``,
``loss.png``, ``summary.json`` (and ``settings.json``, ``checkpoint.npz``; a
rerun resumes). With ``--validate-seeds N`` every accepted step then runs the
task's sweep in C MuJoCo on N validation seeds (from ``--validate-first-seed``,
clear of the training and test seeds), and ``params.json`` takes the one with
the fewest falls, then the lowest mean metric (``validation.json``;
:mod:`vlwip_jax.experiments.tune_selection`). Test with ``vlwip sweep terrain
--controllers pd,pd-tuned --tuned DIR`` (``mpc,mpc-tuned`` likewise; C MuJoCo,
the sweeps' seeds 0-19). Bad input: a one-line message, exit status 2.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from vlwip_jax.experiments.sweep_store import SweepError
from vlwip_jax.experiments.tune_selection import (VALIDATION_FILE, VALIDATION_FIRST_SEED,
                                                  check_request, validate_tuning)
from vlwip_jax.tuning import outputs
from vlwip_jax.tuning.controllers import PARAMS_FILE
from vlwip_jax.tuning.settings import (CONTROLLER_DEFAULTS, MPC_TASK_DEFAULTS, PLANT_INERTIAS,
                                      TASK_DEFAULTS, TuneSettings, TuningError)

__all__ = ["add", "run", "DEFAULT_OUT"]

DEFAULT_OUT = "out/tune-{controller}-{task}"
PROG = "vlwip tune"


def _levels(text: str):
    try:
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def add(subparsers) -> argparse.ArgumentParser:
    d = TuneSettings()
    p = subparsers.add_parser(
        "tune", help="tune a controller by gradient descent through closed-loop episodes",
        description=__doc__.split("\n\n")[1].replace("\n", " "))
    p.add_argument("controller", help="pd (the six gains) or mpc (the tracking weights)")
    p.add_argument("--task", default=d.task, help=f"terrain (T5) or noise (T4) (default: {d.task})")
    mpc = CONTROLLER_DEFAULTS["mpc"]
    p.add_argument("--train-seeds", type=int, default=None,
                   help=f"training episodes, seeds FIRST.. (default: pd {d.train_seeds}, "
                   f"mpc {mpc['train_seeds']})")
    p.add_argument("--first-seed", type=int, default=d.first_seed,
                   help=f"first training seed (default: {d.first_seed}; the sweeps test on 0-19)")
    p.add_argument("--steps", type=int, default=None,
                   help=f"optimiser steps (default: pd {d.steps}, mpc {mpc['steps']})")
    per_task = ", ".join(f"{k}: {v}" for k, v in TASK_DEFAULTS.items())
    p.add_argument("--episode", type=float, default=None,
                   help=f"training horizon [s] (per-task defaults: {per_task}; mpc "
                   f"terrain: {MPC_TASK_DEFAULTS['terrain']['episode']:g})")
    p.add_argument("--levels", type=_levels, default=None, metavar="VALUES",
                   help="training heights H [m] (terrain) or sigmas (noise), cycled over the "
                   "batch (default: the task's non-zero levels)")
    p.add_argument("--lr", type=float, default=None,
                   help=f"Adam step size, log-ratio units (default: pd {d.learning_rate:g}, "
                   f"mpc {mpc['learning_rate']:g})")
    p.add_argument("--truncate-segments", type=int, default=None, metavar="M",
                   help="truncated backprop every M segments of 0.1 s "
                   "(0: off; default per task)")
    p.add_argument("--episode-clip", type=float, default=None, metavar="NORM",
                   help="clip each episode's gradient to NORM before the batch mean "
                   "(0: off; default per task)")
    p.add_argument("--speed-weight", type=float, default=None, metavar="W",
                   help="terrain: add W * mean (xd - target speed)^2 to the loss (default: "
                   f"{d.speed_weight:g}, the task's loss)")
    p.add_argument("--fall-weight", type=float, default=None, metavar="W",
                   help=f"weight of the time-integrated fall cost (default: {d.fall_weight:g})")
    p.add_argument("--fall-threshold", type=float, default=None, metavar="RAD",
                   help="|theta| [rad] where the smooth fall cost starts; below the fall "
                   f"itself it prices near-falls too (default: {d.fall_threshold:g})")
    p.add_argument("--plant-inertia", choices=PLANT_INERTIAS, default=None,
                   help="the training simulator's body: point (the template's point mass, "
                   "the controllers' model) or box (the C MuJoCo scene's box inertia) "
                   f"(default: {d.plant_inertia})")
    p.add_argument("--check-seeds", type=int, default=None, metavar="N",
                   help="a held-out batch of N episodes in the training simulator, run forward "
                   "at every step: a step that adds falls there beyond a count's noise is "
                   "refused (default: none)")
    p.add_argument("--check-first-seed", type=int, default=None, metavar="S",
                   help=f"its first seed (default: {d.check_first_seed})")
    p.add_argument("--validate-seeds", type=int, default=None, metavar="N",
                   help="after the steps, choose among the accepted steps in C MuJoCo on N "
                   "validation seeds per level (the task's sweep; default: off, the lowest "
                   "training loss)")
    p.add_argument("--validate-first-seed", type=int, default=VALIDATION_FIRST_SEED,
                   metavar="SEED", help="first validation seed (default: "
                   f"{VALIDATION_FIRST_SEED}; must miss the training and test seeds)")
    p.add_argument("--validate-levels", type=_levels, default=None, metavar="VALUES",
                   help="validation levels (default: the sweep's)")
    p.add_argument("--fresh", action="store_true", help="discard a checkpoint in --out")
    p.add_argument("--out", type=Path, default=None, help=f"output folder (default: {DEFAULT_OUT})")
    p.set_defaults(func=run)
    return p


def _settings(args) -> TuneSettings:
    if args.controller not in ("pd", "mpc"):
        raise TuningError(f"controller must be 'pd' or 'mpc', got {args.controller!r}")
    if args.episode is not None and not (math.isfinite(args.episode) and args.episode > 0):
        raise TuningError(f"--episode must be a positive number of seconds, got {args.episode!r}")
    if args.truncate_segments is not None and args.truncate_segments < 0:
        raise TuningError(f"--truncate-segments must be positive (0: off), got {args.truncate_segments}")
    if args.episode_clip is not None and args.episode_clip < 0:
        raise TuningError(f"--episode-clip must be positive (0: off), got {args.episode_clip}")
    settings = TuneSettings.for_task(
        args.task, controller=args.controller, train_seeds=args.train_seeds,
        first_seed=args.first_seed, steps=args.steps, episode=args.episode, levels=args.levels,
        learning_rate=args.lr, truncate_segments=args.truncate_segments,
        episode_clip=args.episode_clip, speed_weight=args.speed_weight,
        fall_weight=args.fall_weight, fall_threshold=args.fall_threshold,
        plant_inertia=args.plant_inertia, check_seeds=args.check_seeds,
        check_first_seed=args.check_first_seed)
    # 0 switches an option off
    import dataclasses

    settings = dataclasses.replace(
        settings, truncate_segments=settings.truncate_segments or None,
        episode_clip=settings.episode_clip or None)
    return settings.validate()


def run(args) -> int:
    """Run ``vlwip tune``; returns the exit status (0 done, 2 bad input)."""
    import jax

    from vlwip_jax.model.params import VLWIPParams
    from vlwip_jax.tuning.loop import tune

    try:
        settings = _settings(args)
        if args.validate_seeds is not None and args.validate_seeds < 1:
            raise TuningError(f"--validate-seeds must be a positive integer, got "
                              f"{args.validate_seeds}")
        if args.validate_seeds is not None:  # seeds and levels refused before the tuning
            check_request(settings, args.validate_first_seed, args.validate_seeds,
                          args.validate_levels)
        out = args.out or Path(DEFAULT_OUT.format(controller=settings.controller, task=settings.task))
        robot = VLWIPParams()
        plan = None
        wall0 = time.perf_counter()
        with jax.enable_x64(True):
            if settings.task == "noise" and settings.controller == "pd":
                from vlwip_jax.experiments.sweeps import drive_plan

                print(f"{PROG}: the T1 plan (cached in {out / 'plan_t1.npz'})", file=sys.stderr,
                      flush=True)
                plan = drive_plan(robot, cache=Path(out) / "plan_t1.npz")
            print(f"{PROG} {settings.controller} --task {settings.task}: {settings.train_seeds} "
                  f"episodes of {settings.episode:g} s (seeds {settings.first_seed}..), levels "
                  f"{list(settings.resolved_levels())}, {settings.steps} steps, out {out}",
                  file=sys.stderr, flush=True)
            result = tune(settings, out, robot, plan, fresh=args.fresh)
        wall = time.perf_counter() - wall0
    except (TuningError, SweepError, OSError) as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    outputs.write_outputs(out, settings, result, wall)
    hist = result.history
    print(f"{PROG}: wrote {out / PARAMS_FILE}, history.csv, loss.png, summary.json: loss "
          f"{hist[0]['loss']:.4g} -> {result.best_loss:.4g} (step {result.best_step}) in "
          f"{wall:.0f} s", file=sys.stderr, flush=True)
    if args.validate_seeds is None:
        return 0
    try:
        v = validate_tuning(out, settings, hist, seeds=args.validate_seeds,
                            first_seed=args.validate_first_seed, levels=args.validate_levels,
                            robot=robot)
    except (SweepError, OSError) as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    c = next(c for c in v["candidates"] if c["step"] == v["chosen_step"])
    print(f"{PROG}: validation chose step {v['chosen_step']} (training's best: step "
          f"{result.best_step}): falls {c['falls']}/{c['episodes']}, mean {v['metric']} "
          f"{c['mean']:.4g}; wrote {out / VALIDATION_FILE}, {out / PARAMS_FILE}",
          file=sys.stderr, flush=True)
    return 0
