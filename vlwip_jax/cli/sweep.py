"""``vlwip sweep``: the paper's robustness sweeps, T4 sensor noise and T5
rough terrain (:mod:`vlwip_jax.experiments.sweeps`)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from vlwip_jax.cli import common
from vlwip_jax.experiments import sweeps
from vlwip_jax.tasks import NoiseSweep, TerrainSweep

DEFAULT_OUT = "out/sweep-{kind}"


def add(subparsers) -> None:
    noise, rough = NoiseSweep(), TerrainSweep()
    p = subparsers.add_parser(
        "sweep",
        help="robustness sweeps: T4 sensor noise, T5 rough terrain (paper Sec. VI)",
        description="Closed-loop robustness sweeps in the MuJoCo simulator "
        "(vlwip_jax.experiments.sweeps): 'noise' (T4: T1 with Gaussian observation noise "
        f"sigma in {list(noise.sigmas)}) and 'terrain' (T5: drive at {rough.target_speed:g} m/s "
        f"over Perlin terrain of height H in {list(rough.heights)} m). Writes OUT/results.csv "
        "(one row per episode), OUT/summary.json (mean, std, n per controller and level; wall "
        "time, episodes/s, backend) and the figures (PNG). Finished chunks are kept: rerunning "
        "with the same arguments resumes.",
    )
    p.add_argument("kind", choices=sweeps.KINDS, help="which sweep")
    p.add_argument("--controllers", type=common.name_list, default=["pd"], metavar="NAMES",
                   help="comma-separated controllers: pd, mpc, pd-kf (the PD on the MPC's "
                   "Kalman estimate) (default: pd)")
    p.add_argument("--trials", type=int, default=None,
                   help=f"episodes per level (default: {noise.trials})")
    p.add_argument("--levels", type=common.float_list, default=None, metavar="VALUES",
                   help="comma-separated sigmas (noise) or heights H [m] (terrain); default: "
                   "the task's")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of trial 0; trial j uses seed+j (default: 0)")
    p.add_argument("--episode", type=common.positive, default=None,
                   help=f"episode length [s] (default: {noise.episode:g})")
    p.add_argument("--physics", choices=("auto", "rollout", "mjx"), default="auto",
                   help="C MuJoCo via mujoco.rollout, or MJX; auto: rollout on a CPU, mjx on an "
                   "accelerator")
    p.add_argument("--chunk-size", type=int, default=None,
                   help=f"episodes per chunk (written as it finishes; default: "
                   f"{sweeps.DEFAULT_CHUNK})")
    p.add_argument("--fall-angle", type=common.positive,
                   default=float(np.degrees(rough.fall_angle)),
                   metavar="DEG", help="|theta| [deg] that ends an episode (default: "
                   f"{np.degrees(rough.fall_angle):g})")
    p.add_argument("--threads", type=int, default=None,
                   help="mujoco.rollout threads (default: all cores)")
    p.add_argument("--fresh", action="store_true", help="discard finished chunks in --out")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--tuned", type=Path, default=None, metavar="DIR",
                   help="output folder of `vlwip tune pd` (for controller pd-tuned) or "
                   "`vlwip tune mpc` (for mpc-tuned)")
    p.add_argument("--out", type=Path, default=None,
                   help=f"output folder (default: {DEFAULT_OUT})")
    common.add_params_option(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``vlwip sweep``; returns the exit status (0 done, 2 bad input)."""
    params = common.params_from(args)
    if args.threads is not None and args.threads < 1:
        raise common.UsageError(f"--threads must be positive, got {args.threads}")
    out = args.out if args.out is not None else Path(DEFAULT_OUT.format(kind=args.kind))
    config = sweeps.make_config(
        args.kind, levels=args.levels, trials=args.trials, seed=args.seed,
        episode=args.episode, physics=args.physics, chunk_size=args.chunk_size,
        fall_angle=float(np.radians(args.fall_angle)), params=params)
    common.progress(f"sweep {args.kind}: controllers {','.join(args.controllers)}, levels "
                    f"{list(config.levels)}, {config.trials} trials, {config.episode:g} s "
                    f"episodes, physics {config.physics}, out {out}")
    summary = sweeps.run_sweep(config, args.controllers, out, nthread=args.threads,
                               fresh=args.fresh, figures=not args.no_figures,
                               tuned=args.tuned)
    rate = summary["episodes_per_s"]
    common.progress(f"wrote {out / 'results.csv'} and {out / 'summary.json'}: "
                    f"{summary['episodes_run']} episodes in {summary['wall_time_s']:.1f} s"
                    + (f" ({rate:.2f} episodes/s)" if rate else ""))
    return common.EXIT_OK
