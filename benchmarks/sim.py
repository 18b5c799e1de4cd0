"""Simulator throughput: physics steps per second at batch 1, 64 and 1024.

Closed loop (the paper's PD balancing at 1 m/s) in the complementarity-free
contact model, ``vmap`` over initial pitches, one ``jit`` per batch size.
Reports the compile time (first call) and the median of repeated calls after
it, for flat ground and for a Perlin terrain (a different seed per trajectory,
the terrains passed as data). Appends a section to ``docs/benchmarks.md``.

    python benchmarks/sim.py [--steps 1000] [--repeats 3] [--dtype float64]
"""

from __future__ import annotations

import argparse
import datetime
import functools
import os
import pathlib
import platform
import statistics
import time

import jax
import jax.numpy as jnp

from vlwip_jax import default_params, terrain
from vlwip_jax.control import pd_control, speed_reference
from vlwip_jax.sim import SimConfig, rollout_policy
from vlwip_jax.tasks import PDGains

DOC = pathlib.Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"


def balance(params, state, t):
    desired, feedforward = speed_reference(params, t, 1.0)
    return pd_control(PDGains(), desired, feedforward, state)


def make_batch_run(params, steps, kind):
    policy = functools.partial(balance, params)

    def one(theta0, key):
        ground = terrain.perlin(key, 0.1) if kind == "perlin" else terrain.flat()
        s0 = jnp.zeros(10).at[1].set(params.R_w).at[3].set(params.l_nominal).at[4].set(theta0)
        return rollout_policy(params, ground, s0, policy, steps, SimConfig(dt=1e-3)).states[-1]

    return jax.jit(jax.vmap(one))


def measure(batch, steps, repeats, kind, dtype):
    params = default_params()
    run = make_batch_run(params, steps, kind)
    theta0 = jnp.linspace(-0.1, 0.1, batch).astype(dtype)
    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    t0 = time.perf_counter()
    jax.block_until_ready(run(theta0, keys))
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(run(theta0, keys))
        times.append(time.perf_counter() - t0)
    assert bool(jnp.all(jnp.isfinite(out)))
    median = statistics.median(times)
    return compile_s, median, batch * steps / median


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--batches", default="1,64,1024")
    ap.add_argument("--dtype", choices=["float32", "float64"], default="float64")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    dtype = jnp.dtype(args.dtype)
    rows = []
    for kind in ("flat", "perlin"):
        for batch in [int(b) for b in args.batches.split(",")]:
            compile_s, median, sps = measure(batch, args.steps, args.repeats, kind, dtype)
            rows.append((kind, batch, compile_s, median, sps))
            print(f"{kind:6s} batch {batch:5d}: compile {compile_s:6.1f} s, "
                  f"run {median:7.3f} s, {sps:12,.0f} steps/s", flush=True)
    if args.no_write:
        return
    cmd = "python benchmarks/sim.py " + " ".join(
        f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if k != "no_write")
    lines = [
        f"\n## Simulator throughput ({datetime.date.today()}, {args.dtype})\n",
        f"Command: `{cmd}`  ",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, {platform.processor() or 'cpu'}, "
        f"jax {jax.__version__} on {jax.default_backend()}; closed loop (PD), {args.steps} steps "
        f"of 1 ms per trajectory, median of {args.repeats} runs after compilation;\n"
        "steps/s = batch x steps / run time.\n",
        "| terrain | batch | compile [s] | run [s] | steps/s |",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    lines += [f"| {k} | {b} | {c:.1f} | {m:.3f} | {s:,.0f} |" for k, b, c, m, s in rows]
    DOC.parent.mkdir(exist_ok=True)
    if not DOC.exists():
        DOC.write_text("# Benchmarks\n\nEach section says the command and the machine that made it.\n")
    with DOC.open("a") as f:
        f.write("\n".join(lines) + "\n")
    print(f"appended to {DOC}")


if __name__ == "__main__":
    main()
