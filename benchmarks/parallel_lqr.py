"""The LQR backward pass in sequence and in parallel over time, one CPU core.

``vlwip_jax.ocp.lqr.riccati_recursion`` (a ``lax.scan`` of
``riccati_step``, with the unconstrained and the enumerating box QP) against
``vlwip_jax.ocp.parallel_lqr.parallel_lqr`` (an associative scan) on random
well-posed problems of the MPCs' sizes. Median wall time of 300 jitted calls,
interleaved over 5 rounds; the gains of the two agree (printed). The script
asks XLA for one CPU thread before importing JAX.

    taskset -c 0 python benchmarks/parallel_lqr.py [--sizes 40x6x2,80x6x2,100x10x2]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false "
                      "intra_op_parallelism_threads=1")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

jax.config.update("jax_enable_x64", True)

from vlwip_jax.ocp import lqr  # noqa: E402
from vlwip_jax.ocp.box_qp import box_qp_enumerate, unconstrained_qp  # noqa: E402
from vlwip_jax.ocp.lqr import LinearModel, QuadraticModel  # noqa: E402
from vlwip_jax.ocp.parallel_lqr import parallel_lqr  # noqa: E402


def problem(N: int, n: int, m: int, seed: int = 0):
    r = np.random.default_rng(seed)

    def spd(count, d):
        M = r.standard_normal((count, d, d))
        return M @ np.swapaxes(M, 1, 2) + d * np.eye(d)

    lin = LinearModel(jnp.asarray(np.eye(n) + 0.05 * r.standard_normal((N, n, n))),
                      jnp.asarray(0.1 * r.standard_normal((N, n, m))))
    quad = QuadraticModel(*map(jnp.asarray, (
        r.standard_normal((N, n)), r.standard_normal((N, m)), spd(N, n), spd(N, m),
        0.1 * r.standard_normal((N, m, n)), r.standard_normal(n), spd(1, n)[0])))
    return lin, quad


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="40x6x2,80x6x2,100x10x2", help="NxnXm,...")
    args = ap.parse_args(argv)
    print(f"jax {jax.__version__} on {jax.default_backend()}, load {os.getloadavg()}")
    for size in args.sizes.split(","):
        N, n, m = (int(v) for v in size.split("x"))
        lin, quad = problem(N, n, m)
        free = jnp.full((N, m), jnp.inf)
        fns = {
            "sequential, unconstrained": jax.jit(lambda lin, quad: lqr.riccati_recursion(
                lin, quad, -free, free, 0.0, unconstrained_qp)),
            "sequential, box QP": jax.jit(lambda lin, quad: lqr.riccati_recursion(
                lin, quad, -free, free, 0.0, box_qp_enumerate)),
            "parallel (associative scan)": jax.jit(parallel_lqr),
        }
        gap = float(jnp.max(jnp.abs(fns["sequential, unconstrained"](lin, quad).K
                                    - fns["parallel (associative scan)"](lin, quad).K)))
        times = {k: [] for k in fns}
        for _ in range(5):
            for name, f in fns.items():
                jax.block_until_ready(f(lin, quad))
                ts = []
                for _ in range(300):
                    t = time.perf_counter()
                    jax.block_until_ready(f(lin, quad))
                    ts.append(time.perf_counter() - t)
                times[name].append(np.median(ts))
        print(f"N = {N}, n = {n}, m = {m} (gains agree to {gap:.1e}): " + ", ".join(
            f"{k} {1e6 * np.median(v):.0f} us" for k, v in times.items()))


if __name__ == "__main__":
    main()
