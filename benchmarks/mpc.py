"""MPC rate for T1, T2 and T3 in closed loop (the paper's "MPC rate": 1 / wall time of one replan, one core), beside the
paper's and beside CasADi/IPOPT re-solving the same problems warm-started.

Rate = 1 / wall time of one MPC step, from the observation to the applied
control (``controller.step`` jitted, ``np.asarray(u)`` and ``data.ctrl`` set),
over a C MuJoCo closed-loop episode (``vlwip_jax.sim.closed_loop.run_mujoco``;
the simulated robot with the box's inertia; T1 on flat ground, T3 over the
real pit), after compilation, on one CPU
core: the script pins itself to core 0 (``os.sched_setaffinity``) and asks XLA
for one CPU thread *before* importing JAX. Replaces its own section of
``docs/benchmarks.md`` (between the markers), leaving the others.

IPOPT reference (if casadi is installed, ``pip install .[reference]``): at
each of the first ``--ipopt-steps`` control steps of our episode, the same
problem our MPC solves there (T1: ``N`` knots over its shrinking horizon; T3:
the knot schedule of :func:`vlwip_jax.control.jump_mpc.schedule`) from the
same observed state, warm-started from IPOPT's previous solution, solved to
convergence; its rate is 1 / IPOPT's solver-call time (building the NLP not
counted). T2 (``--tasks swingup``: the swing-up MPC of
:mod:`vlwip_jax.control.swingup` from the lift-off-optimised plan, on flat
ground lying on the support wheels of the leg's outer tube, settled and given
3 m/s; IPOPT on the MPC's knot schedule, :class:`~vlwip_jax.reference.
casadi_ocp.SwingUpNLP`) writes its own section of ``docs/benchmarks.md``, so
T1/T3 and T2 can be measured apart.

    python benchmarks/mpc.py [--tasks drive,jump,swingup] [--duration 5] [--period 0.01] [--no-doc]
"""

from __future__ import annotations

import os

from _common import cpu_model, load_average, pin_one_core, write_section

pin_one_core()

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import datetime  # noqa: E402
import platform  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

jax.config.update("jax_enable_x64", True)

from vlwip_jax.control.mpc import MPCSettings, mpc_controller  # noqa: E402
from vlwip_jax.control.mpc_engine import graded_knots  # noqa: E402
from vlwip_jax.ocp.realtime import with_rti  # noqa: E402
from vlwip_jax.model.params import default_params  # noqa: E402
from vlwip_jax.sim import mujoco_model as mm  # noqa: E402
from vlwip_jax.sim.closed_loop import rate_stats, run_mujoco, summarize  # noqa: E402
from vlwip_jax.tasks import PAPER_MPC_RATE_HZ, DriveTask  # noqa: E402
from vlwip_jax.tasks.swingup import EPISODE as SWINGUP_EPISODE  # noqa: E402

BEGIN, END = "<!-- mpc-rate:begin -->", "<!-- mpc-rate:end -->"
BEGIN_T2, END_T2 = "<!-- mpc-rate-t2:begin -->", "<!-- mpc-rate-t2:end -->"
APPLIED_TOL = 1e-3  # issue 16: an applied plan within this of feasibility, or a fallback


def _ipopt_drive(P, task, settings, ep, steps: int):
    """IPOPT warm re-solves of T1 at our episode's first ``steps`` observations."""
    from vlwip_jax import tasks as ot
    from vlwip_jax.reference import casadi_ocp as co

    N, T, T_min = settings.intervals, task.horizon, settings.horizon_min
    period = float(ep.t[1] - ep.t[0])
    u_hold = np.array([0.0, float(P.m_b) * float(P.g)])
    X = U = None
    times, ok = [], []
    for k in range(steps + 1):
        y = np.asarray(ot.reduce_ground_state(ep.observations[k]))
        H = max(T - k * period, T_min)
        knots = np.asarray(graded_knots(np.float64(0.0), np.float64(H), N, settings.grading))
        nlp = co.drive_nlp(P, N=N, T=H, x_goal=task.x_goal, dts=np.diff(knots))
        if X is None:
            X, U = np.tile(y, (N + 1, 1)), np.tile(u_hold, (N, 1))
        else:  # the previous solution shifted by one knot
            X = np.concatenate([X[1:], X[-1:]])
            U = np.concatenate([U[1:], U[-1:]])
        X[0] = y
        r = nlp.solve(X, U)
        X, U = r.X, r.U
        if k > 0:  # step 0 is the cold start
            times.append(r.solve_time)
            ok.append(r.success)
    return np.asarray(times), int(np.sum(~np.asarray(ok)))


