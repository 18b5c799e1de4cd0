"""Would the reading gate change the sweeps? The T4 / T5 sweep controllers
raw and behind :func:`vlwip_jax.control.gating.gated`, on the same episodes
(a few trials per level, C MuJoCo rollout, the batched loop of
``vlwip sweep``): rejected readings per episode, the largest change of each
metric, and the wall time of each run (its compilation included).

    PYTHONPATH=. python scripts/sweep_gate_check.py noise --controllers pd mpc pd-kf
    PYTHONPATH=. python scripts/sweep_gate_check.py terrain --controllers pd mpc

The gate's settings for a sweep (:func:`sweep_gate_settings`): its noise
allowance from the largest sigma (the gate's tolerances are static, a
sweep's sigma is per episode), for T5 the highest terrain as
``ground_top`` and any slope (``ground_slope = pi/2``: the Perlin terrain's
steepest slopes are not bounded here).
Results in ``docs/reliability.md``.
"""

from __future__ import annotations

import argparse
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from vlwip_jax.control.gating import GateSettings, gated, reading_gate  # noqa: E402
from vlwip_jax.experiments import sweeps as sw  # noqa: E402
from vlwip_jax.sim import batched as bt  # noqa: E402


def sweep_gate_settings(config: sw.SweepConfig) -> GateSettings:
    """The gate for a sweep's episodes (see the module docstring)."""
    if config.kind == "noise":
        return GateSettings(noise_std=max(config.levels))
    return GateSettings(ground_top=max(config.levels), ground_slope=float(np.pi / 2))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("kind", choices=sw.KINDS)
    ap.add_argument("--controllers", nargs="+", default=["pd", "mpc"], choices=sw.CONTROLLERS)
    ap.add_argument("--trials", type=int, default=2)
    args = ap.parse_args(argv)
    config = sw.make_config(args.kind, trials=args.trials, physics="rollout")
    plan = sw.drive_plan(config.params) if args.kind == "noise" else None
    model = sw.scene_for(config)
    n = len(config.levels)
    level = np.repeat(np.arange(n), args.trials)
    episodes = sw.episodes_for(config, level, np.tile(np.arange(args.trials), n))
    gate = reading_gate(config.params, sweep_gate_settings(config))
    print(f"{args.kind}: levels {list(config.levels)}, {args.trials} trials each", flush=True)
    for name in args.controllers:
        raw = sw.make_controller(name, config, plan)
        metrics = {}
        for label, ctrl in (("raw", raw), ("gated", gated(raw, gate))):
            loop_cfg = bt.LoopConfig.for_model(model, ctrl, config.episode, config.fall_angle)
            loop = bt.RolloutLoop(ctrl, model, loop_cfg)
            tic = time.perf_counter()
            try:
                outcome = jax.tree.map(np.asarray, loop.run(episodes))
            finally:
                loop.close()
            wall = time.perf_counter() - tic
            metrics[label] = sw.metrics_from(config, outcome, np.asarray(episodes.state0),
                                             loop_cfg.period)
            print(f"  {name} {label}: {wall:.0f} s; rejected per episode "
                  f"{outcome.rejected.tolist()}; terminated {int(outcome.terminated.sum())}",
                  flush=True)
        for metric, raw_values in metrics["raw"].items():
            change = np.abs(metrics["gated"][metric] - raw_values)
            worst = int(np.argmax(change))
            print(f"  {name} {metric}: largest |gated - raw| {change.max():.3g} (level "
                  f"{config.levels[level[worst]]}); mean per level raw "
                  f"{[round(float(raw_values[level == i].mean()), 4) for i in range(n)]}, gated "
                  f"{[round(float(metrics['gated'][metric][level == i].mean()), 4) for i in range(n)]}",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
