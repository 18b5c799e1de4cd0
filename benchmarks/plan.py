"""Planner benchmark: AL-iLQR (this package) on T1, T2 and T3, and the same problems
as direct multiple shooting with CasADi + IPOPT (optional reference extra).

Per task: compile time (first call minus the median solve), median solve time
over ``--repeats`` calls after compilation, iterations, cost and max violation
of our solver; IPOPT's median solve time (solver call only; building the NLP
is reported apart), iterations, cost, max violation and convergence, from the
naive guess (hold still: ``u = [0, m_b g]``, the start state at every knot);
the ratio of the solve times. T2 (swing-up) with the lift-off fixed at the
default plan's 0.5 s; IPOPT's guess there is the start state at every knot
with the controls of our guess (the paper's PD rolled out).

The max violation of both is the one of ``vlwip_jax.ocp.augmented_lagrangian
.max_violation`` on the rollout of the controls through our dynamics (our
``Solution.states`` are such a rollout); for IPOPT, its own NLP infeasibility
(at its knots, dynamics defects included) is given too.

Writes (replaces) its section between ``<!-- plan:begin -->`` and
``<!-- plan:end -->`` of ``docs/benchmarks.md``. Without casadi the reference
columns are skipped with a note.

T3 twice: by continuation (``jump``) and by one multiple-shooting solve
(``jump_ms``, also from the ballistic knots).

T3 also on the closed-form model (``jump_ms_cf``: ``jump_problem(closed_form=True)``, the
same physics to rounding; its violation is measured on the KKT model's rollout).

T2 twice too: ``swingup`` (``solve_swingup``'s default, one multiple-shooting solve
from the naive knots, the walk only if it fails) and ``swingup_cont`` (the walk).

T1 on the closed-form model the planner uses (``fast_drive_problem``); its violation is
measured on the KKT model's rollout. Every solve and the "trace + XLA compile" columns
use the solvers' compile options (``vlwip_jax.ocp.compilation``).

    python benchmarks/plan.py [--repeats 5]
                              [--tasks drive,swingup,swingup_cont,jump,jump_ms,jump_ms_cf]
                              [--no-write]
"""

from __future__ import annotations

import argparse
import datetime
import os
import pathlib
import platform
import statistics
import sys
import time
from _common import cpu_model

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax import lax  # noqa: E402

from vlwip_jax.ocp import augmented_lagrangian as al  # noqa: E402
from vlwip_jax.ocp.compilation import PLANNER_COMPILER_OPTIONS  # noqa: E402
from vlwip_jax import tasks as ot  # noqa: E402
from vlwip_jax.model.params import default_params  # noqa: E402

DOC = pathlib.Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"
BEGIN, END = "<!-- plan:begin -->", "<!-- plan:end -->"

try:
    from vlwip_jax.reference import casadi_ocp as co
except ImportError as exc:  # casadi missing
    co = None
    CASADI_ERROR = str(exc)


def _load() -> str:
    return " / ".join(f"{v:.1f}" for v in os.getloadavg())


def _timed(fn):
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    return out, time.perf_counter() - t0


def _rollout(problem, x0, U, data):
    def step(s, uk):
        u, k = uk
        s1 = problem.dynamics(s, u, k, data)
        return s1, s1
    _, X = lax.scan(step, x0, (U, jnp.arange(U.shape[0], dtype=jnp.int32)))
    return jnp.concatenate([x0[None], X])


_rollout_jit = jax.jit(_rollout, static_argnums=0)


def _violation(problem, x0, U, data) -> float:
    """Max violation on the rollout of ``U`` from ``x0`` (open loop)."""
    U = jnp.asarray(U)
    X = _rollout_jit(problem, jnp.asarray(x0), U, data)
    return float(al.max_violation(problem, X, U, data))


def _knot_violation(problem, X, U, data) -> float:
    """Max violation at the knots ``X`` of a multiple-shooting solution: the
    constraint rows and the dynamics defects ``|f(x_k, u_k) - x_{k+1}|``
    (both through our JAX problem functions)."""
    X, U = jnp.asarray(X), jnp.asarray(U)
    ks = jnp.arange(U.shape[0], dtype=jnp.int32)
    nxt = jax.vmap(lambda s, u, k: problem.dynamics(s, u, k, data))(X[:-1], U, ks)
    defect = float(jnp.max(jnp.abs(nxt - X[1:])))
    return max(float(al.max_violation(problem, X, U, data)), defect)