def _ipopt_jump(P, task, settings, plan, ep, steps: int):
    """IPOPT warm re-solves of the T3 MPC's problems (its knot schedule) at our
    episode's first ``steps`` observations (all before the take-off)."""
    from vlwip_jax.control.jump_mpc import schedule
    from vlwip_jax.reference import casadi_ocp as co

    N = settings.intervals
    phase_plan, t_plan = np.asarray(plan.phase), np.asarray(plan.t)
    t_to, t_td = t_plan[np.argmax(phase_plan == 1)], t_plan[np.argmax(phase_plan == 2)]
    period = float(ep.t[1] - ep.t[0])
    X = U = None
    times, ok = [], []
    for k in range(steps + 1):
        t = k * period
        phase, dt = (np.asarray(a) for a in schedule(jax.numpy.asarray(t), t_to, t_td,
                                                      t_plan[-1], N, settings.post_min))
        if X is None:  # our plan on the MPC's first knots (states interpolated, controls held)
            t_new = t + np.concatenate([[0.0], np.cumsum(dt)])
            X = np.stack([np.interp(t_new, t_plan, c) for c in np.asarray(plan.X).T], axis=1)
            j = np.clip(np.searchsorted(t_plan, t_new[:-1] + 1e-9, side="right") - 1, 0,
                        len(t_plan) - 2)
            U = np.array(np.asarray(plan.U)[j])
        counts = tuple(int(np.sum(phase == i)) for i in range(3))
        durations = tuple(float(np.sum(dt[phase == i])) for i in range(3))
        nlp = co.jump_nlp(P, intervals=counts, durations=durations,
                          gap=(task.gap_start, task.gap_end), x_goal=task.x_goal,
                          z_max=task.z_max)
        s = np.array(ep.observations[k], float)
        s[2], s[1], s[6], s[7] = s[0] / float(P.R_w), float(P.R_w), 0.0, s[5] / float(P.R_w)
        X[0] = s
        r = nlp.solve(X, U)
        X, U = r.X, r.U
        if k > 0:
            times.append(r.solve_time)
            ok.append(r.success)
    return np.asarray(times), int(np.sum(~np.asarray(ok)))


def _ipopt_swingup(P, task, settings, plan, ep, steps: int):
    """IPOPT warm re-solves of the T2 MPC's problems (its knot schedule,
    :func:`vlwip_jax.tasks.swingup_schedule`) at our episode's first
    ``steps`` observations (all lying on the support), each warm-started from
    the previous solution (the first from our plan)."""
    from vlwip_jax.control.mpc_engine import Plan, resample
    from vlwip_jax.reference import casadi_ocp as co
    from vlwip_jax.tasks import swingup_schedule

    jnp = jax.numpy
    N, T = settings.intervals, task.horizon
    period = float(ep.t[1] - ep.t[0])
    weight = float(np.mean(np.diff(plan.t)[~plan.lying]) / np.mean(np.diff(plan.t)[plan.lying]))
    hold = jnp.asarray([0.0, float(P.m_b) * float(P.g)])
    given = Plan(jnp.asarray(plan.t), jnp.asarray(plan.Y), jnp.asarray(plan.U),
                 jnp.asarray(plan.K),
                 *(jax.tree_util.tree_map(jnp.asarray, m) for m in (plan.multipliers,
                                                                    plan.penalties)))
    X = U = None
    times, ok = [], []
    for k in range(steps + 1):
        t = k * period
        lying, dt = (np.asarray(a) for a in swingup_schedule(
            jnp.asarray(t), plan.liftoff_time, T, N, settings.horizon_min, weight))
        n_lie = int(lying.sum())
        nlp = co.SwingUpNLP(co.model_from_params(P), n_lie, N - n_lie,
                            (float(dt[lying].sum()), float(dt[~lying].sum())), task.theta0)
        y = np.array(ep.observations[k], float)[[0, 3, 4, 5, 8, 9]]
        y[2], y[5] = task.theta0, 0.0  # on the support, as our MPC projects it
        if X is None:  # our plan on the first schedule
            t_new = jnp.concatenate([jnp.asarray([t]), t + jnp.cumsum(jnp.asarray(dt))])
            warm = resample(given, t_new, hold, jnp.zeros((2, 6)), True)
            X, U = np.array(warm.X), np.array(warm.U)
        X[0] = y
        r = nlp.solve(X, U)
        X, U = np.array(r.X), np.array(r.U)
        if k > 0:
            times.append(r.solve_time)
            ok.append(r.success)
    return np.asarray(times), int(np.sum(~np.asarray(ok)))


