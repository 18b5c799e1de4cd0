"""Where one T1 MPC step's time goes: the jitted pieces of a step, timed apart.

On one pinned core with one XLA thread (set before JAX is imported), at the
T1 MPC's default grid (``MPCSettings().intervals`` graded knots over 3 s),
warm-started from the converged T1 plan:

* the dispatch of a jitted call that takes and returns the MPC state and
  does nothing, with the state as its pytree and as the one flat vector the
  C MuJoCo loop passes (``vlwip_jax.controller.flat_controller``);
* the pieces of a step, each run ``--inner`` times inside one jitted loop
  (so that the dispatch, timed above, is not counted in every piece): the
  warm start's re-sampling and the pieces of one AL-iLQR iteration
  (``vlwip_jax.ocp.realtime``): rollout, objective and constraint values,
  Jacobians, quadratisation, Riccati recursion (with the closed-form box QP),
  one forward pass, the line search (the forward passes of every step size,
  in parallel);
* whole steps as the loop calls them (flat state): one fixed iteration, and
  the default (iterations to the tolerance).

Medians of ``--repeats`` calls. Replaces its own section of ``docs/benchmarks.md``.

    python benchmarks/mpc_profile.py [--intervals N] [--repeats 500] [--inner 200] [--no-doc]
"""

from __future__ import annotations

import os

from _common import cpu_model, load_average, pin_one_core, write_section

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
from vlwip_jax.controller import flat_controller  # noqa: E402
from vlwip_jax.control.mpc_engine import graded_knots, resample  # noqa: E402
from vlwip_jax.ocp.realtime import with_rti  # noqa: E402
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


def inner_us(piece, *, inner: int, repeats: int) -> float:
    """Median time [us] of ``piece(eps)`` inside a jitted loop of ``inner``
    calls, minus the empty loop's: the dispatch of one call is not counted.
    ``eps`` (a tiny multiple of the loop counter) perturbs the piece's
    inputs so that XLA cannot hoist it out of the loop."""

    def looped(fn):
        def run(eps):
            def body(i, acc):
                leaves = jax.tree_util.tree_leaves(fn(eps * i))
                return acc + 1e-30 * sum(jnp.sum(leaf) for leaf in leaves)
            return jax.lax.fori_loop(0, inner, body, jnp.zeros(()))
        return run

    eps = jnp.asarray(1e-12)
    empty = median_us(looped(lambda e: e), eps, repeats=repeats)
    return (median_us(looped(piece), eps, repeats=repeats) - empty) / inner


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--intervals", type=int, default=MPCSettings().intervals)
    ap.add_argument("--repeats", type=int, default=500)
    ap.add_argument("--inner", type=int, default=200)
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
    r, nin = args.repeats, args.inner
    loop_r = max(5, r // 20)
    flat = flat_controller(c, state)

    def piece(fn):
        return inner_us(fn, inner=nin, repeats=loop_r)

    rows = [
        (f"dispatch (jitted no-op on the MPC state, {len(jax.tree_util.tree_leaves(state))} "
         "leaves)", median_us(lambda s, o, t: (s, o[:2]), state, obs, t, repeats=r)),
        ("dispatch (the same state as one flat vector, as the C MuJoCo loop passes it)",
         median_us(lambda s, o, t: (s, o[:2]), flat.state, obs, t, repeats=r)),
        ("warm start: re-sample the plan at the new knots",
         piece(lambda e: resample(plan, plan.t + t + e, hold, plan.K[-1]))),
        ("rollout", piece(lambda e: rollout(dyn, x0 + e, U, adata))),
        ("objective and constraint values (merit, violation)",
         piece(lambda e: (trajectory_cost(problem.stage_cost, problem.terminal_cost, X + e, U,
                                          data),
                          al.constraint_values(problem, X + e, U, data)))),
        ("Jacobians (linearise the dynamics)", piece(lambda e: linearize(dyn, X + e, U, adata))),
        ("quadratise (cost + Gauss-Newton constraint terms)",
         piece(lambda e: quad_fn(X + e, U, adata))),
        ("Riccati recursion (closed-form box QP)",
         piece(lambda e: riccati_recursion(lin, quad._replace(lu=quad.lu + e), lo - U, hi - U,
                                           0.0, box_qp_enumerate))),
        ("one forward pass", piece(lambda e: forward_pass(dyn, x0 + e, X, U, K, kff, 1.0, lo,
                                                          hi, adata))),
        (f"line search ({len(DEFAULT_ALPHAS)} forward passes, vmapped)",
         piece(lambda e: jax.vmap(lambda a: forward_pass(dyn, x0 + e, X, U, K, kff, a, lo, hi,
                                                         adata))(alphas))),
    ]
    fixed = mpc_controller("drive", P, period=0.01, drive_task=task,
                           settings=with_rti(settings, tolerance=None, iterations=1))
    fixed_flat = flat_controller(fixed, fixed.init(obs))
    step_1 = median_us(fixed_flat.step, fixed_flat.state, obs, t, repeats=r)
    step_d = median_us(flat.step, flat.state, obs, t, repeats=r)
    rows += [("whole step, 1 fixed iteration (flat state)", step_1),
             (f"whole step, default (to {settings.rti.tolerance:g}, at most {settings.rti.iterations}; "
              "1 here; flat state)", step_d)]
    for name, us in rows:
        print(f"{us:8.1f} us  {name}")
    if args.no_doc:
        return
    cmd = f"python benchmarks/mpc_profile.py --intervals {N} --repeats {r} --inner {nin}"
    load = load_average()
    lines = [BEGIN, f"## Where a T1 MPC step's time goes ({datetime.date.today()}, float64)", "",
             f"Command: `{cmd}`  ",
             f"Machine: {platform.machine()}, {os.cpu_count()} cores, {cpu_model()}, pinned to core 0 with one "
             f"XLA thread, jax {jax.__version__} on {jax.default_backend()}; load average "
             f"{load}.", "",
             f"T1 MPC at its default grid ({N} knots graded {settings.grading:g} over 3 s), "
             "warm-started from the converged plan. Dispatch and whole steps: medians of "
             "single jitted calls; the pieces: medians inside a jitted loop (no dispatch).", "",
             "| piece | median [us] |", "| --- | ---: |"]
    lines += [f"| {name} | {us:.1f} |" for name, us in rows]
    lines += ["", END]
    write_section(BEGIN, END, "\n".join(lines))

if __name__ == "__main__":
    main()
