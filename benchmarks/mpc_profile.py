"""Where one T1 MPC step's time goes: the jitted pieces of a step, timed apart.

On one pinned core with one XLA thread (set before JAX is imported), at the
T1 MPC's default grid (``MPCSettings().intervals`` graded knots over 3 s),
warm-started from the converged T1 plan: the dispatch of a jitted call that
takes and returns the MPC state and does nothing, the warm start's
re-sampling, the Kalman update of the step, and the pieces of one AL-iLQR
iteration (``vlwip_jax.ocp.realtime``): rollout, merit, Jacobians,
quadratisation, Riccati recursion (with the closed-form box QP), the line
search (the forward passes of every step size, in parallel), the constraint
values; then whole steps: one fixed iteration, and the default (iterations
to the tolerance). Medians of ``--repeats`` calls. Replaces its own section
of ``docs/benchmarks.md``.

    python benchmarks/mpc_profile.py [--intervals N] [--repeats 500] [--no-doc]
"""

from __future__ import annotations

import os

from _common import load_average, pin_one_core, write_section

pin_one_core()

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import datetime  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

jax.config.update("jax_enable_x64", True)

from vlwip_jax.control.mpc import MPCSettings, mpc_controller  # noqa: E402
from vlwip_jax.control.mpc_engine import graded_knots, resample  # noqa: E402
from vlwip_jax.model.params import default_params  # noqa: E402
from vlwip_jax.ocp import augmented_lagrangian as al  # noqa: E402
from vlwip_jax.ocp.box_qp import box_qp_enumerate  # noqa: E402
from vlwip_jax.ocp.ilqr import forward_pass, linearize, rollout, trajectory_cost  # noqa: E402
from vlwip_jax.ocp.lqr import riccati_recursion  # noqa: E402
from vlwip_jax.ocp.problem import control_limits  # noqa: E402
from vlwip_jax.ocp.realtime import DEFAULT_ALPHAS  # noqa: E402
from vlwip_jax.tasks import DriveTask  # noqa: E402
from vlwip_jax.tasks.drive import drive_data, fast_drive_problem  # noqa: E402

BEGIN, END = "<!-- mpc-profile:begin -->", "<!-- mpc-profile:end -->"


def median_us(fn, *args, repeats: int) -> float:
    """Median wall time [us] of ``fn(*args)`` (jitted, compiled first)."""
    f = jax.jit(fn)
    jax.block_until_ready(f(*args))
    ts = np.empty(repeats)
    for i in range(repeats):
        tic = time.perf_counter()
        jax.block_until_ready(f(*args))
        ts[i] = time.perf_counter() - tic
    return 1e6 * float(np.median(ts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--intervals", type=int, default=MPCSettings().intervals)
    ap.add_argument("--repeats", type=int, default=500)
    ap.add_argument("--no-doc", action="store_true")
    args = ap.parse_args()
    P, task = default_params(), DriveTask()
    settings = dataclasses.replace(MPCSettings(), intervals=args.intervals)
    N = settings.intervals
    c = mpc_controller("drive", P, period=0.01, settings=settings, drive_task=task)
    obs = jnp.asarray(task.start_state(P))
    state = c.init(obs)
    t = jnp.asarray(0.01)
    plan = state.plan
    problem = fast_drive_problem(N)
    knots = graded_knots(jnp.asarray(0.0), jnp.asarray(task.horizon), N, settings.grading)
    data = drive_data(P, task)._replace(dt=jnp.diff(knots))
    aug = al.augmented_problem(problem)
    dyn, quad_fn = aug.dynamics, aug.quadratize
    adata = (data, plan.multipliers, plan.penalties)
    X, U, x0 = plan.X, plan.U, plan.X[0]
    lo, hi = control_limits(problem, data, X.dtype)
    lin = jax.jit(lambda X, U: linearize(dyn, X, U, adata))(X, U)
    quad = jax.jit(lambda X, U: quad_fn(X, U, adata))(X, U)
    K, kff = plan.K, jnp.zeros_like(U)
    alphas = jnp.asarray(DEFAULT_ALPHAS)
    hold = jnp.asarray([0.0, float(P.m_b) * float(P.g)])
    r = args.repeats
    rows = [
        ("dispatch (jitted no-op on the MPC state)",
         median_us(lambda s, o, t: (s, o[:2]), state, obs, t, repeats=r)),
        ("warm start: re-sample the plan at the new knots",
         median_us(lambda p, t: resample(p, p.t + t, hold, p.K[-1]), plan, t, repeats=r)),
        ("rollout", median_us(lambda U: rollout(dyn, x0, U, adata), U, repeats=r)),
        ("merit (augmented Lagrangian)",
         median_us(lambda X, U: trajectory_cost(aug.stage_cost, aug.terminal_cost, X, U,
                                                adata), X, U, repeats=r)),
        ("Jacobians (linearise the dynamics)",
         median_us(lambda X, U: linearize(dyn, X, U, adata), X, U, repeats=r)),
        ("quadratise (cost + Gauss-Newton constraint terms)",
         median_us(lambda X, U: quad_fn(X, U, adata), X, U, repeats=r)),
        ("Riccati recursion (closed-form box QP)",
         median_us(lambda lin, quad, U: riccati_recursion(lin, quad, lo - U, hi - U, 0.0,
                                                          box_qp_enumerate),
                   lin, quad, U, repeats=r)),
        (f"line search ({len(DEFAULT_ALPHAS)} forward passes, vmapped)",
         median_us(lambda X, U: jax.vmap(lambda a: forward_pass(dyn, x0, X, U, K, kff, a, lo,
                                                                hi, adata))(alphas),
                   X, U, repeats=r)),
        ("constraint values", median_us(lambda X, U: al.constraint_values(problem, X, U, data),
                                        X, U, repeats=r)),
    ]
    fixed = mpc_controller("drive", P, period=0.01, drive_task=task,
                           settings=dataclasses.replace(settings, tolerance=None, iterations=1))
    fixed_state = fixed.init(obs)
    step_1 = median_us(fixed.step, fixed_state, obs, t, repeats=r)
    step_d = median_us(c.step, state, obs, t, repeats=r)
    rows += [("whole step, 1 fixed iteration", step_1),
             (f"whole step, default (to {settings.tolerance:g}, at most {settings.iterations}; "
              "1 here)", step_d)]
    for name, us in rows:
        print(f"{us:8.1f} us  {name}")
    if args.no_doc:
        return
    cmd = f"python benchmarks/mpc_profile.py --intervals {N} --repeats {r}"
    load = load_average()
    lines = [BEGIN, f"## Where a T1 MPC step's time goes ({datetime.date.today()}, float64)", "",
             f"Command: `{cmd}`  ",
             f"Machine: {platform.machine()}, {os.cpu_count()} cores, pinned to core 0 with one "
             f"XLA thread, jax {jax.__version__} on {jax.default_backend()}; load average "
             f"{load}.", "",
             f"T1 MPC at its default grid ({N} knots graded {settings.grading:g} over 3 s), "
             "warm-started from the converged plan; medians of the jitted pieces of a step.", "",
             "| piece | median [us] |", "| --- | ---: |"]
    lines += [f"| {name} | {us:.1f} |" for name, us in rows]
    lines += ["", END]
    write_section(BEGIN, END, "\n".join(lines))

if __name__ == "__main__":
    main()