def _t1_planner_problem():
    """T1 on the closed-form model, as `vlwip plan drive` and the MPC plan it."""
    return ot.fast_drive_problem(ot.DriveTask().intervals)


def _compile_times(task: str, d):
    """``(lower, compile)`` [s] of the task's solve as one jitted function of
    its data: ``jax.jit(f).lower(d)`` (tracing to StableHLO) and ``.compile()``
    (XLA), measured apart; a fresh jit, so nothing is cached in-process (the
    persistent cache, ``JAX_COMPILATION_CACHE_DIR``, must be off for this).
    T2's solve is not traceable over its data (Python reads it): its data are
    closed over as constants there."""
    p = default_params()
    if task == "drive":
        prob = _t1_planner_problem()
        x0, U0 = ot.drive_initial_guess(p)

        def f(d):
            return al.solve(prob, x0, U0, d)
    elif task in ("swingup", "swingup_cont"):
        swing = ot.SwingUpTask()
        # the default's one solve (its fallback to the walk is Python control flow)
        method = "continuation" if task == "swingup_cont" else "shooting"

        def f(d):
            return ot.solve_swingup(d, swing, method=method)
    elif task in ("jump_ms", "jump_ms_cf"):
        closed_form = task == "jump_ms_cf"

        def f(d):
            return ot.solve_jump_shooting(d, closed_form=closed_form)
    else:
        def f(d):
            return ot.solve_jump(d)
    t0 = time.perf_counter()
    if task in ("swingup", "swingup_cont"):  # solve_swingup reads its data in Python
        lowered = jax.jit(lambda: f(d), compiler_options=PLANNER_COMPILER_OPTIONS).lower()
    else:
        lowered = jax.jit(f, compiler_options=PLANNER_COMPILER_OPTIONS).lower(d)
    t1 = time.perf_counter()
    lowered.compile()
    return t1 - t0, time.perf_counter() - t1


def bench_ours(task: str, repeats: int):
    p = default_params()
    if task == "drive":
        prob, d = ot.drive_problem(), ot.drive_data(p)  # the violation on the KKT model's rows
        fast = _t1_planner_problem()
        x0, U0 = ot.drive_initial_guess(p)

        def run():
            return al.solve(fast, x0, U0, d)
    elif task in ("swingup", "swingup_cont"):
        swing = ot.SwingUpTask()
        d = ot.swingup_data(p, swing, swing.liftoff_window[1])
        prob = ot.swingup_problem(swing)
        x0, U0 = ot.swingup_initial_guess(p, swing, d)
        method = "continuation" if task == "swingup_cont" else "auto"

        def run():
            return ot.solve_swingup(d, swing, method=method)
    elif task in ("jump_ms", "jump_ms_cf"):
        closed_form = task == "jump_ms_cf"
        d = ot.jump_data(p)
        prob = ot.jump_problem()  # the violation is measured on the KKT model's problem
        x0, U0 = ot.jump_initial_guess(p)

        def run():
            return ot.solve_jump_shooting(d, closed_form=closed_form)
    else:
        d = ot.jump_data(p)
        prob = ot.jump_problem()
        x0, U0 = ot.jump_initial_guess(p)

        def run():
            return ot.solve_jump(d)
    lower, compile_ = _compile_times(task, d)
    out, first = _timed(run)
    times = []
    for _ in range(repeats):
        out, t = _timed(run)
        times.append(t)
    med = statistics.median(times)
    if task in ("drive", "jump_ms", "jump_ms_cf"):
        sol = out
        iters = f"{int(sol.inner_iterations)} iLQR ({int(sol.outer_iterations)} AL)"
    else:
        sol = out.solution
        iters = (f"{int(out.inner_iterations)} iLQR over {int(out.solves)} solves "
                 f"({int(out.failures)} failed)")
        if task == "swingup":  # the default: one multiple-shooting solve, the walk if it fails
            iters += (", one multiple-shooting solve" if int(out.solves) == 1
                      and int(out.failures) == 0 else ", the one solve failed: continuation")
    extra = {}
    if task == "jump_ms":  # the same solver from the ballistic knots
        ball, t_ball = _timed(lambda: ot.solve_jump_shooting(d, guess="ballistic"))
        ball, t_ball = _timed(lambda: ot.solve_jump_shooting(d, guess="ballistic"))
        extra = dict(ballistic=dict(solve=t_ball, cost=float(ball.cost),
                                    viol=float(ball.max_violation),
                                    converged=bool(ball.converged),
                                    iters=int(ball.inner_iterations)))
    return dict(**extra, prob=prob, data=d, x0=x0, U0=U0, compile=first - med, solve=med,
                lower=lower, xla_compile=compile_,
                times=times, iters=iters, cost=float(sol.cost),
                viol=float(sol.max_violation), converged=bool(sol.converged),
                X=np.asarray(sol.states), U=np.asarray(sol.controls))