def _swingup(P, args, have_ipopt):
    """T2's rows: our MPC over a 7 s episode and IPOPT beside it."""
    from vlwip_jax.control import swingup as su
    from vlwip_jax.experiments.episodes import swingup_start
    from vlwip_jax.tasks import SwingUpTask

    task = SwingUpTask()
    print("T2: solving the plan (lift-off optimised; minutes on one core) ...", flush=True)
    plan = su.swingup_plan(P, task)
    settings = with_rti(su.SwingUpMPCSettings(), converged_violation=APPLIED_TOL)
    c = su.swingup_mpc_controller(P, plan, period=args.period, task=task, settings=settings)
    scene = mm.make_scene(P, "flat", geometry=mm.RobotGeometry(support_pitch=task.theta0))
    ep = run_mujoco(c, scene, swingup_start(scene, P, task), args.swingup_duration)
    m = su.swingup_metrics(ep.t, ep.states, P, task, ep.support_force, plan.liftoff_time)
    r = rate_stats(ep.step_time)
    outcome = (f"lift-off {m['liftoff_time_s']} s (plan {plan.liftoff_time:.3f} s), final "
               f"theta {m['final_theta']:.1e} rad, xd {m['final_xd']:.1e} m/s, fell back "
               f"{m['fell_back']}, {'success' if m['success'] else 'FAILED'}")
    fb, unc = int(np.sum(ep.fallback)), int(np.sum(~ep.converged & ~ep.fallback))
    paper = PAPER_MPC_RATE_HZ["swingup"]
    rti = settings.rti
    scheme = (f"iterations to {rti.tolerance:g}, at most {rti.iterations}"
              if rti.tolerance is not None else f"{rti.iterations} fixed iterations")
    rows = [_row(f"T2, this (JAX, {settings.intervals} knots, {scheme}; mean "
                 f"{np.mean(ep.iterations):.2f}, shifting phases)", r, ep.controls.shape[0],
                 fb, unc, outcome,
                 f"{paper[0]:.0f} +- {paper[1]:.0f}")]
    print(f"T2 MPC: {r['rate_hz_mean']:.0f} +- {r['rate_hz_std']:.0f} Hz, p05 "
          f"{r['rate_hz_p05']:.0f}, median step {r['step_ms_median']:.3f} ms; fallbacks {fb}, "
          f"unconverged {unc}; {outcome}")
    if have_ipopt:
        t_ip, fails = _ipopt_swingup(P, task, settings, plan, ep, args.ipopt_steps)
        r = rate_stats(t_ip)
        rows.append(_row("T2, CasADi + IPOPT, warm re-solve to convergence", r, len(t_ip), "",
                         fails, "same states and schedules as our first steps (lying)"))
        print(f"T2 IPOPT warm re-solve: {r['rate_hz_mean']:.0f} +- {r['rate_hz_std']:.0f} "
              f"Hz ({len(t_ip)} solves, {fails} failed)")
    return rows