def bench_ipopt(task: str, ours: dict, repeats: int):
    p = default_params()
    t0 = time.perf_counter()
    nlp = {"drive": lambda: co.drive_nlp(p), "jump": lambda: co.jump_nlp(p),
           "jump_ms": lambda: co.jump_nlp(p), "jump_ms_cf": lambda: co.jump_nlp(p),
           "swingup": lambda: co.swingup_nlp(p, ot.SwingUpTask(),
                                             ot.SwingUpTask().liftoff_window[1])}
    nlp = nlp[task if task != "swingup_cont" else "swingup"]()
    build = time.perf_counter() - t0
    x0 = np.asarray(ours["x0"])
    X0 = np.tile(x0, (nlp.N + 1, 1))
    U0 = np.asarray(ours["U0"])
    res = [nlp.solve(X0, U0) for _ in range(repeats)]
    r = res[-1]
    viol = _knot_violation(ours["prob"], r.X, r.U, ours["data"])
    roll = _violation(ours["prob"], x0, r.U, ours["data"])
    out = dict(build=build, solve=statistics.median(x.solve_time for x in res),
               iters=r.iterations, cost=r.cost, viol=viol, roll_viol=roll,
               converged=r.success, status=r.status, X=r.X, U=r.U)
    if task == "jump":  # a second guess: the crude ballistic one of the task module
        _, Uc, Xc = ot.jump_initial_guess(p, states=True)
        rc = nlp.solve(np.asarray(Xc), np.asarray(Uc), start=x0)
        out["crude"] = dict(solve=rc.solve_time, iters=rc.iterations, cost=rc.cost,
                            viol=_knot_violation(ours["prob"], rc.X, rc.U, ours["data"]),
                            converged=rc.success, status=rc.status, X=rc.X)
    return out


def _l_drive(X, dt):
    l, x = X[:, 1], X[:, 0]
    kmax = int(np.argmax(l))
    k10 = int(np.argmax(x > 0.1))
    return (f"l start {l[0]:.3f}, max {l[kmax]:.3f} at t = {kmax * dt:.2f} s, min {l.min():.3f}, "
            f"at x = 0.1 m (t = {k10 * dt:.2f} s) {l[k10]:.3f}, end {l[-1]:.3f} m")


def _l_jump(X, n_pre=40, n_fl=20, dt=0.023):
    l = X[:, 3]
    k_to, k_td = n_pre, n_pre + n_fl
    kmin = int(np.argmin(l[:k_to + 1]))
    kmax = kmin + int(np.argmax(l[kmin:k_to + 1]))
    fl = l[k_to:k_td + 1]
    kf0, kf1 = k_to + int(np.argmin(fl)), k_to + int(np.argmax(fl))
    z = X[k_to:k_td + 1, 1]
    return (f"l start {l[0]:.3f}, min before takeoff {l[kmin]:.3f} (t = {kmin * dt:.2f} s), "
            f"then up to {l[kmax]:.3f} (t = {kmax * dt:.2f} s), at takeoff (t = {k_to * dt:.2f} s) "
            f"{l[k_to]:.3f}, in flight min {fl.min():.3f} (t = {kf0 * dt:.2f} s) and max "
            f"{fl.max():.3f} (t = {kf1 * dt:.2f} s), at landing (t = {k_td * dt:.2f} s) "
            f"{l[k_td]:.3f}, end {l[-1]:.3f} m; wheel apex z = {z.max():.3f} m")


def _fmt(v, spec):
    return format(v, spec)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--tasks", default="drive,swingup,swingup_cont,jump,jump_ms,jump_ms_cf")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    tasks = [t for t in args.tasks.split(",") if t]
    load_before = _load()
    rows, lines_l, extra = [], [], []
    for task in tasks:
        print(f"[{task}] ours ...", file=sys.stderr, flush=True)
        o = bench_ours(task, args.repeats)
        print(f"[{task}] ours: {o['solve']:.3f} s, cost {o['cost']:.6f}", file=sys.stderr)
        r = None
        if co is not None:
            print(f"[{task}] ipopt ...", file=sys.stderr, flush=True)
            r = bench_ipopt(task, o, args.repeats)
            print(f"[{task}] ipopt: {r['solve']:.3f} s, cost {r['cost']:.6f} {r['status']}",
                  file=sys.stderr)
        rows.append((task, o, r))
        if task == "drive":
            dt = float(o["data"].dt)
            lines_l.append(f"- T1 ours: {_l_drive(o['X'], dt)}.")
            if r is not None:
                lines_l.append(f"- T1 IPOPT: {_l_drive(r['X'], dt)}.")
        elif task in ("swingup", "swingup_cont"):
            how = "continuation" if task == "swingup_cont" else "default"
            lines_l.append(f"- T2 ours ({how}): l {o['X'][:, 1].min():.3f} .. "
                           f"{o['X'][:, 1].max():.3f} m.")
        elif task == "jump_ms_cf":
            lines_l.append(f"- T3 ours, multiple shooting, closed-form model: {_l_jump(o['X'])}.")
        elif task == "jump_ms":
            lines_l.append(f"- T3 ours, multiple shooting: {_l_jump(o['X'])}.")
            b = o["ballistic"]
            extra.append(
                f"T3, ours (multiple shooting, one solve) from the ballistic knots of "
                f"`ot.jump_initial_guess(states=True)`: {b['solve']:.3f} s, {b['iters']} iLQR "
                f"iterations, cost {b['cost']:.6f}, max violation {b['viol']:.1e}, converged "
                f"{b['converged']}.")
        else:
            lines_l.append(f"- T3 ours: {_l_jump(o['X'])}.")
            if r is not None:
                lines_l.append(f"- T3 IPOPT: {_l_jump(r['X'])}.")
                c = r["crude"]
                lines_l.append(f"- T3 IPOPT from the crude ballistic guess: {_l_jump(c['X'])}.")
                extra.append(
                    f"T3, IPOPT from the crude ballistic guess of `ot.jump_initial_guess(states="
                    f"True)` instead of the naive one: {c['solve']:.3f} s, {c['iters']} "
                    f"iterations, cost {c['cost']:.6f}, max violation {c['viol']:.1e}, "
                    f"converged {c['converged']} ({c['status']}): "
                    + ("a different local minimum." if abs(c["cost"] - r["cost"]) > 1e-5
                       else "the same minimum."))
    load_after = _load()

    name = {"drive": "T1 drive (N = 50, T = 3 s, the closed-form model: `fast_drive_problem`)",
            "swingup": "T2 swing-up (20 + 80 intervals, T = 5 s, lift-off 0.5 s, `solve_swingup` "
                       "default: one multiple-shooting solve from the naive knots)",
            "swingup_cont": "T2 swing-up (the same, continuation in the free phase's duration)",
            "jump": "T3 jump (40/20/40 intervals, T = 2.3 s, continuation)",
            "jump_ms": "T3 jump (the same, multiple shooting, one solve from the naive guess)",
            "jump_ms_cf": "T3 jump (the same, multiple shooting, closed-form model: "
                          "`jump_problem(closed_form=True)`)"}
    head = ("| task | ours compile [s] | ours trace + XLA compile [s] | ours solve [s] "
            "| ours iterations | ours cost | ours max viol. |")
    sep = "| --- | ---: | ---: | ---: | --- | ---: | ---: |"
    if co is not None:
        head += (" IPOPT build [s] | IPOPT solve [s] | IPOPT iterations | IPOPT cost "
                 "| IPOPT max viol. | IPOPT converged | solve time IPOPT / ours |")
        sep += " ---: | ---: | ---: | ---: | ---: | --- | ---: |"
    table = [head, sep]
    for task, o, r in rows:
        row = (f"| {name[task]} | {o['compile']:.1f} | {o['lower']:.1f} + {o['xla_compile']:.1f} "
               f"| {o['solve']:.3f} | {o['iters']} "
               f"| {o['cost']:.6f} | {o['viol']:.1e} |")
        if r is not None:
            row += (f" {r['build']:.1f} | {r['solve']:.3f} | {r['iters']} | {r['cost']:.6f} "
                    f"| {r['viol']:.1e} | {r['converged']} ({r['status']}) "
                    f"| {r['solve'] / o['solve']:.2f} |")
        table.append(row)


    cmd = "python benchmarks/plan.py " + " ".join(sys.argv[1:])
    today = datetime.date.today().isoformat()
    if co is not None:
        import casadi
        ref_line = (f"Reference: CasADi {casadi.__version__} + IPOPT (MUMPS, exact Hessian, "
                    "tol 1e-8), direct multiple shooting with the same RK4 step per interval, "
                    "cost and constraint rows (`vlwip_jax.reference.casadi_ocp`; the model "
                    "there is written independently and matches ours to 1e-10 per RK4 step, "
                    "`tests/reference/test_casadi_ocp.py`). Initial guess for IPOPT: the same "
                    "naive one as ours (u = [0, m_b g], the start state at every knot; T2: the start "
                    "state at every knot with the controls of our guess, the paper's PD rolled "
                    "out). "
                    "IPOPT solve = the solver call only (median of the same repeats); "
                    "build = constructing the symbolic NLP and its derivatives once.")
    else:
        ref_line = (f"Reference columns skipped: casadi is not installed ({CASADI_ERROR}); "
                    "`pip install vlwip_jax[reference]` adds them.")
    section = "\n".join([
        BEGIN,
        f"## Planner: AL-iLQR vs CasADi + IPOPT ({today}, float64)",
        "",
        f"Command: `{cmd.strip()}`  ",
        f"Machine: {platform.machine()}, nproc {os.cpu_count()}, {cpu_model()}, "
        f"jax {jax.__version__} on {jax.default_backend()}; load average (1/5/15 min) "
        f"{load_before} before / {load_after} after (other processes share the cores).",
        "",
        "Ours: `vlwip_jax.ocp.augmented_lagrangian.solve` (T1, from the naive guess) and "
        "`vlwip_jax.tasks.solve_jump` (T3, continuation from the naive guess), "
        "`vlwip_jax.tasks.solve_jump_shooting` (T3, `vlwip_jax.ocp.shooting.solve_shooting`: "
        "one multiple-shooting solve from IPOPT's naive guess, the start state at every knot), "
        "compile = first call minus the median solve; trace + XLA compile = "
        "`jax.jit(solve).lower(data)` and `.compile()` of a fresh jit of the whole solve, timed "
        f"apart; solve = median of {args.repeats} calls "
        "after compilation. Max violation: `augmented_lagrangian.max_violation` on the "
        "rollout of the plan's controls (contact rows in units of m_t g).",
        ref_line,
        "",
        *table,
        "",
        ("IPOPT max violation: at its knots (constraint rows and dynamics defects through our "
        "JAX functions). The open-loop rollout of its controls drifts (the upright pendulum "
        "is unstable): " + ", ".join(f"{t} {r['roll_viol']:.1e}" for t, _, r in rows
                                      if r is not None) + " on that rollout. "
        "Ratio < 1: IPOPT is faster.") if co is not None else "",
        *(["", *extra] if extra else []),
        "",
        "Leg length in the plans (paper: T1 extends l before driving; in T3, with the "
        "paper's optimal T = 2.3 s for its robot, l is retracted before takeoff and "
        "extended before landing):",
        "",
        *lines_l,
        "",
        "<!-- plan:notes -->",
        END,
    ])
    print(section)
    if args.no_write:
        return
    text = DOC.read_text() if DOC.exists() else "# Benchmarks\n"
    if BEGIN in text and END in text:
        head_, rest = text.split(BEGIN, 1)
        old, tail = rest.split(END, 1)
        notes = old.split("<!-- plan:notes -->", 1)[1] if "<!-- plan:notes -->" in old else ""
        section = section.replace("<!-- plan:notes -->", "<!-- plan:notes -->" + notes.rstrip("\n")
                                  if notes.strip() else "<!-- plan:notes -->")
        text = head_ + section + tail
    else:
        text = text.rstrip("\n") + "\n\n" + section + "\n"
    DOC.write_text(text)
    print(f"wrote {DOC}", file=sys.stderr)


if __name__ == "__main__":
    main()