def _row(name, r, steps, fallbacks, unconverged, outcome, paper=""):
    return (f"| {name} | {r['rate_hz_mean']:.0f} | {r['rate_hz_std']:.0f} | "
            f"{r['rate_hz_p05']:.0f} | {r['step_ms_median']:.3f} | {steps} | {fallbacks} | "
            f"{unconverged} | {outcome} | {paper} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", default="drive,jump",
                    help="comma-separated: drive, jump, swingup (T2 has its own doc section)")
    ap.add_argument("--duration", type=float, default=5.0, help="T1 episode [s]")
    ap.add_argument("--jump-duration", type=float, default=3.5, help="T3 episode [s]")
    ap.add_argument("--swingup-duration", type=float, default=SWINGUP_EPISODE,
                    help="T2 episode [s]")
    ap.add_argument("--period", type=float, default=0.01, help="control period [s]")
    ap.add_argument("--intervals", type=int, default=MPCSettings().intervals,
                    help="T1 MPC knots")
    ap.add_argument("--fixed-iterations", default="1",
                    help="T1: comma-separated fixed iteration counts (the plain real-time "
                         "iteration, no tolerance), one comparison row each ('' for none)")
    ap.add_argument("--repeats", type=int, default=1, help="T1 episodes (rates pooled)")
    ap.add_argument("--ipopt-steps", type=int, default=20,
                    help="IPOPT warm re-solves per task (0: none)")
    ap.add_argument("--no-doc", action="store_true", help="do not touch docs/benchmarks.md")
    args = ap.parse_args()
    tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
    for t in tasks:
        if t not in ("drive", "jump", "swingup"):
            ap.error(f"--tasks: {t!r} is not one of drive, jump, swingup")
    try:
        import casadi  # noqa: F401
        have_ipopt = args.ipopt_steps > 0
    except ImportError:
        have_ipopt = False

    P = default_params()
    load_before = load_average()
    jump_desc = "see the T3 section of an earlier run"
    table, notes = [], []
    if "drive" in tasks:
        task = DriveTask()
        model = mm.make_scene(P, "flat")
        paper = PAPER_MPC_RATE_HZ["drive"]
        ep_last = settings_last = None
        default = with_rti(dataclasses.replace(MPCSettings(), intervals=args.intervals),
                           converged_violation=APPLIED_TOL)
        variants = [("default", default)] + [
            (f"{int(v)} fixed", with_rti(default, tolerance=None, iterations=int(v)))
            for v in args.fixed_iterations.split(",") if v.strip()]
        for label, settings in variants:
            c = mpc_controller("drive", P, period=args.period, settings=settings,
                               drive_task=task)
            times, summaries, its = [], [], []
            for _ in range(args.repeats):
                ep = run_mujoco(c, model, task.start_state(P), args.duration)
                times.append(ep.step_time)
                its.append(ep.iterations)
                summaries.append(summarize(ep, task.x_goal, "mpc"))
            if ep_last is None:
                ep_last, settings_last = ep, settings
            r = rate_stats(np.concatenate(times))
            err = max(x["goal_error"] for x in summaries)
            outcome = (f"goal error {err:.1e}, "
                       f"{'success' if all(x['success'] for x in summaries) else 'FAILED'}")
            fb = sum(x["fallbacks"] for x in summaries)
            unc = sum(x["unconverged"] - x["fallbacks"] for x in summaries)
            steps = sum(x["steps"] for x in summaries)
            it_mean = float(np.mean(np.concatenate(its)))
            rti = settings.rti
            scheme = (f"to {rti.tolerance:g}, budget {rti.iterations}"
                      if rti.tolerance is not None else f"{rti.iterations} fixed")
            grid = (f"{settings.intervals} knots graded {settings.grading:g}"
                    if settings.grading else f"{settings.intervals} uniform knots")
            table.append(_row(f"T1, this (JAX, {grid}, iterations {scheme}; mean "
                              f"{it_mean:.2f})", r, steps, fb, unc, outcome,
                              f"{paper[0]:.0f} +- {paper[1]:.0f}"))
            print(f"T1 MPC, {label}: {r['rate_hz_mean']:.0f} +- {r['rate_hz_std']:.0f} Hz, "
                  f"p05 {r['rate_hz_p05']:.0f}, median step {r['step_ms_median']:.3f} ms; "
                  f"mean iterations {it_mean:.2f}; fallbacks {fb}, applied above "
                  f"{APPLIED_TOL:g}: {unc}; {outcome}", flush=True)
        if c.sense is not None:  # the Kalman filter's update between steps, timed apart
            import time

            from vlwip_jax.controller import flat_controller

            obs = jax.numpy.asarray(task.start_state(P))
            flat = flat_controller(c, c.init(obs))  # as run_mujoco calls it
            sense, s0 = jax.jit(flat.sense), flat.state
            jax.block_until_ready(sense(s0, obs, 1e-3))
            dts = []
            for j in range(2000):
                tic = time.perf_counter()
                jax.block_until_ready(sense(s0, obs, 1e-3 * (j + 1)))
                dts.append(time.perf_counter() - tic)
            sense_us = 1e6 * float(np.median(dts))
            notes.append(f"T1's Kalman filter (`Controller.sense`, every 1 ms reading between "
                         f"steps; not in the step times above): {sense_us:.0f} us per reading "
                         f"(median of 2000 jitted calls), {9 * sense_us / 1e3:.2f} ms per 10 ms "
                         "control period (a Python call of the jitted update per reading, the "
                         "MPC state in and out as one flat vector; in the batched sweeps the "
                         "update runs inside the compiled loop).")
            print(notes[-1])
        if have_ipopt:
            t_ip, fails = _ipopt_drive(P, task, settings_last, ep_last, args.ipopt_steps)
            r = rate_stats(t_ip)
            table.append(_row("T1, CasADi + IPOPT, warm re-solve to convergence", r,
                              len(t_ip), "", fails, "same states as our first steps"))
            print(f"T1 IPOPT warm re-solve: {r['rate_hz_mean']:.0f} +- {r['rate_hz_std']:.0f} "
                  f"Hz ({len(t_ip)} solves, {fails} failed)")
    if "jump" in tasks:
        from vlwip_jax.model import terrain
        from vlwip_jax.control.jump import jump_metrics, jump_plan
        from vlwip_jax.control.jump_mpc import JumpMPCSettings, jump_mpc_controller
        from vlwip_jax.tasks import JumpTask

        task = JumpTask()
        paper = PAPER_MPC_RATE_HZ["jump"]
        print("T3: solving the plan (one multiple-shooting solve, the walk if it fails) ...", flush=True)
        plan = jump_plan(P, task)
        jset = with_rti(JumpMPCSettings(), converged_violation=APPLIED_TOL)
        jump_desc = f"{jset.intervals} knots spread over the time left in each phase, " + (
            f"iterations to {jset.rti.tolerance:g}, at most {jset.rti.iterations} per step"
            if jset.rti.tolerance is not None
            else f"{jset.rti.iterations} fixed real-time iteration(s) per step")
        c = jump_mpc_controller(P, plan, period=args.period, task=task, settings=jset)
        scene = mm.make_scene(P, "pit", terrain=terrain.pit(task.gap_start, task.gap_end,
                                                            task.pit_depth))
        ep = run_mujoco(c, scene, task.start_state(P), args.jump_duration)
        m = jump_metrics(ep.states, P, task)
        r = rate_stats(ep.step_time)
        outcome = (f"cleared {m['cleared']}, x error {m['x_error']:.1e} m, "
                   f"{'success' if m['success'] else 'FAILED'}")
        fb = int(np.sum(ep.fallback))
        unc = int(np.sum(~ep.converged & ~ep.fallback))
        table.append(_row(f"T3, this (JAX, {jump_desc}; mean {np.mean(ep.iterations):.2f})", r,
                          ep.controls.shape[0], fb, unc, outcome,
                          f"{paper[0]:.0f} +- {paper[1]:.0f}"))
        print(f"T3 MPC: {r['rate_hz_mean']:.0f} +- {r['rate_hz_std']:.0f} Hz, p05 "
              f"{r['rate_hz_p05']:.0f}, median step {r['step_ms_median']:.3f} ms; "
              f"fallbacks {fb}, unconverged {unc}; {outcome}")
        if have_ipopt:
            t_ip, fails = _ipopt_jump(P, task, jset, plan, ep, args.ipopt_steps)
            r = rate_stats(t_ip)
            table.append(_row("T3, CasADi + IPOPT, warm re-solve to convergence", r,
                              len(t_ip), "", fails, "same states and schedules as our first "
                              "steps"))
            print(f"T3 IPOPT warm re-solve: {r['rate_hz_mean']:.0f} +- {r['rate_hz_std']:.0f} "
                  f"Hz ({len(t_ip)} solves, {fails} failed)")
    table.append("| T2 swing-up | | | | | | | | its own section below (`--tasks swingup`) | "
                 f"{PAPER_MPC_RATE_HZ['swingup'][0]:.0f} +- "
                 f"{PAPER_MPC_RATE_HZ['swingup'][1]:.0f} |")
    t2_rows = _swingup(P, args, have_ipopt) if "swingup" in tasks else None
    if args.no_doc:
        return
    machine = (f"Machine: {platform.machine()}, {os.cpu_count()} cores, {cpu_model()}, pinned to core 0 with "
               f"one XLA thread, jax {jax.__version__} on {jax.default_backend()}; load "
               f"average {load_before} before / {load_average()} after (other processes share the "
               "cores).")
    if t2_rows is not None:
        cmd = (f"python benchmarks/mpc.py --tasks swingup --swingup-duration "
               f"{args.swingup_duration:g} --period {args.period:g} --ipopt-steps "
               f"{args.ipopt_steps}")
        write_section(BEGIN_T2, END_T2, "\n".join([
            BEGIN_T2,
            f"## MPC rate in closed loop, T2 ({datetime.date.today()}, float64)", "",
            f"Command: `{cmd}`  ", machine, "",
            "Rate as above, over a C MuJoCo episode of the swing-up (box inertia, flat "
            "ground, lying on the support wheels of the leg's outer tube at theta0, settled "
            "and given 3 m/s): the knots spread over what is left of the lying and the free "
            "phase (shifting with time and with the detected lift-off), the horizon "
            "shrinking to T = 5 s and then receding at 1 s, the iterations of the row's label "
            "per step (`vlwip_jax.control.swingup`; a plan not within the tolerance after its "
            "budget is not applied: a fallback), from the plan with the lift-off optimised. IPOPT: "
            "the MPC's problems (its knot schedule) at the same observed states as our first "
            "steps, warm-started from IPOPT's previous solution (the first from our plan), "
            "solved to convergence. Paper: CasADi + KNITRO on an i9-9980HK.", "",
            "| | mean [Hz] | std [Hz] | 5th pct [Hz] | median step [ms] | steps | fallbacks "
            "| unconverged | outcome | paper [Hz] |",
            "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- |",
            *t2_rows, "",
            f"\"unconverged\": steps that applied a plan violating a constraint by more "
            f"than {APPLIED_TOL:g} (fallbacks not counted). Target of issue 16: every applied "
            "plan within 1e-3, 1000 Hz on one core.",
            END_T2]))
    if not {"drive", "jump"} & set(tasks):
        return
    cmd = (f"python benchmarks/mpc.py --tasks {args.tasks} --duration {args.duration:g} "
           f"--jump-duration {args.jump_duration:g} --period {args.period:g} "
           f"--intervals {args.intervals} --fixed-iterations '{args.fixed_iterations}' "
           f"--repeats {args.repeats} --ipopt-steps {args.ipopt_steps}")
    d = MPCSettings()
    section = "\n".join([
        BEGIN,
        f"## MPC rate in closed loop, T1 and T3 ({datetime.date.today()}, float64)",
        "",
        f"Command: `{cmd}`  ",
        machine,
        "",
        "Rate = 1 / wall time of one MPC step, observation to applied control, over a C "
        "MuJoCo closed-loop episode (box inertia), after compilation. T1 "
        "(`vlwip_jax.control.mpc`, `vlwip_jax.ocp.realtime`): the knots over the shrinking "
        f"horizon max(3 s - t, {d.horizon_min:g} s); by default AL-iLQR iterations until the "
        f"plan is within {d.rti.tolerance:g} of feasibility, at most {d.rti.iterations} per step "
        "(a plan that does not get there is not applied: the last converged plan's "
        "feedback policy is, and the step counts as a fallback); the 'fixed' rows run the "
        "plain real-time iteration (that many iterations, applied whatever the violation). "
        f"T3 (`vlwip_jax.control.jump_mpc`): over the real pit, {jump_desc}. "
        "IPOPT rows: the same problems at the same observed states as our first steps, "
        "warm-started from IPOPT's previous solution and solved to convergence; 1 / solver "
        "call time. Paper: CasADi + KNITRO on an i9-9980HK.",
        "",
        "| | mean [Hz] | std [Hz] | 5th pct [Hz] | median step [ms] | steps | fallbacks "
        "| unconverged | outcome | paper [Hz] |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- |",
        *table,
        "",
        f"\"unconverged\": steps that applied a plan violating a constraint by more than "
        f"{APPLIED_TOL:g} (fallbacks not counted; 0 by construction where the MPC iterates "
        "to its tolerance); for IPOPT, solves that did not report success. Targets of issue "
        "16: every applied plan within 1e-3, T1 >= 2000 Hz, T2 and T3 >= 1000 Hz on one "
        "core. A loaded machine shows in the std and the 5th percentile.",
        *(["", *notes] if notes else []),
        END,
    ])
    write_section(BEGIN, END, section)


if __name__ == "__main__":
    main()
